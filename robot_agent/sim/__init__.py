"""The simulation's seams inside the agent: what stands in for the world beyond the hardware.

* :mod:`.impaired_link`: a lossy, late radio link for the leader's plans (``--plan-loss``).

The simulated hardware itself (drives, body, camera) is in :mod:`drivers.sim`, and it is built
by :mod:`robot_agent.hardware`.
"""
