"""Joint velocity and acceleration from quantized encoder angles.

The device reports angles only.  Differencing quantized angles twice at 1600 Hz
turns one encoder count (about 4e-4 rad) into accelerations of order
count * rate^2 = 1000 rad/s^2, and M q'' then dominates the CTC torque
(docs/control.md has the measurement; ``bench/estimator_noise.py`` repeats it).

``JointStateEstimator`` is a third-order tracking filter per joint (an
alpha-beta-gamma filter with the critically damped "fading memory" gains):
constant-acceleration prediction, then correction by the innovation.  Its three
closed-loop poles sit at z = exp(-omega * dt), so one number, the bandwidth,
sets the trade between noise and lag; the gains are recomputed from the actual
dt of each update, so an irregular loop period does not detune it.  It is
unbiased for polynomial motion up to second order (no steady lag for a
constant-acceleration ramp).
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]


class JointStateEstimator:
    """q, q', q'' from angle samples at irregular times.

    The state is nine floats, not lists: compiled (mypyc), an update then allocates
    nothing, and its arithmetic is the Python's, in the same order.
    """

    def __init__(self, bandwidth_hz: float = 30.0) -> None:
        if not (math.isfinite(bandwidth_hz) and bandwidth_hz > 0.0):
            raise ValueError(f"estimator bandwidth must be positive, got {bandwidth_hz}")
        self.omega = 2.0 * math.pi * bandwidth_hz
        self._started = False
        self._t = 0.0
        self._x1 = self._x2 = self._x3 = 0.0
        self._v1 = self._v2 = self._v3 = 0.0
        self._a1 = self._a2 = self._a3 = 0.0
        self._dt_cached = -1.0
        self._alpha = self._beta = self._gamma = 0.0

    def reset(self) -> None:
        self._started = False

    @property
    def started(self) -> bool:
        return self._started

    def _set_gains(self, dt: float) -> None:
        th = math.exp(-self.omega * dt)
        one = 1.0 - th
        self._alpha = 1.0 - th * th * th
        self._beta = 1.5 * one * one * (1.0 + th) / dt
        self._gamma = one * one * one / (dt * dt)  # 2 * (0.5 (1-th)^3) / dt^2
        self._dt_cached = dt

    def update(self, q: Vec3, now: float) -> tuple[Vec3, Vec3, Vec3]:
        """Feed one sample taken at ``now`` (s); returns (q, q', q'') estimates."""
        if not self._started:
            self._started = True
            self._t = now
            self._x1, self._x2, self._x3 = q[0], q[1], q[2]
            self._v1 = self._v2 = self._v3 = 0.0
            self._a1 = self._a2 = self._a3 = 0.0
            return (q[0], q[1], q[2]), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        t = self._t
        if now > t:  # every tick but the first
            self._t = now
            dt = now - t
            if abs(dt - self._dt_cached) > 1e-9 * dt:  # a fixed-rate loop sees one dt up to rounding
                self._set_gains(dt)
            # predict with constant acceleration over dt, correct by the innovation,
            # unrolled over the three joints
            alpha, beta, gamma = self._alpha, self._beta, self._gamma
            hdt2 = 0.5 * dt * dt
            x, v, a = self._x1, self._v1, self._a1
            r = q[0] - (x + dt * v + hdt2 * a)
            self._x1 = x + (dt * v + hdt2 * a + alpha * r)
            self._v1 = v + (dt * a + beta * r)
            self._a1 = a + gamma * r
            x, v, a = self._x2, self._v2, self._a2
            r = q[1] - (x + dt * v + hdt2 * a)
            self._x2 = x + (dt * v + hdt2 * a + alpha * r)
            self._v2 = v + (dt * a + beta * r)
            self._a2 = a + gamma * r
            x, v, a = self._x3, self._v3, self._a3
            r = q[2] - (x + dt * v + hdt2 * a)
            self._x3 = x + (dt * v + hdt2 * a + alpha * r)
            self._v3 = v + (dt * a + beta * r)
            self._a3 = a + gamma * r
        # (no time has passed: the last estimate)
        return ((self._x1, self._x2, self._x3), (self._v1, self._v2, self._v3), (self._a1, self._a2, self._a3))


class FiniteDifference:
    """Plain backward differences, kept as the baseline the filter is measured against."""

    def __init__(self) -> None:
        self._q: Vec3 | None = None
        self._v: Vec3 = (0.0, 0.0, 0.0)
        self._t = 0.0

    def update(self, q: Vec3, now: float) -> tuple[Vec3, Vec3, Vec3]:
        if self._q is None or now <= self._t:
            self._q, self._t = q, now
            return q, self._v, (0.0, 0.0, 0.0)
        dt = now - self._t
        v = tuple((q[i] - self._q[i]) / dt for i in range(3))
        a = tuple((v[i] - self._v[i]) / dt for i in range(3))
        self._q, self._v, self._t = q, v, now  # type: ignore[assignment]
        return q, v, a  # type: ignore[return-value]
