"""Bilateral schemes beyond the paper's, and the energy observers every scheme carries
(docs/schemes.md has the equations and the citations).

* ``paper``: eqs 24 and 25 as printed; the observers are computed, never acted on.
* ``tdpa``: the time-domain passivity approach for a position-position architecture
  (Hannaford & Ryu 2002; Artigas, Ryu & Preusche, Presence 19(5), 2010): a passivity
  observer at each port, the ports' input energies exchanged in the datagrams, an
  impedance passivity controller at the master (the coupling torque scaled, F'/F in [0, 1])
  and an admittance one at the slave (the reference velocity scaled, v'/v in [0, 1]),
  with the slave's reference integrated from v' and a drift compensator that spends only
  energy the observer has.
* ``wave``: wave variables (Niemeyer & Slotine, IJRR 23(9), 2004): u = (F + b v)/sqrt(2b)
  forward, v = (F - b v)/sqrt(2b) back, per joint, passive for any constant delay; the
  incoming waves low-pass filtered (a filter of gain <= 1 keeps passivity), and a drift
  correction that only ever takes energy out of the incoming wave.

Ports and their power (the same definitions for every scheme, so their numbers compare):
the master port is (theta_m', tau_c,m), tau_c,m the torque the scheme applies to the
master beyond its gravity compensation; the slave port is (v_ref, F_s), v_ref the reference
velocity the slave's controller follows (theta_m' as received for ``paper``, v' for
``tdpa``, x_sd' for ``wave``) and F_s the slave's torque beyond its gravity compensation.
Power out of the channel P = F * v per joint; E_out sums its positive part, E_in its
negative part.  The observer at a port is W = E_in(peer, latest received) - E_out: what the
peer has put in minus what this port has let out, per joint, >= 0 while passive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
SCHEMES: Final = ("paper", "tdpa", "wave")
SCHEME_CODES: Final = {name: i for i, name in enumerate(SCHEMES)}


@dataclass(frozen=True)
class TdpaSettings:
    passivity_control: bool = True   # false: the observers only watch (for comparison and tests)
    drift_compensation: bool = True
    drift_gain: float = 2.0          # 1/s: v_dc = k (theta_m - r), the gap closed at this rate
    drift_max_speed: float = 0.5     # rad/s: at most this much extra reference speed


@dataclass(frozen=True)
class WaveSettings:
    impedance: Vec3 = (0.1, 0.1, 0.05)   # b per joint, N*m*s/rad (docs/schemes.md: why not more)
    filter_hz: float = 15.0              # first-order low-pass of the incoming waves
    drift_correction: bool = True
    drift_gain: float = 2.0              # 1/s


@dataclass(frozen=True)
class SchemeSettings:
    name: str = "paper"
    tdpa: TdpaSettings = field(default_factory=TdpaSettings)
    wave: WaveSettings = field(default_factory=WaveSettings)

    def __post_init__(self) -> None:
        if self.name not in SCHEMES:
            raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}, got {self.name!r}")

    @property
    def code(self) -> int:
        return SCHEME_CODES[self.name]


class PortObserver:
    """The passivity observer of one port, per joint (Hannaford & Ryu 2002)."""

    __slots__ = ("e_in", "e_out", "peer_in", "ignored")

    def __init__(self) -> None:
        self.e_in = [0.0, 0.0, 0.0]
        self.e_out = [0.0, 0.0, 0.0]
        self.peer_in = [0.0, 0.0, 0.0]
        self.ignored = 0  # peer values lower than one already taken (reordered or stale): ignored

    def take_peer(self, energy: Vec3) -> None:
        """The peer's E_in only ever grows; an older (smaller) value never lowers what we know."""
        p = self.peer_in
        e0, e1, e2 = energy
        if e0 >= p[0] and e1 >= p[1] and e2 >= p[2]:  # the usual case: it only grew
            p[0], p[1], p[2] = e0, e1, e2
            return
        for i, e in enumerate(energy):
            if e > p[i]:
                p[i] = e
            elif e < p[i]:
                self.ignored += 1

    def w(self, i: int) -> float:
        return self.peer_in[i] - self.e_out[i]

    def total(self) -> float:
        p, o = self.peer_in, self.e_out
        return (p[0] - o[0]) + (p[1] - o[1]) + (p[2] - o[2])

    def scale(self, i: int, power: float, dt: float) -> float:
        """The passivity controller's factor in [0, 1]: the most of ``power`` (out of the
        channel) this tick that keeps the observer >= 0."""
        out = power * dt
        if out <= 0.0:
            return 1.0
        w = self.peer_in[i] - self.e_out[i]
        if w >= out:
            return 1.0
        # a hair under the exact ratio: the observer stays >= 0 through the rounding of beta * power * dt
        return (w / out) * (1.0 - 1e-12) if w > 0.0 else 0.0

    def account(self, i: int, power: float, dt: float) -> None:
        if power > 0.0:
            self.e_out[i] += power * dt
        else:
            self.e_in[i] -= power * dt

    def account3(self, p0: float, p1: float, p2: float, dt: float) -> None:
        """``account`` for the three joints at once (the observe-only path, every tick)."""
        o, n = self.e_out, self.e_in
        if p0 > 0.0:
            o[0] += p0 * dt
        else:
            n[0] -= p0 * dt
        if p1 > 0.0:
            o[1] += p1 * dt
        else:
            n[1] -= p1 * dt
        if p2 > 0.0:
            o[2] += p2 * dt
        else:
            n[2] -= p2 * dt

    def energy(self) -> Vec3:
        e = self.e_in
        return (e[0], e[1], e[2])


def wave_alpha(filter_hz: float, dt: float) -> float:
    """The step of a first-order low-pass: exact for a hold of dt, gain <= 1 at every frequency."""
    return 1.0 - math.exp(-2.0 * math.pi * filter_hz * dt) if dt > 0.0 else 0.0


def limit_wave(corrected: float, incoming: float) -> float:
    """Niemeyer & Slotine's rule for a drift correction: the corrected wave never carries
    more energy than the incoming one (|u'| <= |u|)."""
    m = abs(incoming)
    if corrected > m:
        return m
    if corrected < -m:
        return -m
    return corrected
