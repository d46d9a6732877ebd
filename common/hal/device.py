"""The device interface every backend implements and its lifecycle (the registry of backends:
``common.hal.backends``).

Lifecycle (after ros2_control's hardware_interface)::

    UNCONFIGURED --configure--> INACTIVE --activate--> ACTIVE
    ACTIVE --deactivate--> INACTIVE;  any --shutdown--> FINALIZED
    any --(backend failure)--> FAULT --deactivate/shutdown--> ...

The whole table is ``TRANSITIONS`` below.  Lifecycle calls are the slow path
and raise ``DeviceError`` on misuse or failure.  ``read``/``write`` are the hot
path: they never raise, they return a ``Status``; a backend that fails there
moves to FAULT and from then on ignores torque commands, so the loop falls
back to a safe command by construction.

Torques are in N*m and angles in rad at this interface; a backend converts to
its device's units at its own edge (OpenHaptics: mN*m).
"""

from __future__ import annotations

import enum
import math
from typing import Any, Callable, ClassVar, Final

try:
    from mypy_extensions import mypyc_attr
except ImportError:  # the decorator speaks only to the compiler (common.model.compiled)
    def mypyc_attr(*args: Any, **kwargs: Any) -> Callable[[Any], Any]:  # type: ignore[misc]
        return lambda cls: cls

Vec3 = tuple[float, float, float]

# The Phantom Omni's figures, shared by its backends.
# Encoder resolution: the Omni's nominal position resolution is about 0.055 mm
# at the stylus (> 450 dpi); over the 0.135 m links that is ~4e-4 rad per count.
DEFAULT_ENCODER_QUANTUM: Final = 4.0e-4
# Torque limit per joint, N*m.  The Omni exerts at most 3.3 N at the stylus;
# through 0.135 m links that is ~0.45 N*m; we keep a margin below it.
DEFAULT_TORQUE_LIMIT: Vec3 = (0.35, 0.35, 0.35)


class DeviceError(Exception):
    """A device could not be loaded, configured, activated or shut down."""


