"""Clutch (indexing) and feedback gain, a layer between any master backend and the core.

The layer is itself a ``Device`` wrapping the backend, so the side and the core are the
same with or without it:

* **clutch**: while pressed the core is handed the pose it had when the clutch went in
  (held still, so the slave holds its pose) and the device gets no feedback torque (the
  master moves freely in the person's hand).  On release the offset between the device
  and what the core sees grows by the way the device moved meanwhile and is kept, so the
  core's pose (and the slave, which tracks it) never jumps: the indexing of haptic
  masters (dVRK, sawIntuitiveResearchKit #122).  The feedback comes back over
  ``reengage_s`` from zero (a smooth re-engage, no step in the hand).
* **feedback gain**: the core's torque times a gain in [0, 1] (force scaling), settable
  while running; a change is slewed over ``reengage_s`` as well.

The clutch is pressed by whoever has a button: the browser page, a stylus button of the
OpenHaptics device (``Device.button_pressed``), or the configuration's schedule.  Both
states are in the master's trace (``clutch``, ``feedback_gain``: the gain applied this
tick, ramps included, and ``clutch_offset1..3``: device = q_m + offset) and its status file.
"""

from __future__ import annotations

import math
from typing import Sequence

from .device import Device, JointReading, Status

Vec3 = tuple[float, float, float]
HISTORY = 8192  # the poses handed to the core, by tick: the page draws the slave from them


class ClutchLayer(Device):
    """The master backend ``inner`` behind a clutch and a feedback gain (module docstring)."""

    def __init__(self, inner: Device, feedback_gain: float = 1.0, reengage_s: float = 0.5,
                 schedule: Sequence[tuple[float, float]] = ()) -> None:
        super().__init__(inner.torque_limit)
        if not 0.0 < reengage_s <= 10.0:
            raise ValueError(f"reengage_s must be in (0, 10], got {reengage_s}")
        self.inner = inner
        self.kernel = inner.kernel
        self.truth = inner.truth  # the inner device's, where it has one (device coordinates)
        self.reengage_s = float(reengage_s)
        self.gain_set = 1.0
        self.set_feedback_gain(feedback_gain)
        self.feedback_gain = self.gain_set  # the gain applied this tick (ramps included)
        self.schedule = tuple((float(a), float(a) + float(d)) for a, d in schedule)
        self.clutch_offset: Vec3 = (0.0, 0.0, 0.0)
        self._page_clutch = False
        self._held: Vec3 | None = None      # the core's pose while clutched
        self._last_core: Vec3 = (math.nan, math.nan, math.nan)
        self._last_device: Vec3 = (math.nan, math.nan, math.nan)
        self._t_prev: float | None = None
        self._t_origin: float | None = None
        self.reads = 0
        self._hist: list[Vec3] = [(math.nan, math.nan, math.nan)] * HISTORY
        self.clutch_presses = 0

    # -- what the page and the configuration set ----------------------------------------
    def set_feedback_gain(self, gain: float) -> None:
        """The feedback gain, [0, 1]; anything else (NaN included) is refused with ValueError."""
        if not (isinstance(gain, (int, float)) and math.isfinite(gain) and 0.0 <= gain <= 1.0):
            raise ValueError(f"feedback gain must be a number in [0, 1], got {gain!r}")
        self.gain_set = float(gain)

    def set_clutch(self, pressed: bool) -> None:
        """The page's clutch button (held while True)."""
        self._page_clutch = bool(pressed)

    def _pressed(self, now: float) -> bool:
        if self._page_clutch or self.inner.button_pressed():
            return True
        if self.schedule and self._t_origin is not None:
            t = now - self._t_origin
            return any(a <= t < b for a, b in self.schedule)
        return False

    # -- the device interface, delegated --------------------------------------------------
    def read(self, now: float) -> JointReading:
        r = self.inner.read(now)
        q = r.q
        self._last_device = q
        if not (math.isfinite(q[0]) and math.isfinite(q[1]) and math.isfinite(q[2])):
            return r  # refused by the side; the clutch state is left as it was
        pressed = self._pressed(now)
        o = self.clutch_offset
        if pressed:
            if self._held is None:  # the clutch goes in: the core keeps the pose it had
                self._held = (q[0] - o[0], q[1] - o[1], q[2] - o[2])
                self.clutch_presses += 1
            core = h = self._held
            # the way the device moves meanwhile goes into the offset (device = core + offset)
            self.clutch_offset = (q[0] - h[0], q[1] - h[1], q[2] - h[2])
        else:
            if self._held is not None:  # released: the offset is kept, the feedback comes back from zero
                self._held = None
                self.feedback_gain = 0.0
            core = (q[0] - o[0], q[1] - o[1], q[2] - o[2])
        self.clutched = 1 if pressed else 0
        self._last_core = core
        self._hist[self.reads % HISTORY] = core
        self.reads += 1
        return JointReading(r.t, core, r.status)

    def write(self, tau: Vec3, now: float) -> Status:
        dt = 0.0 if self._t_prev is None else max(0.0, now - self._t_prev)
        self._t_prev = now
        if self.clutched:
            g = self.feedback_gain = 0.0
        else:  # slewed toward the gain set: at most from 0 to 1 in reengage_s
            step = dt / self.reengage_s
            g, target = self.feedback_gain, self.gain_set
            g = target if abs(target - g) <= step else (g + step if target > g else g - step)
            self.feedback_gain = g
        inner = self.inner
        status = inner.write((tau[0] * g, tau[1] * g, tau[2] * g), now)
        self.applied = inner.applied
        if inner.state is not self.state:  # a backend that faulted on its own: said as its state
            self.state, self.fault_reason, self.last_fault = inner.state, inner.fault_reason, inner.last_fault
        return status

    def core_pose_at(self, seq: int) -> Vec3 | None:
        """The pose handed to the core at its ``seq``-th step (1-based; the core steps once
        per reading), or None once it is out of the history."""
        if seq < 1 or seq > self.reads or self.reads - seq >= HISTORY:
            return None
        return self._hist[(seq - 1) % HISTORY]

    @property
    def device_pose(self) -> Vec3:
        return self._last_device

    def configure(self) -> None:
        self.inner.configure()
        self.state = self.inner.state

    def activate(self) -> None:
        self.inner.activate()
        self.state = self.inner.state

    def deactivate(self) -> None:
        self.inner.deactivate()
        self.state = self.inner.state

    def shutdown(self) -> None:
        self.inner.shutdown()
        self.state = self.inner.state

    @property
    def enabled(self) -> bool:
        return self.inner.enabled

    def sync_clock(self, now: float) -> None:
        self.inner.sync_clock(now)

    def start_scenario(self, now: float) -> None:
        self._t_origin = now
        self.inner.start_scenario(now)

    def diagnostics(self) -> dict:
        return {**self.inner.diagnostics(), "clutch_presses": self.clutch_presses,
                "feedback_gain_set": self.gain_set}


_LAYERS: dict[str, type] = {}


def with_clutch(inner: Device, **kwargs) -> ClutchLayer:
    """``inner`` behind a ClutchLayer that carries its backend's name (``Device.name`` is a
    class attribute, read from the class by compiled code: one subclass per backend)."""
    cls = _LAYERS.get(inner.name)
    if cls is None:
        cls = _LAYERS[inner.name] = type(f"Clutched{type(inner).__name__}", (ClutchLayer,), {"name": inner.name})
    return cls(inner, **kwargs)
