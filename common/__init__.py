"""Shared core of the bilateral teleoperation stack: model, laws, estimation, link, config.

The model, the control laws, the estimator, the protocol, the delay line and the safety
tables open no socket, read no clock and start no event loop: every time-dependent call
takes ``now`` (seconds) as an argument, so the same code runs in the daemons (real time)
and in the virtual-time experiment runner.  ``daemon``, ``realtime`` and ``recorder``
are the runtime around them (sockets, timers, files, processes).
"""

import os as _os

__version__ = "0.1.0"

# numpy's OpenBLAS starts a thread per core when numpy is imported, and those threads spin
# after every matrix call: 4.7 % of a virtual run's CPU samples, on the second core, the
# one the trace writer and a sweep's other worker need.  The arrays here are small (three
# joints, a trace of some 10^5 rows); one thread serves them.  A value already set stays,
# and numpy imported before this package keeps what it started with.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
