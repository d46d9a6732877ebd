"""Shared core of the bilateral teleoperation stack: model, laws, estimation, link, config.

The model, the control laws, the estimator, the protocol, the delay line and the safety
tables open no socket, read no clock and start no event loop: every time-dependent call
takes ``now`` (seconds) as an argument, so the same code runs in the daemons (real time)
and in the virtual-time experiment runner.  ``daemon``, ``realtime`` and ``recorder``
are the runtime around them (sockets, timers, files, processes).
"""

__version__ = "0.1.0"
