"""The hardware boundary of a robot: wheel kinematics (eqs. 6, 7), CAN bus, Maxon EPOS drives,
camera capture, and the simulated hardware that stands in for them.

Units inside are SI (m, s, rad, rad/s); motor rpm and encoder counts appear only here.
"""
