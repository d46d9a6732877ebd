"""What a message may say and still be believed: the bounds a decoded STATE or ERRORS must
satisfy before anything uses it (docs/protocol.md, receive check 6).

An integrity check catches a corrupted datagram; these bounds catch a finite but absurd
value that a peer (buggy, hostile, or a relay that rewrites and re-checksums) sends, before
it reaches a core, so one such message can neither move the slave nor disable a device.
The bounds are wide: they refuse only what no Phantom Omni can do.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from ..model.dynamics import JointLimits
from .schemes import max_extension, scheme_codes

# the device's joint ranges plus a margin for encoders, offsets and a slave past its stop
RANGE_MARGIN = 0.2          # rad
MAX_SPEED = 30.0            # rad/s: far above a hand's flick (a few rad/s); the slave holds at 8
MAX_ACCEL = 5000.0          # rad/s^2: the estimator's output under a hard impact stays well below
STATUSES = (0, 1, 2, 3)     # SlaveMode values
MAX_ENERGY = 1.0e6          # J: an Omni's motors (< 1 W) would need some 12 days to put this in
# the scheme codes and the bound on the value a scheme sends beside the energies (the wave
# variables of ``wave``) come from the schemes' registration (common.core.schemes), read
# when a Bounds is made (an endpoint's start)


@dataclass(frozen=True)
class Bounds:
    limits: JointLimits = JointLimits()
    margin: float = RANGE_MARGIN
    max_speed: float = MAX_SPEED
    max_accel: float = MAX_ACCEL

    def __post_init__(self) -> None:
        object.__setattr__(self, "codes", scheme_codes())
        object.__setattr__(self, "max_wave", max_extension())
        lim, m = self.limits, self.margin
        lo = tuple(a - m for a in lim.lower)
        hi = tuple(b + m for b in lim.upper)
        object.__setattr__(self, "_q", lo + hi)
        # an error e = q_m - q_s spans at most the widened range of its joint
        object.__setattr__(self, "_e", tuple(h - lo_ for lo_, h in zip(lo, hi)))
        # the same bounds for the compiled decoder (common/model/_wire.c): q lo[3], q hi[3],
        # speed, acceleration, e span[3], error speed, error acceleration, energy, wave, the
        # largest scheme code
        object.__setattr__(self, "packed", struct.pack(
            "16d", *lo, *hi, self.max_speed, self.max_accel, *self._e, 2.0 * self.max_speed, 2.0 * self.max_accel,
            MAX_ENERGY, self.max_wave, float(max(self.codes))))

    def _extension(self, p, first: int) -> str | None:
        """energy[3], wave[3] from ``first``, then the scheme code."""
        e1, e2, e3, w1, w2, w3 = p[first:first + 6]
        if not (0.0 <= e1 <= MAX_ENERGY and 0.0 <= e2 <= MAX_ENERGY and 0.0 <= e3 <= MAX_ENERGY):
            return "implausible_energy"
        mw = self.max_wave
        if not (-mw <= w1 <= mw and -mw <= w2 <= mw and -mw <= w3 <= mw):
            return "implausible_wave"
        if p[first + 6] not in self.codes:
            return "implausible_scheme"
        return None

    def state(self, p) -> str | None:
        """``p``: q1..3, qd1..3, qdd1..3, energy1..3, wave1..3, scheme of a STATE.  None if
        believable, else why not."""
        lo1, lo2, lo3, hi1, hi2, hi3 = self._q
        if not (lo1 <= p[0] <= hi1 and lo2 <= p[1] <= hi2 and lo3 <= p[2] <= hi3):
            return "implausible_position"
        v, a = self.max_speed, self.max_accel
        if not (-v <= p[3] <= v and -v <= p[4] <= v and -v <= p[5] <= v):
            return "implausible_velocity"
        if not (-a <= p[6] <= a and -a <= p[7] <= a and -a <= p[8] <= a):
            return "implausible_acceleration"
        return self._extension(p, 9)

    def errors(self, p) -> str | None:
        """``p``: e1..3, ed1..3, edd1..3, status, energy1..3, wave1..3, scheme of an ERRORS."""
        s1, s2, s3 = self._e
        if not (-s1 <= p[0] <= s1 and -s2 <= p[1] <= s2 and -s3 <= p[2] <= s3):
            return "implausible_position"
        v, a = 2.0 * self.max_speed, 2.0 * self.max_accel  # differences of two believable values
        if not (-v <= p[3] <= v and -v <= p[4] <= v and -v <= p[5] <= v):
            return "implausible_velocity"
        if not (-a <= p[6] <= a and -a <= p[7] <= a and -a <= p[8] <= a):
            return "implausible_acceleration"
        if p[9] not in STATUSES:
            return "implausible_status"
        return self._extension(p, 10)
