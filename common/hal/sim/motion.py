"""Scripted reference motions for the simulated operator.

A motion is a list of waypoints (t, q1, q2, q3) joined by minimum-jerk
(quintic) segments that start and end at rest, plus optional sinusoids per
joint.  ``evaluate(t)`` gives position, velocity and acceleration in rad, rad/s,
rad/s^2; it is continuous in all three.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Sequence

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Sine:
    joint: int           # 0-based joint index
    amplitude: float     # rad
    period: float        # s
    phase: float = 0.0   # rad
    start: float = 0.0   # s; the sine is faded in over one period from here


class ReferenceMotion:
    def __init__(self, waypoints: Sequence[Sequence[float]], sines: Sequence[Sine] = ()) -> None:
        if len(waypoints) < 1:
            raise ValueError("a motion needs at least one waypoint")
        pts = [tuple(float(v) for v in w) for w in waypoints]
        for w in pts:
            if len(w) != 4:
                raise ValueError(f"waypoint must be [t, q1, q2, q3], got {list(w)}")
        times = [w[0] for w in pts]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError("waypoint times must increase strictly")
        self._t = times
        self._q = [w[1:] for w in pts]
        self.sines = tuple(sines)
        self._sines = tuple((si.joint, si.amplitude, si.period, 2.0 * math.pi / si.period, si.phase,
                             si.amplitude * math.sin(si.phase), si.start) for si in self.sines)

    def evaluate_many(self, t):
        """Vectorised ``evaluate`` over a numpy array of times: (q, qd) arrays of shape (n, 3)."""
        import numpy as np

        t = np.asarray(t, float)
        times = np.array(self._t)
        pts = np.array(self._q)
        q = np.empty((t.size, 3))
        qd = np.zeros((t.size, 3))
        if len(times) == 1:
            q[:] = pts[0]
        else:
            i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
            T = times[i + 1] - times[i]
            s = np.clip((t - times[i]) / T, 0.0, 1.0)
            inside = (t > times[0]) & (t < times[-1])
            p = s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)
            dp = np.where(inside, 30.0 * s * s * (1.0 - 2.0 * s + s * s) / T, 0.0)
            d = pts[i + 1] - pts[i]
            q[:] = pts[i] + d * p[:, None]
            qd[:] = d * dp[:, None]
        for j, amp, T, w, ph, amp_sph, t_on in self._sines:
            tau = t - t_on
            on = tau > 0.0
            arg = w * tau + ph
            sv = np.where(on, amp * np.sin(arg) - amp_sph, 0.0)
            dsv = np.where(on, amp * w * np.cos(arg), 0.0)
            x = np.clip(tau / T, 0.0, 1.0)
            env = np.where(tau < T, x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x), 1.0)
            denv = np.where(tau < T, 30.0 * x * x * (1.0 - x) ** 2 / T, 0.0)
            q[:, j] += env * sv
            qd[:, j] += denv * sv + env * dsv
        return q, qd

    @property
    def start_position(self) -> Vec3:
        q, _, _ = self.evaluate(self._t[0])
        return q

    def evaluate(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        times = self._t
        if t <= times[0]:
            q0 = self._q[0]
            q, qd, qdd = [q0[0], q0[1], q0[2]], [0.0] * 3, [0.0] * 3
        elif t >= times[-1]:
            q1 = self._q[-1]
            q, qd, qdd = [q1[0], q1[1], q1[2]], [0.0] * 3, [0.0] * 3
        else:
            i = bisect.bisect_right(times, t) - 1
            t0, t1 = times[i], times[i + 1]
            T = t1 - t0
            s = (t - t0) / T
            s2 = s * s
            s3 = s2 * s
            p = s3 * (10.0 - 15.0 * s + 6.0 * s2)
            dp = 30.0 * s2 * (1.0 - 2.0 * s + s2) / T
            ddp = 60.0 * s * (1.0 - 3.0 * s + 2.0 * s2) / (T * T)
            a, b = self._q[i], self._q[i + 1]
            q, qd, qdd = [0.0] * 3, [0.0] * 3, [0.0] * 3
            for j in range(3):
                d = b[j] - a[j]
                q[j] = a[j] + d * p
                qd[j] = d * dp
                qdd[j] = d * ddp
        for j, amp, T, w, ph, amp_sph, t_on in self._sines:
            if t <= t_on:
                continue
            tau = t - t_on
            arg = w * tau + ph
            sa, ca = math.sin(arg), math.cos(arg)
            sv = amp * sa - amp_sph
            dsv = amp * w * ca
            ddsv = -amp * w * w * sa
            if tau < T:
                # fade-in envelope over one period so the sine starts at rest
                x = tau / T
                env = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)
                denv = 30.0 * x * x * (1.0 - x) ** 2 / T
                ddenv = 60.0 * x * (1.0 - 3.0 * x + 2.0 * x * x) / (T * T)
                q[j] += env * sv
                qd[j] += denv * sv + env * dsv
                qdd[j] += ddenv * sv + 2.0 * denv * dsv + env * ddsv
            else:
                q[j] += sv
                qd[j] += dsv
                qdd[j] += ddsv
        return (q[0], q[1], q[2]), (qd[0], qd[1], qd[2]), (qdd[0], qdd[1], qdd[2])
