"""What keeps a robot safe: the supervisor's state machine, the operator's commands, the hold
that survives a restart, and the guard that keeps a robot off one that stands.

* :mod:`.supervisor`: each cycle's inputs → state (running, holding, stopping, fault) and
  whether the robot may move.
* :mod:`.commands`: stop, resume and emergency stop, who may send them, and the latch that
  keeps an emergency stop from being lost.
* :mod:`.hold_file`: the stop a restart starts in.
* :mod:`.proximity`: no command that closes on a robot that stands.
"""
