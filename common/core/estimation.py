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

from ..model import kernels

# the optional compiled correction step (common/model/_control.c): the arithmetic of _correct below
_compiled_step = kernels.control.tracking_step if kernels.control is not None else None

Vec3 = tuple[float, float, float]


def _correct(x: list[float], v: list[float], a: list[float], q, dt: float,
             gains: tuple[float, float, float]) -> tuple[Vec3, Vec3, Vec3]:
    """Predict with constant acceleration over dt, correct by the innovation; in place."""
    alpha, beta, gamma = gains
    hdt2 = 0.5 * dt * dt
    # unrolled over the three joints: this runs every tick on both sides
    r = q[0] - (x[0] + dt * v[0] + hdt2 * a[0])
    x[0] += dt * v[0] + hdt2 * a[0] + alpha * r
    v[0] += dt * a[0] + beta * r
    a[0] += gamma * r
    r = q[1] - (x[1] + dt * v[1] + hdt2 * a[1])
    x[1] += dt * v[1] + hdt2 * a[1] + alpha * r
    v[1] += dt * a[1] + beta * r
    a[1] += gamma * r
    r = q[2] - (x[2] + dt * v[2] + hdt2 * a[2])
    x[2] += dt * v[2] + hdt2 * a[2] + alpha * r
    v[2] += dt * a[2] + beta * r
    a[2] += gamma * r
    return (x[0], x[1], x[2]), (v[0], v[1], v[2]), (a[0], a[1], a[2])


class JointStateEstimator:
    """q, q', q'' from angle samples at irregular times."""

    def __init__(self, bandwidth_hz: float = 30.0) -> None:
        if not (math.isfinite(bandwidth_hz) and bandwidth_hz > 0.0):
            raise ValueError(f"estimator bandwidth must be positive, got {bandwidth_hz}")
        self.omega = 2.0 * math.pi * bandwidth_hz
        self._t: float | None = None
        self._x = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        self._a = [0.0, 0.0, 0.0]
        self._dt_cached = -1.0
        self._gains = (0.0, 0.0, 0.0)
        self._step = _compiled_step or _correct

    def reset(self) -> None:
        self._t = None

    @property
    def started(self) -> bool:
        return self._t is not None

    def _set_gains(self, dt: float) -> None:
        th = math.exp(-self.omega * dt)
        one = 1.0 - th
        alpha = 1.0 - th * th * th
        beta = 1.5 * one * one * (1.0 + th) / dt
        gamma = one * one * one / (dt * dt)  # 2 * (0.5 (1-th)^3) / dt^2
        self._gains = (alpha, beta, gamma)
        self._dt_cached = dt

    def update(self, q: Vec3, now: float) -> tuple[Vec3, Vec3, Vec3]:
        """Feed one sample taken at ``now`` (s); returns (q, q', q'') estimates."""
        t = self._t
        if t is not None and now > t:  # every tick but the first
            self._t = now
            dt = now - t
            if abs(dt - self._dt_cached) > 1e-9 * dt:  # a fixed-rate loop sees one dt up to rounding
                self._set_gains(dt)
            return self._step(self._x, self._v, self._a, q, dt, self._gains)
        x, v, a = self._x, self._v, self._a
        if t is None:
            self._t = now
            x[0], x[1], x[2] = q
            v[0] = v[1] = v[2] = 0.0
            a[0] = a[1] = a[2] = 0.0
            return (x[0], x[1], x[2]), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        return (x[0], x[1], x[2]), (v[0], v[1], v[2]), (a[0], a[1], a[2])  # no time has passed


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
