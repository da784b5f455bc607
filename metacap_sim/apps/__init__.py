"""The studies built on the levels: the oscillating valve, the swimmer, design
landscapes, calibration to a measured trace, and the figures.
"""
