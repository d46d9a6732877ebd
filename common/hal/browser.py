"""The ``browser`` HAL backend: a simulated Phantom Omni held by a hand whose goal a person
moves from a web page (mouse, finger, gamepad, keyboard; ``common.runtime.browser_server``).

The pointer is never written into the joints.  It sets the *goal* of a hand impedance at
the stylus tip, F = K (x_goal - x_tip) - B v_tip, applied to the simulated master through
the tip Jacobian (tau = J^T F) plus the stylus's weight (the hand carries it, as the
simulated operator's hand does).  The master is the same plant as the ``simulated``
backend (``common.hal.sim.plant.SimulatedOmni``: dynamics, friction, hard stops,
encoders, torque limits), so the feedback torque the core writes moves the stylus against
the person's pull, and the page can show where the hand wants the tip and where it is.

Bounds (what a page sends can move the hand, never the joints, and never far):
the goal moves toward the pointer at ``max_speed`` at most (a jump of the pointer is a
glide, or, past ``jump_m``, a let-go); the spring is stretched by ``reach_m`` at most
(|F| <= K reach); a non-finite or out-of-range input lets go.  Letting go (a closed tab,
a silent one, a NaN, a jump) leaves the hand resting where the tip is: its goal is the
tip's position then, so it pulls no more, the master holds and the slave holds with it.
"""

from __future__ import annotations

import math
from typing import ClassVar, Sequence

from ..model.dynamics import OmniParameters, gravity3, tip_jacobian, tip_position
from .device import DEFAULT_ENCODER_QUANTUM, DEFAULT_TORQUE_LIMIT, Device, JointReading, Status

Vec3 = tuple[float, float, float]
WORKSPACE = ((-0.35, 0.35), (-0.25, 0.45), (-0.45, 0.25))  # m, the box the goal stays in (base frame)


class PointerHand:
    """The hand's impedance around a goal the page moves (an ``Environment`` of the plant)."""

    in_contact = False
    contact_mask = 0

    def __init__(self, params: OmniParameters, stiffness: float = 200.0, damping: float = 5.0,
                 reach_m: float = 0.03, max_speed: float = 0.5, gravity_support: float = 1.0) -> None:
        self._k = params.k
        self.K, self.B = float(stiffness), float(damping)
        self.reach = float(reach_m)
        self.max_speed = float(max_speed)
        self.support = float(gravity_support)
        self.goal: Vec3 | None = None      # where the hand wants the tip (None: where it first is)
        self.target: Vec3 | None = None    # where the pointer says; the goal glides to it
        self.tip: Vec3 = (0.0, 0.0, 0.0)
        self.force: Vec3 = (0.0, 0.0, 0.0)
        self._t_prev: float | None = None

    def let_go(self) -> None:
        """The hand stops pulling: it rests where the tip is."""
        self.target = None
        self.goal = self.tip

    def torque(self, t: float, q: list[float], qd: list[float]) -> Vec3:
        q1, q2, q3 = q[0], q[1], q[2]
        x = tip_position(q1, q2, q3)
        self.tip = x
        if self.goal is None:
            self.goal = x
        dt = 0.0 if self._t_prev is None else max(0.0, t - self._t_prev)
        self._t_prev = t
        g = self.goal
        tg = self.target
        if tg is not None:  # the goal glides toward the pointer at max_speed at most
            d0, d1, d2 = tg[0] - g[0], tg[1] - g[1], tg[2] - g[2]
            dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            step = self.max_speed * dt
            if dist <= step:
                g = tg
            else:
                s = step / dist
                g = (g[0] + d0 * s, g[1] + d1 * s, g[2] + d2 * s)
            self.goal = g
        J = tip_jacobian(q1, q2, q3)
        v0 = J[0] * qd[0] + J[1] * qd[1] + J[2] * qd[2]
        v1 = J[3] * qd[0] + J[4] * qd[1] + J[5] * qd[2]
        v2 = J[6] * qd[0] + J[7] * qd[1] + J[8] * qd[2]
        e0, e1, e2 = g[0] - x[0], g[1] - x[1], g[2] - x[2]
        n = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if n > self.reach:  # the spring stretched by reach at most: a bounded pull
            s = self.reach / n
            e0, e1, e2 = e0 * s, e1 * s, e2 * s
        K, B = self.K, self.B
        f0, f1, f2 = K * e0 - B * v0, K * e1 - B * v1, K * e2 - B * v2
        self.force = (f0, f1, f2)
        _, g2, g3 = gravity3(self._k, q2, q3)
        s = self.support
        return (J[0] * f0 + J[3] * f1 + J[6] * f2,
                J[1] * f0 + J[4] * f1 + J[7] * f2 + s * g2,
                J[2] * f0 + J[5] * f1 + J[8] * f2 + s * g3)


