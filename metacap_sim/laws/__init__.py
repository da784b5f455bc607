"""What a cap or an actuator is: P-V and force laws, their interpolants and features,
loaders, equilibrium paths, the shipped library, families, and the cap models.
"""
