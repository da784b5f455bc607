"""Running a scene in time: simulate and sweep, the network run in segments and its
solver choice, the events and the results.
"""
