"""Fleet communication: Zenoh sessions, topic names, validated wire messages and the fleet clock.

The only package that imports ``zenoh``.
"""