class Lifecycle(enum.Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FAULT = "fault"
    FINALIZED = "finalized"


TRANSITIONS: Final[dict[tuple[Lifecycle, str], Lifecycle]] = {
    (Lifecycle.UNCONFIGURED, "configure"): Lifecycle.INACTIVE,
    (Lifecycle.INACTIVE, "activate"): Lifecycle.ACTIVE,
    (Lifecycle.ACTIVE, "deactivate"): Lifecycle.INACTIVE,
    (Lifecycle.INACTIVE, "deactivate"): Lifecycle.INACTIVE,
    (Lifecycle.FAULT, "deactivate"): Lifecycle.INACTIVE,
    (Lifecycle.UNCONFIGURED, "shutdown"): Lifecycle.FINALIZED,
    (Lifecycle.INACTIVE, "shutdown"): Lifecycle.FINALIZED,
    (Lifecycle.ACTIVE, "shutdown"): Lifecycle.FINALIZED,
    (Lifecycle.FAULT, "shutdown"): Lifecycle.FINALIZED,
    (Lifecycle.FINALIZED, "shutdown"): Lifecycle.FINALIZED,
}


class Status(enum.IntEnum):
    OK = 0
    NOT_ACTIVE = 1      # read works, torque is not applied (device not active)
    SATURATED = 2       # torque applied after clipping to the device limits
    REJECTED = 3        # non-finite torque: zero applied instead
    FAULT = 4           # backend failure: zero torque, device needs deactivate


# enum members read on every write, held in C statics (compiled, Status.OK is a lookup in
# the class's dict each time)
_STATUS_OK: Final = Status.OK
_STATUS_SATURATED: Final = Status.SATURATED
_STATUS_REJECTED: Final = Status.REJECTED
_NAN: Final = float("nan")
# not Final: built from another Final, mypyc (one extension per module) left it unset when a
# subclass compiled into another module called the method that reads it ("value for final
# name was not set"); a plain global is one lookup, and only a recorded row asks for it
NO_OPERATOR: tuple[float, float, float, float, float] = (_NAN, _NAN, _NAN, _NAN, _NAN)
"""A trace's operator columns where no simulated person holds the device."""


class JointReading:
    """One sample of the joints (a plain class rather than a named tuple: compiled, its
    angles stay unboxed floats from the backend to the core)."""

    def __init__(self, t: float, q: Vec3, status: Status) -> None:
        self.t = t
        """Time of the sample on the caller's clock, s."""
        self.q = q
        """Joint angles, rad."""
        self.status = status

    def __repr__(self) -> str:
        return f"JointReading(t={self.t}, q={self.q}, status={self.status!r})"


@mypyc_attr(allow_interpreted_subclasses=True)  # a backend outside the compiled group may know the truth too
class GroundTruth:
    """What a backend knows of the world that no device reports: the simulator's true angles,
    the obstacles touched, the environment's torque, what its simulated operator felt.  An
    optional capability (``Device.truth``, as ros2_control's optional state interfaces):
    hardware has none, and nothing that runs on hardware needs it.  Virtual runs and the
    recorder's rows read it where it exists."""

    def true_position(self) -> Vec3:
        """The joint angles without measurement error, rad."""
        raise NotImplementedError

    def contact_mask(self) -> int:
        """Bit i set while obstacle i is touched."""
        return 0

    def env_torque(self) -> Vec3:
        """The environment's torque on the joints (obstacles, or the operator's hand), N*m."""
        return (0.0, 0.0, 0.0)

    def operator_audit(self) -> tuple[float, float, float, float, float]:
        """What a simulated operator holding the device felt and did, for a trace: (felt1,
        felt2, felt3 in N*m, state code, script clock in s; common/hal/sim/environment.py);
        NaN where no simulated person holds it (the slave)."""
        return NO_OPERATOR

    def scene(self) -> list[dict]:
        """The obstacles around the device as plain dicts for a 3D view: {"type": "sponge",
        "point", "normal", "stiffness"} or {"type": "joint_wall", "joint" (1-3), "position"
        (rad), "side"}."""
        return []


@mypyc_attr(allow_interpreted_subclasses=True)  # the backends outside the compiled group subclass it
class Device:
    """Base class of HAL backends.  Subclasses implement ``read``, ``write`` and the ``_on_*``
    hooks; everything else here has a meaning on every backend, so the caller never asks
    a backend what it has."""

    # a class attribute proper: compiled code reading ``device.name`` then asks the class,
    # so an interpreted backend's own name (openhaptics) is what it reads
    name: ClassVar[str] = "device"
    kernel: str | None = None
    """Which physics step runs (simulated backends: "compiled" or "python"); None on hardware."""
    clutched = 0
    """1 while a master's clutch is pressed (``common.hal.clutch``); 0 on a device without one."""
    feedback_gain = 1.0
    """The gain applied to the master's feedback this tick (``common.hal.clutch``), 0..1."""
    clutch_offset: Vec3 = (0.0, 0.0, 0.0)
    """What the clutch has put between the device and the core: device = core's q + offset, rad."""

    def __init__(self, torque_limit: Vec3) -> None:
        if len(torque_limit) != 3 or not all(math.isfinite(v) and v > 0 for v in torque_limit):
            raise DeviceError(f"torque_limit must be 3 positive numbers, got {torque_limit}")
        self.torque_limit: Vec3 = tuple(float(v) for v in torque_limit)  # type: ignore[assignment]
        self.state = Lifecycle.UNCONFIGURED
        self.fault_reason: str | None = None
        self.last_fault: str | None = None
        self.applied: Vec3 = (0.0, 0.0, 0.0)
        """The torque the device was last commanded after clipping to its limits, N*m."""
        self.truth: GroundTruth | None = None
        """What the backend knows that no encoder reports (a simulator: ``GroundTruth``), an
        optional capability: None on hardware, which cannot know."""

    # -- lifecycle -----------------------------------------------------------------
    def _transition(self, event: str) -> None:
        target = TRANSITIONS.get((self.state, event))
        if target is None:
            raise DeviceError(f"{self.name}: cannot {event} while {self.state.value}")
        hook = getattr(self, f"_on_{event}")
        hook()
        self.state = target
        if event in ("deactivate", "configure"):
            self.fault_reason = None

    def configure(self) -> None:
        self._transition("configure")

    def activate(self) -> None:
        self._transition("activate")

    def deactivate(self) -> None:
        self._transition("deactivate")

    def shutdown(self) -> None:
        self._transition("shutdown")

    def _fault(self, reason: str) -> None:
        self.state = Lifecycle.FAULT
        self.fault_reason = reason
        self.last_fault = reason  # kept through deactivate, for the summary

    @property
    def enabled(self) -> bool:
        return self.state is Lifecycle.ACTIVE

    def sync_clock(self, now: float) -> None:
        """Join the caller's clock at its first tick (a simulator starts integrating from
        here); hardware keeps its own time: nothing to do."""

    def start_scenario(self, now: float) -> None:
        """The scenario's time zero (a simulated operator starts its script, obstacles
        their clock); nothing to do on hardware."""

    def button_pressed(self) -> bool:
        """The device's clutch button (a stylus button on OpenHaptics); False where none."""
        return False

    def diagnostics(self) -> dict:
        """Counters of the backend for the summary (the OpenHaptics servo's); {} when none."""
        return {}

    # -- hot path --------------------------------------------------------------
    def saturate(self, tau: Vec3) -> tuple[Vec3, Status]:
        """Clip to the torque limits; replace a non-finite command by zero."""
        t1, t2, t3 = tau
        l1, l2, l3 = self.torque_limit
        if -l1 <= t1 <= l1 and -l2 <= t2 <= l2 and -l3 <= t3 <= l3:  # the usual case (NaN fails every test)
            return (t1, t2, t3), _STATUS_OK
        if not (math.isfinite(t1) and math.isfinite(t2) and math.isfinite(t3)):
            return (0.0, 0.0, 0.0), _STATUS_REJECTED
        c1 = l1 if t1 > l1 else (-l1 if t1 < -l1 else t1)
        c2 = l2 if t2 > l2 else (-l2 if t2 < -l2 else t2)
        c3 = l3 if t3 > l3 else (-l3 if t3 < -l3 else t3)
        if c1 != t1 or c2 != t2 or c3 != t3:
            return (c1, c2, c3), _STATUS_SATURATED
        return (c1, c2, c3), _STATUS_OK

    def read(self, now: float) -> JointReading:  # pragma: no cover - abstract
        raise NotImplementedError

    def write(self, tau: Vec3, now: float) -> Status:  # pragma: no cover - abstract
        raise NotImplementedError

    # -- hooks -----------------------------------------------------------------
    def _on_configure(self) -> None:
        pass

    def _on_activate(self) -> None:
        pass

    def _on_deactivate(self) -> None:
        pass

    def _on_shutdown(self) -> None:
        pass
