"""Simulated Loomo: the robot side of the Loomo socket protocol (common.loomo) around a simulated
world (unicycle physics, pinhole camera + depth, walking persons, ground-truth collisions).  No Zenoh: it is a
robot, reached only through its six TCP ports, exactly like the real one."""
