"""What holds at an instant or over time, per model level: the algebraic snap, snap on
a path, coupling, shared gas, the quadrature, the hybrid and inertial equations.
"""
