"""What a scene is: one-chamber and impact scenes, networks of nodes, edges and feeds,
and the scene files that describe them (it describes, it does not solve).
"""
