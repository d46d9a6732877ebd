"""Messages exchanged by the master and slave cores (SI units).

Plain classes whose fields are set once, at construction, and never changed: compiled with
the loop's modules (mypyc), their vectors are stored as unboxed floats, so a core builds a
message and reads one without a Python object per vector.  (Named tuples were the choice
of the interpreted code: there, they cost least to build.)  Two messages are equal when
every field is.  Their fields are those the datagram's declaration (``datagram``) names for
the message (``FIELDS``; tests hold each constructor to them).
"""

from __future__ import annotations

from typing import ClassVar

from . import datagram

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)

class _Fields:
    """Equality and repr by the fields ``FIELDS`` names, in that order (tests compare
    messages and logs print them; no tick does either)."""

    FIELDS: ClassVar[tuple[str, ...]] = ()

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(getattr(self, f) == getattr(other, f) for f in self.FIELDS)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(" + ", ".join(f"{f}={getattr(self, f)}" for f in self.FIELDS) + ")"


class MasterState(_Fields):
    """Master -> slave: the operator-side robot's state (Section 4)."""

    FIELDS: ClassVar[tuple[str, ...]] = datagram.STATE.message_fields

    def __init__(self, seq: int, t_send: float, q: Vec3, qd: Vec3, qdd: Vec3, energy: Vec3 = ZERO3,
                 wave: Vec3 = ZERO3) -> None:
        self.seq = seq
        """Sequence number of this state, increasing by one per master tick."""
        self.t_send = t_send
        """Master's clock when sent, s."""
        self.q = q
        """theta_m, rad."""
        self.qd = qd
        """theta_m', rad/s (estimated)."""
        self.qdd = qdd
        """theta_m'', rad/s^2 (estimated)."""
        self.energy = energy
        """E_in of the master port per joint, J: the energy the master has put into the
        channel so far (every scheme; common.core.schemes)."""
        self.wave = wave
        """The wave variable u_m per joint, sqrt(W) (scheme wave only; else zero)."""


class SlaveErrors(_Fields):
    """Slave -> master: the slave's errors e_s = theta_m - theta_s and derivatives (eqs 21-23)."""

    FIELDS: ClassVar[tuple[str, ...]] = datagram.ERRORS.message_fields

    def __init__(self, seq: int, t_send: float, answers: int, e: Vec3, ed: Vec3, edd: Vec3, status: int = 0,
                 energy: Vec3 = ZERO3, wave: Vec3 = ZERO3) -> None:
        self.seq = seq
        """Sequence number of this message (slave's own counter)."""
        self.t_send = t_send
        """Slave's clock when sent, s."""
        self.answers = answers
        """seq of the MasterState these errors were computed from."""
        self.e = e
        """e_s, rad."""
        self.ed = ed
        """e_s', rad/s."""
        self.edd = edd
        """e_s'', rad/s^2."""
        self.status = status
        """Slave status code (0 = tracking; see common.core.safety.SlaveMode)."""
        self.energy = energy
        """E_in of the slave port per joint, J (every scheme)."""
        self.wave = wave
        """The wave variable v_s per joint (scheme wave only; else zero)."""
