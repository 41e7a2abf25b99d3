"""Configuration: the TOML files of a robot, its station and fleet, read into typed objects.

* :mod:`.toml_reader`: reading a file (size, encoding, TOML) and checking it against a schema.
* :mod:`.schemas`: every key of the robot, station, fleet, camera and field files, with units
  and bounds (also written as JSON Schema by ``omni-fleet schema``).
* :mod:`.path_file`, :mod:`.formation_file`, :mod:`.camera_file`: the files a fleet file names.
* :mod:`.robot`: :class:`~robot_agent.config.robot.RobotConfig`, built from all of them, with the
  checks that involve several keys.

Nothing here opens hardware or the network: the agent builds its run-time objects from these.
"""
