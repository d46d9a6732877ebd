"""What a message may say and still be believed: the bounds a decoded STATE or ERRORS must
satisfy before anything uses it (docs/protocol.md, receive check 5).

An integrity check catches a corrupted datagram; these bounds catch a finite but absurd
value that a peer (buggy, hostile, or a relay that rewrites and re-checksums) sends, before
it reaches a core, so one such message can neither move the slave nor disable a device.
The bounds are wide: they refuse only what no Phantom Omni can do.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from ..model.dynamics import JointLimits
from . import datagram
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
    """The values of each bound that ``datagram`` names (a field's ``check``), and the checks
    of a decoded message's fields against them, derived from the declaration."""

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
        span = tuple(h - lo_ for lo_, h in zip(lo, hi))  # an error e = q_m - q_s spans the widened range
        v, a = self.max_speed, self.max_accel
        # per bound of a float field: (lo, hi) per element; of an int field: its allowed values
        ranges: dict[str, tuple[tuple[float, float], ...]] = {
            "joint_range": tuple(zip(lo, hi)),
            "speed": ((-v, v),) * 3, "accel": ((-a, a),) * 3,
            "error_span": tuple((-s, s) for s in span),
            # the errors' derivatives are differences of two believable values
            "error_speed": ((-2.0 * v, 2.0 * v),) * 3, "error_accel": ((-2.0 * a, 2.0 * a),) * 3,
            "energy": ((0.0, MAX_ENERGY),) * 3, "wave": ((-self.max_wave, self.max_wave),) * 3}
        sets: dict[str, frozenset[int]] = {"status": frozenset(STATUSES), "scheme": frozenset(self.codes)}
        checks: dict[int, tuple] = {}
        packed = []
        for code, msg in datagram.MESSAGES.items():
            rows = []
            for at, f in msg.checked:
                j = at - msg.at(f.name)  # which element of the field
                allowed = sets[f.check] if f.kind == datagram.INT else None
                lo_hi = (0.0, 0.0) if allowed is not None else ranges[f.check][j]
                rows.append((at, "implausible_" + f.reason, lo_hi[0], lo_hi[1], allowed))
                if allowed is not None:
                    if not all(0 <= c < 64 for c in allowed):
                        raise ValueError(f"{f.name}: the codes {sorted(allowed)} must lie in 0..63")
                    packed.append(struct.pack("<Q8x", sum(1 << c for c in allowed)))  # a set as a bit mask
                else:
                    packed.append(struct.pack("<2d", *lo_hi))
            checks[code] = tuple(rows)
        object.__setattr__(self, "_checks", checks)
        # the same bounds for the compiled decoder (common/model/_wire.c), in the order of
        # datagram.table()'s checked elements: a float's lo and hi, or an int's allowed set
        object.__setattr__(self, "packed", b"".join(packed))

    def refusal(self, mtype: int, d) -> str | None:
        """``d``: a decoded message (``wire.decode``'s tuple, finite floats).  None if
        believable, else why not: the reason of its first implausible field."""
        for at, why, lo, hi, allowed in self._checks[mtype]:
            v = d[at]
            if allowed is not None:
                if v not in allowed:
                    return why
            elif not lo <= v <= hi:
                return why
        return None

    def state(self, p) -> str | None:
        """``p``: a STATE's payload (its fields after the header, in their order)."""
        return self.refusal(datagram.STATE.code, (0,) * (datagram.HEADER_LEN - 1) + tuple(p))

    def errors(self, p) -> str | None:
        """``p``: an ERRORS' payload."""
        return self.refusal(datagram.ERRORS.code, (0,) * (datagram.HEADER_LEN - 1) + tuple(p))
