"""Safety states of the slave and the master, all transitions in one table each (docs/safety.md).

Slave::

    WAITING --state--> RESUMING --caught_up--> TRACKING
    TRACKING/RESUMING --link_lost--> HOLD --state--> RESUMING
    any --limit (speed or joint range)--> HOLD (latched until quiet for ``quiet_s``)

HOLD and WAITING command gravity compensation with damping, tau = N(q) - D q', which
moves nothing by itself.  RESUMING tracks a reference that starts at the slave's own
pose and walks to the master's at a bounded speed, with the torque blended in from
the hold torque over ``ramp_s``: the slave never snaps to a far-away master pose and
its torque never steps.

Master::

    WAITING --link_up--> FEEDBACK --link_lost--> NO_FEEDBACK --link_up--> FEEDBACK

Without the link the master's feedback is zero; when the link returns the feedback is
multiplied by a ramp from 0 to 1 over ``ramp_s``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Final


class SlaveMode(enum.IntEnum):
    TRACKING = 0   # eq 24 on the latest master state
    HOLD = 1       # gravity compensation with damping
    RESUMING = 2   # bounded-speed rendezvous with the master pose, torque ramped in
    WAITING = 3    # no master state yet (also a hold)


SLAVE_TRANSITIONS: Final[dict[tuple[SlaveMode, str], SlaveMode]] = {
    (SlaveMode.WAITING, "state"): SlaveMode.RESUMING,
    (SlaveMode.HOLD, "state"): SlaveMode.RESUMING,
    (SlaveMode.RESUMING, "state"): SlaveMode.RESUMING,
    (SlaveMode.TRACKING, "state"): SlaveMode.TRACKING,
    (SlaveMode.RESUMING, "caught_up"): SlaveMode.TRACKING,
    (SlaveMode.TRACKING, "link_lost"): SlaveMode.HOLD,
    (SlaveMode.RESUMING, "link_lost"): SlaveMode.HOLD,
    (SlaveMode.HOLD, "link_lost"): SlaveMode.HOLD,
    (SlaveMode.WAITING, "link_lost"): SlaveMode.WAITING,
    (SlaveMode.TRACKING, "limit"): SlaveMode.HOLD,
    (SlaveMode.RESUMING, "limit"): SlaveMode.HOLD,
    (SlaveMode.HOLD, "limit"): SlaveMode.HOLD,
    (SlaveMode.WAITING, "limit"): SlaveMode.WAITING,
}


class MasterMode(enum.IntEnum):
    FEEDBACK = 0
    NO_FEEDBACK = 1
    WAITING = 3


MASTER_TRANSITIONS: Final[dict[tuple[MasterMode, str], MasterMode]] = {
    (MasterMode.WAITING, "link_up"): MasterMode.FEEDBACK,
    (MasterMode.NO_FEEDBACK, "link_up"): MasterMode.FEEDBACK,
    (MasterMode.FEEDBACK, "link_up"): MasterMode.FEEDBACK,
    (MasterMode.FEEDBACK, "link_lost"): MasterMode.NO_FEEDBACK,
    (MasterMode.NO_FEEDBACK, "link_lost"): MasterMode.NO_FEEDBACK,
    (MasterMode.WAITING, "link_lost"): MasterMode.WAITING,
}


@dataclass(frozen=True)
class SafetySettings:
    """Limits and timing of the safe states (SI units)."""

    ramp_s: float = 0.3
    """Torque blend-in after a hold, s (both sides)."""
    resume_speed: float = 0.5
    """Speed of the slave's rendezvous reference, rad/s."""
    caught_up: float = 0.01
    """Distance under which the rendezvous hands over to eq 24, rad (0.57 deg)."""
    max_speed: float = 8.0
    """Slave joint speed past which it holds, rad/s."""
    range_margin: float = 0.02
    """How far past the joint range the measured angle may be before the slave holds, rad."""
    quiet_s: float = 0.5
    """After a limit trip, the slave stays in hold until this long within the limits, s."""

    def __post_init__(self) -> None:
        for name in ("ramp_s", "resume_speed", "caught_up", "max_speed", "quiet_s"):
            v = getattr(self, name)
            if not v > 0:
                raise ValueError(f"safety.{name} must be positive, got {v}")
        if not self.range_margin >= 0:
            raise ValueError(f"safety.range_margin must not be negative, got {self.range_margin}")
