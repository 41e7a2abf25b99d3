"""The agent's run-time plumbing: what keeps the loop on time and tells others how it runs.

* :mod:`.timing`: the adaptive sampling period δ_k.
* :mod:`.concurrent_localizer`: the camera's work on a thread of its own.
* :mod:`.run_log`, :mod:`.state_schedule`: the run log, and when a state is published.
* :mod:`.cpu_usage`, :mod:`.memory_lock`: CPU per part, locked memory and the idle collector.
* :mod:`.sdnotify`, :mod:`.log_setup`: systemd's notifications and the log's format.
"""
