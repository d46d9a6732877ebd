"""Messages exchanged by the master and slave cores (SI units).

Immutable named tuples rather than frozen dataclasses: one of each is built
every tick, and a frozen dataclass costs several times more to construct.
"""

from __future__ import annotations

from typing import Final, NamedTuple

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)

# Named tuples built on the hot path go through ``new`` (tuple.__new__, what namedtuple's
# _make does): the generated __new__ is a Python-level call and costs twice as much.
new: Final = tuple.__new__


class MasterState(NamedTuple):
    """Master -> slave: the operator-side robot's state (Section 4)."""

    seq: int
    """Sequence number of this state, increasing by one per master tick."""
    t_send: float
    """Master's clock when sent, s."""
    q: Vec3
    """theta_m, rad."""
    qd: Vec3
    """theta_m', rad/s (estimated)."""
    qdd: Vec3
    """theta_m'', rad/s^2 (estimated)."""
    energy: Vec3 = ZERO3
    """E_in of the master port per joint, J: the energy the master has put into the
    channel so far (every scheme; common.core.schemes)."""
    wave: Vec3 = ZERO3
    """The wave variable u_m per joint, sqrt(W) (scheme wave only; else zero)."""


class SlaveErrors(NamedTuple):
    """Slave -> master: the slave's errors e_s = theta_m - theta_s and derivatives (eqs 21-23)."""

    seq: int
    """Sequence number of this message (slave's own counter)."""
    t_send: float
    """Slave's clock when sent, s."""
    answers: int
    """seq of the MasterState these errors were computed from."""
    e: Vec3
    """e_s, rad."""
    ed: Vec3
    """e_s', rad/s."""
    edd: Vec3
    """e_s'', rad/s^2."""
    status: int = 0
    """Slave status code (0 = tracking; see common.teleop.SlaveMode)."""
    energy: Vec3 = ZERO3
    """E_in of the slave port per joint, J (every scheme)."""
    wave: Vec3 = ZERO3
    """The wave variable v_s per joint (scheme wave only; else zero)."""
