"""The formation's plan logic: the roles, and what travels between them.

* :mod:`.roles`: the leader and the follower, each one class behind one interface.
* :mod:`.reference`: a follower's view of the leader's plans (checked per incarnation) and its
  own reference trajectory from them (eqs. 4-5).
* :mod:`.followers`: the leader's watch over its followers (the fleet moves together).
* :mod:`.leader_progress`: where a restarted leader goes on, and whom it waits for.
"""
