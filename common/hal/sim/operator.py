"""An operator who reacts to what they feel (``operator.model: reactive``; docs/operator.md).

The scripted operator (``environment.Operator``) drags the master along its waypoints
whatever it feels, so contact durations are set by the script.  This one has the same
hand (an impedance around an intended position) but a will of its own:

* it perceives the interaction between hand and stylus (``Operator.interaction``: what the
  device applies beyond what holds the stylus's weight, the same rule under every scheme)
  after a reaction time (``reaction_s``, 0.15 s);
* it pushes toward the next waypoint while what it feels is small; when the felt torque
  passes ``hold_level`` it stops advancing (its intended position stays where it is);
  if the resistance stays over ``withdraw_level`` for ``hold_s`` it withdraws: it skips the
  rest of that approach and goes on from the next waypoint that leads away (its script
  clock jumps there, and the way out starts from where its hand meant to be, joining the
  plan over 0.6 s), and re-arms once the felt torque has fallen below ``hold_level``;
* it carries the stylus's weight only where the device does not: on a joint where the
  master commands torque (eq 25's N̂(θm) carries the weight there) the hand's weight
  support fades out with a time constant ``adapt_s``, and back in when the torque stops.

So a contact that is felt later is left later: with 500 ms each way the operator feels the
slave's contact a round trip later and keeps pushing that much longer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from ...model.dynamics import OmniParameters, gravity3
from .environment import HOLD_CODE, PUSH_CODE, WITHDRAWN_CODE, HandImpedance, Operator
from .motion import ReferenceMotion

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ReactiveSettings:
    reaction_s: float = 0.15       # s: voluntary reaction to a force cue
    hold_level: float = 0.02       # N*m: felt torque that stops the approach
    withdraw_level: float = 0.02   # N*m: felt torque that, held for hold_s, makes the operator withdraw
    hold_s: float = 0.8            # s: how long a resistance is pushed against before withdrawing
    adapt_s: float = 0.4           # s: time constant of the weight support's adaptation


PUSH: Final = "push"
HOLD: Final = "hold"
WITHDRAWN: Final = "withdrawn"
BLEND_S: Final = 0.6  # s over which a withdrawal's start joins the plan's way out


class ReactiveOperator(Operator):
    reactive = True

    def __init__(self, motion: ReferenceMotion, hand: HandImpedance, plant_params: OmniParameters,
                 resample_s: float = 1.0 / 1600.0, duration_s: float | None = None,
                 settings: ReactiveSettings = ReactiveSettings()) -> None:
        super().__init__(motion, hand, plant_params, resample_s, duration_s)
        self.settings = settings
        self._spec = None  # the per-joint weight support: the Python arithmetic
        self.s = 0.0                      # the script's clock: where in its plan the operator is
        self._t_last: float | None = None
        self.state = PUSH
        self._t_resist = 0.0
        # what the hand felt, oldest first from _felt_head: the queue of the reaction time
        # (lists and a head index rather than a deque, which compiled code reaches only
        # through Python calls); compacted every 1024 ticks
        self._felt_t: list[float] = []
        self._felt_tau: list[Vec3] = []
        self._felt_head = 0
        self.perceived: Vec3 = (0.0, 0.0, 0.0)
        self.felt: Vec3 = (0.0, 0.0, 0.0)
        """The interaction now (``Operator.interaction``); ``perceived`` is it reaction_s ago."""
        # the fraction of its weight share the hand carries, per joint (floats: updated every tick)
        self._w1 = self._w2 = self._w3 = 1.0
        self.withdrawals: list[float] = []
        self._offset: Vec3 = (0.0, 0.0, 0.0)
        self._t_jump = -math.inf
        self._times = list(self.motion._t)
        # the script's table as a list, the hand's constants as floats: read every tick
        self._rows: list[float] = self._table.tolist() if self._table is not None else []
        self._K1, self._K2, self._K3 = hand.stiffness
        self._B1, self._B2, self._B3 = hand.damping
        self._sup = float(hand.gravity_support)

    # -- what the hand feels (the device's torque on it), once per control tick ----------
    def feel(self, tau: Vec3, t: float, q: list[float]) -> None:
        st = self.settings
        ft, ftau = self._felt_t, self._felt_tau
        felt = self.interaction(tau, q, self._w2, self._w3)
        self.felt = felt
        ft.append(t)
        ftau.append(felt)
        head, due = self._felt_head, t - st.reaction_s
        while head < len(ft) and ft[head] <= due:
            self.perceived = ftau[head]
            head += 1
        if head >= 1024:
            del ft[:head]
            del ftau[:head]
            head = 0
        self._felt_head = head
        dt = 0.0 if self._t_last is None else max(0.0, t - self._t_last)
        self._t_last = t
        # max() of the three, as max() compares (item > maximum so far), without a Python call
        level = abs(self.perceived[0])
        p = abs(self.perceived[1])
        if p > level:
            level = p
        p = abs(self.perceived[2])
        if p > level:
            level = p
        if self.state == PUSH:
            if level > st.hold_level:
                self.state, self._t_resist = HOLD, t
            else:
                self.s += dt
        elif self.state == HOLD:
            if level <= st.hold_level:
                self.state = PUSH
            elif level > st.withdraw_level and t - self._t_resist >= st.hold_s:
                self._withdraw(t)
        else:  # WITHDRAWN: going away; re-armed once the resistance is gone
            self.s += dt
            if level <= st.hold_level:
                self.state = PUSH
        # the weight: carried by the device where it commands torque (eq 25 includes N̂)
        a = min(1.0, dt / st.adapt_s if st.adapt_s > 0 else 1.0)
        w = self._w1
        self._w1 = w + ((0.0 if abs(tau[0]) > 0.0 else 1.0) - w) * a
        w = self._w2
        self._w2 = w + ((0.0 if abs(tau[1]) > 0.0 else 1.0) - w) * a
        w = self._w3
        self._w3 = w + ((0.0 if abs(tau[2]) > 0.0 else 1.0) - w) * a

    def audit(self, tau: Vec3, q: list[float]) -> tuple[float, float, float, float, float]:
        """(felt1, felt2, felt3, state code, script clock): the interaction now, what the
        operator is doing, where in its plan it is."""
        f = self.felt
        st = self.state
        code = PUSH_CODE if st == PUSH else (HOLD_CODE if st == HOLD else WITHDRAWN_CODE)
        return (f[0], f[1], f[2], float(code), self.s)

    @property
    def support(self) -> list[float]:
        """The fraction of its weight share the hand carries, per joint."""
        return [self._w1, self._w2, self._w3]

    def _withdraw(self, t: float) -> None:
        """Skip the rest of the approach: to the next waypoint after which the plan moves."""
        times, qs = self._times, self.motion._q
        k = next((i for i, tk in enumerate(times) if tk > self.s), len(times) - 1)
        # the waypoint that ends the current hold (or approach) segment
        while k + 1 < len(times) and qs[k + 1] == qs[k]:
            k += 1
        old = self._intended(self.s)
        self.s = max(self.s, times[k])
        new = self._intended(self.s)
        # the plan's way out starts from where the hand meant to be: the difference fades over
        # BLEND_S, so the intended position never jumps (a person does not teleport the stylus)
        self._offset = (old[0] - new[0], old[1] - new[1], old[2] - new[2])
        self._t_jump = t
        self.state = WITHDRAWN
        self.withdrawals.append(t)

    def _intended(self, s: float) -> Vec3:
        q, _, _ = self.motion.evaluate(s)
        return (q[0], q[1], q[2])

    # -- the hand's torque on the device -------------------------------------------------
    def torque(self, t: float, q: list[float], qd: list[float]) -> Vec3:
        if 0.0 <= t - self._t_ref < self.resample_s - 1e-12:
            return self._held
        self._t_ref = t
        s = self.s
        i = int(s / self.resample_s + 1e-9)
        if 0 <= i < self._samples:
            tab = self._rows
            j = 6 * i
            r1, r2, r3, rd1, rd2, rd3 = tab[j], tab[j + 1], tab[j + 2], tab[j + 3], tab[j + 4], tab[j + 5]
            ds = s - i * self.resample_s
        else:
            (r1, r2, r3), (rd1, rd2, rd3), _ = self.motion.evaluate(s)
            ds = 0.0
        if self.state == HOLD:
            rd1 = rd2 = rd3 = 0.0  # the intended position stays: no feed-forward velocity
        w_off = 1.0 - (t - self._t_jump) / BLEND_S
        if w_off > 0.0:
            o = self._offset
            r1, r2, r3 = r1 + w_off * o[0], r2 + w_off * o[1], r3 + w_off * o[2]
        K1, K2, K3, B1, B2, B3, sup = self._K1, self._K2, self._K3, self._B1, self._B2, self._B3, self._sup
        _, g2, g3 = gravity3(self._k, q[1], q[2])
        self._held = (K1 * (r1 + rd1 * ds - q[0]) + B1 * (rd1 - qd[0]),
                      K2 * (r2 + rd2 * ds - q[1]) + B2 * (rd2 - qd[1]) + sup * self._w2 * g2,
                      K3 * (r3 + rd3 * ds - q[2]) + B3 * (rd3 - qd[2]) + sup * self._w3 * g3)
        return self._held


def reactive_from(motion, hand, plant_params, settings: ReactiveSettings, resample_s: float,
                  duration_s: float | None) -> ReactiveOperator:
    # the script may run past the scenario's end when withdrawals skip ahead: table its whole span
    span = max(duration_s or 0.0, motion._t[-1]) + 1.0
    op = ReactiveOperator(motion, hand, plant_params, resample_s=resample_s, duration_s=span, settings=settings)
    if not math.isfinite(op.s):
        raise ValueError("bad reactive operator")
    return op