class BrowserOmni(Device):
    """HAL backend: the simulated Omni in a hand driven from the browser (module docstring)."""

    name: ClassVar[str] = "browser"

    def __init__(self, plant=None, q0: Sequence[float] = (0.0, 0.3, 0.3), rate_hz: float = 1600.0,
                 substeps: int = 2, encoder_quantum: float = DEFAULT_ENCODER_QUANTUM,
                 torque_limit: Sequence[float] = DEFAULT_TORQUE_LIMIT, restitution: float = 0.0,
                 viscous: Sequence[float] = (2e-4, 2e-4, 2e-4), coulomb: Sequence[float] = (3e-3, 3e-3, 3e-3),
                 stiffness: float = 200.0, damping: float = 5.0, reach_m: float = 0.03,
                 max_speed: float = 0.5, jump_m: float = 0.25, t0: float = 0.0) -> None:
        super().__init__(tuple(torque_limit))  # type: ignore[arg-type]
        from ..model.dynamics import PhantomOmni
        from .sim.plant import SimulatedOmni
        plant = plant or PhantomOmni()
        self.hand = PointerHand(plant.params, stiffness, damping, reach_m, max_speed)
        self.jump_m = float(jump_m)
        self.sim = SimulatedOmni(plant=plant, q0=q0, rate_hz=rate_hz, substeps=substeps,
                                 encoder_quantum=encoder_quantum, viscous=viscous, coulomb=coulomb,
                                 torque_limit=torque_limit, restitution=restitution,
                                 environment=self.hand, t0=t0)
        self.kernel = self.sim.kernel
        self.truth = self.sim.truth  # the simulated arm's (the page draws and tests read it)
        self.hand.tip = tip_position(*self.sim.q)
        self.let_go_reasons: dict[str, int] = {}
        self.last_let_go: str | None = None

    # -- what the page does (common.runtime.browser_server) -------------------------------
    def set_target(self, x: Sequence[float]) -> str | None:
        """The pointer's place for the hand's goal, base frame, m.  Returns None when taken,
        else why the hand let go instead (non-finite, a jump, outside the workspace)."""
        try:
            p = (float(x[0]), float(x[1]), float(x[2]))
        except (TypeError, ValueError, IndexError):
            return self.let_go("malformed")
        if not (math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])):
            return self.let_go("non-finite")
        g = self.hand.goal if self.hand.goal is not None else self.hand.tip
        if math.dist(p, g) > self.jump_m:
            return self.let_go("jump")
        if not all(lo <= v <= hi for v, (lo, hi) in zip(p, WORKSPACE)):
            return self.let_go("outside the workspace")
        self.hand.target = p
        return None

    def let_go(self, reason: str) -> str:
        self.hand.let_go()
        self.let_go_reasons[reason] = self.let_go_reasons.get(reason, 0) + 1
        self.last_let_go = reason
        return reason

    @property
    def goal(self) -> Vec3:
        return self.hand.goal if self.hand.goal is not None else self.hand.tip

    # -- the device interface: the simulated Omni's ---------------------------------------
    def read(self, now: float) -> JointReading:
        r = self.sim.read(now)
        return JointReading(r.t, r.q, r.status)

    def write(self, tau: Vec3, now: float) -> Status:
        status = self.sim.write(tau, now)
        self.applied = self.sim.applied
        return status

    def _on_configure(self) -> None:
        self.sim.configure()

    def _on_activate(self) -> None:
        self.sim.activate()

    def _on_deactivate(self) -> None:
        self.sim.deactivate()

    def _on_shutdown(self) -> None:
        self.sim.shutdown()

    def sync_clock(self, now: float) -> None:
        self.sim.sync_clock(now)

    def start_scenario(self, now: float) -> None:
        pass  # the hand acts from the start; nothing is scripted

    def diagnostics(self) -> dict:
        return {"let_go": dict(self.let_go_reasons)}
