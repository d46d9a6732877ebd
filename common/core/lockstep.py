"""Both sides in one process, in lockstep on two delay lines: the virtual runner's tick.

Every tick, in this order: the datagrams the slave->master line releases into the master
side, the master side's tick (its datagrams into the master->slave line), the datagrams
that line releases into the slave side, the slave side's tick (its datagrams into the
slave->master line).  Every message goes through the endpoints' encoder and decoder.

This is the loop of ``common.experiments.virtual`` moved into the compiled group (the
interpreter spent some 15 % of a run on the loop itself): ``run`` ticks a span and appends
one trace row per tick, appended by the caller's function (the trace's layout is the
caller's, ``TRACE_COLUMNS`` and ``EXTRA_COLUMNS``).  The caller keeps what a run needs
between spans (the rows it hands on, the progress bar, a probe).
"""

from __future__ import annotations

from typing import Any, Callable

from ..hal.sim.plant import SimulatedOmni
from .delay import DelayLine
from .side import MasterSide, SlaveSide

Tamper = Callable[[str, bytes, float], Any]
"""``tamper(way, datagram, t)``: what the receiver is handed instead (bytes), or None to drop it."""


class Lockstep:
    """Two sides on simulated devices, ticked together at ``t = i * period``."""

    def __init__(self, master: MasterSide, slave: SlaveSide, mdev: SimulatedOmni, sdev: SimulatedOmni,
                 m2s: DelayLine, s2m: DelayLine, period: float, tamper: Tamper | None = None) -> None:
        self.master = master
        self.slave = slave
        self.mdev = mdev
        self.sdev = sdev
        self.m2s = m2s
        self.s2m = s2m
        self.period = period
        self.tamper = tamper

    def step(self, t: float) -> None:
        """One tick of both sides at ``t``."""
        self._deliver(self.s2m, "slave->master", self.master, t)
        m2s = self.m2s
        for d in self.master.tick(t):
            m2s.send(d, t)
        self._deliver(m2s, "master->slave", self.slave, t)
        s2m = self.s2m
        for d in self.slave.tick(t):
            s2m.send(d, t)

    def _deliver(self, line: DelayLine, way: str, side: MasterSide | SlaveSide, t: float) -> None:
        """What ``line`` releases at ``t`` into ``side``, through the tamper when there is one."""
        tamper = self.tamper
        for d in line.receive(t, self.period):
            if tamper is not None:
                d = tamper(way, d, t)
                if d is None:
                    continue
            side.receive_datagram(d, t)

    def run(self, start: int, stop: int, rows: bytearray, append: Callable[..., None],
            extra: bytearray | None = None) -> None:
        """Ticks ``start`` to ``stop - 1``; after each, its trace row (``TRACE_COLUMNS``)
        appended to ``rows`` by ``append(rows, *values)`` (float64 each) and, with ``extra``,
        its extra row (``EXTRA_COLUMNS``) to ``extra`` by the same ``append``."""
        period = self.period
        mcore, score = self.master.mcore, self.slave.score
        mdev, sdev = self.mdev, self.sdev
        for i in range(start, stop):
            t = i * period
            self.step(t)
            qm, qs = mdev.true_position(), sdev.true_position()
            em, es = mcore.e, score.e
            ta, th = sdev.applied, mdev.applied
            env = sdev.env_torque
            mask = sdev.contact_mask
            hand = mdev.env_torque
            op = mdev.operator_audit()
            append(rows, t, qm[0], qm[1], qm[2], qs[0], qs[1], qs[2], em[0], em[1], em[2], es[0], es[1], es[2],
                   ta[0], ta[1], ta[2], th[0], th[1], th[2], mask != 0, mcore.latest is not None, mask,
                   mcore.observer.total(), score.observer.total(), env[0], env[1], env[2],
                   hand[0], hand[1], hand[2], op[0], op[1], op[2], op[3], op[4])
            if extra is not None:
                vm, vs = mcore.last[1], score.last[1]
                append(extra, vm[0], vm[1], vm[2], vs[0], vs[1], vs[2], int(mcore.mode), int(score.mode),
                       self.slave.link_ok, self.slave.faults)
