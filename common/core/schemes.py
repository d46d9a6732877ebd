"""Bilateral schemes as plug-ins: the base class every scheme implements, the registry
(entry-point group ``omni_teleop.schemes``), the settings, and the port observers every
scheme carries (docs/schemes.md has the equations and the citations; the built-in schemes,
paper, tdpa and wave, are in ``coupling``).

A scheme is a ``Scheme`` subclass with a ``name``, a wire ``code`` (the datagrams carry it:
a peer running another scheme is refused) and the bound ``max_extension`` on the per-joint
value it sends beside the energies (``wave`` in the messages; the decoder's plausibility
checks use it).  The cores call its hooks and never ask which scheme it is:

* what it sends: ``master_extension`` / ``slave_extension`` (zero unless it sends something);
* what it does: ``master_torque`` (the master's torque and e_m from the slave's answer),
  ``master_passivity`` (its controller on the torque the device will apply),
  ``slave_torque`` (the slave's torque and the errors sent back);
* what it does with what it receives: ``on_peer``;
* what it does when the link is lost or the slave is not tracking: ``on_link_lost``,
  ``slave_idle``.

Ports and their energy (the same definitions for every scheme, so their numbers compare):
a port's force F is the torque the device applies beyond the scheme's gravity compensation;
over a tick the device holds the torque written at its start (zero-order hold), so the
energy it receives from the channel over tick k is exactly F_k . (q_{k+1} - q_k), with the
measured angles.  ``PortObserver`` books that, per joint: E_out sums the positive parts,
E_in the negative ones (what the robot on that side put into the channel).  The observer at a
port is W = E_in(peer, latest received) - E_out (Hannaford & Ryu 2002; Ryu, Artigas &
Preusche 2007 for the delayed two-port), >= 0 while passive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Final

from ..model.dynamics import PhantomOmni
from ..model.entry_points import entry_points, load
from .control import MasterLaw, SlaveLaw, SlaveOutput
from .messages import MasterState, SlaveErrors

try:
    from mypy_extensions import mypyc_attr
except ImportError:  # the decorator speaks only to the compiler (common.model.compiled)
    def mypyc_attr(*args: Any, **kwargs: Any) -> Callable[[Any], Any]:  # type: ignore[misc]
        return lambda cls: cls

Vec3 = tuple[float, float, float]
ZERO3: Vec3 = (0.0, 0.0, 0.0)
GROUP: Final = "omni_teleop.schemes"
# this package's own schemes, as its metadata registers them (pyproject.toml's entry points):
# used when the package runs from a tree whose metadata is not installed (a test holds the two equal)
BUILTIN: Final[dict[str, str]] = {"paper": "common.core.coupling:PaperScheme",
                                  "tdpa": "common.core.coupling:TdpaScheme",
                                  "wave": "common.core.coupling:WaveScheme"}


@dataclass(frozen=True)
class TdpaSettings:
    passivity_control: bool = True   # false: the observers only watch (for comparison and tests)
    drift_compensation: bool = True
    drift_gain: float = 2.0          # 1/s: v_dc = k (theta_m - r), the gap closed at this rate
    drift_max_speed: float = 0.5     # rad/s: at most this much extra reference speed
    reserve_j: float = 1.0e-3        # J: below this much in its observer a port's output is scaled down
    sure_speed: float = 0.1          # rad/s: a force opposing a velocity estimate above this surely takes energy in
    max_step_nm: float = 0.08        # N*m: the most the controller changes a joint's torque in one tick
    rise_s: float = 0.1              # s: the fastest the controller gives a withheld force back in full


@dataclass(frozen=True)
class WaveSettings:
    impedance: Vec3 = (0.1, 0.1, 0.05)   # b per joint, N*m*s/rad (docs/schemes.md: why not more)
    filter_hz: float = 15.0              # first-order low-pass of the incoming waves
    drift_correction: bool = True
    drift_gain: float = 2.0              # 1/s


@dataclass(frozen=True)
class SchemeSettings:
    name: str = "paper"
    tdpa: TdpaSettings = field(default_factory=TdpaSettings)
    wave: WaveSettings = field(default_factory=WaveSettings)

    def __post_init__(self) -> None:
        known = scheme_names()
        if self.name not in known:
            raise ValueError(f"scheme must be one of {', '.join(known)}, got {self.name!r}")

    @property
    def code(self) -> int:
        return scheme_class(self.name).code


class PortObserver:
    """The passivity observer of one port, per joint, on the energy the device receives.

    Each joint's sums are attributes of their own (``in1``.. ``in3``, ``out1``.., ``peer1``..):
    compiled, floats held as attributes stay unboxed, where a list's items are Python
    objects made and freed at each update (twice a tick on each side)."""

    def __init__(self) -> None:
        # E_in, E_out (what the port received / gave back), the peer's E_in as last heard
        self.in1, self.in2, self.in3 = 0.0, 0.0, 0.0
        self.out1, self.out2, self.out3 = 0.0, 0.0, 0.0
        self.peer1, self.peer2, self.peer3 = 0.0, 0.0, 0.0
        self.ignored = 0  # peer values lower than one already taken (reordered or stale): ignored
        self.f1, self.f2, self.f3 = 0.0, 0.0, 0.0  # the port's force held since the last reading
        self.q1, self.q2, self.q3 = 0.0, 0.0, 0.0  # the last reading
        self.started = False

    def observe(self, q: Vec3) -> None:
        """A new reading: book the energy of the tick that ended, F . (q - q_prev)."""
        q1, q2, q3 = q
        if self.started:
            e = self.f1 * (q1 - self.q1)
            if e > 0.0:
                self.out1 += e
            else:
                self.in1 -= e
            e = self.f2 * (q2 - self.q2)
            if e > 0.0:
                self.out2 += e
            else:
                self.in2 -= e
            e = self.f3 * (q3 - self.q3)
            if e > 0.0:
                self.out3 += e
            else:
                self.in3 -= e
        self.q1, self.q2, self.q3 = q1, q2, q3
        self.started = True

    def hold(self, f0: float, f1: float, f2: float) -> None:
        """The force the device applies from now until the next reading."""
        self.f1, self.f2, self.f3 = f0, f1, f2

    def take_peer(self, energy: Vec3) -> None:
        """The peer's E_in only ever grows; an older (smaller) value never lowers what we know."""
        e1, e2, e3 = energy
        if e1 > self.peer1:
            self.peer1 = e1
        elif e1 < self.peer1:
            self.ignored += 1
        if e2 > self.peer2:
            self.peer2 = e2
        elif e2 < self.peer2:
            self.ignored += 1
        if e3 > self.peer3:
            self.peer3 = e3
        elif e3 < self.peer3:
            self.ignored += 1

    def w(self, i: int) -> float:
        """W of joint i (0-2): the peer's E_in less what this port gave out."""
        if i == 0:
            return self.peer1 - self.out1
        if i == 1:
            return self.peer2 - self.out2
        return self.peer3 - self.out3

    def total(self) -> float:
        return (self.peer1 - self.out1) + (self.peer2 - self.out2) + (self.peer3 - self.out3)

    def energy(self) -> Vec3:
        """E_in per joint (what the port received)."""
        return (self.in1, self.in2, self.in3)

    @property
    def e_out(self) -> Vec3:
        return (self.out1, self.out2, self.out3)

    @property
    def peer_in(self) -> Vec3:
        return (self.peer1, self.peer2, self.peer3)


def passivity_factor(w: float, reserve: float, force: float, velocity: float, margin: float, previous: float,
                     step: float, rise: float) -> float:
    """The factor in [0, 1] a passivity controller applies to a port's force this tick.

    Its target: 1 where the force surely takes energy in this tick, opposing an estimated
    velocity larger than ``margin`` (the estimate's lag and noise: a velocity that small
    may have changed sign by the time the tick ends); anywhere else the share of
    ``reserve`` the observer still holds, w / reserve clipped to [0, 1], so the output
    fades as the budget runs out instead of being cut at zero (the smooth action of the
    energy-reference PC, Ryu, Preusche, Hannaford & Hirzinger, IEEE TCST 13(5), 2005).
    While one tick's output at full force is below ``reserve`` this alone keeps W >= 0
    whatever the motion: the energy let out, factor * F * dq, is at most w * F dq / reserve.
    The factor falls towards its target by at most ``step`` a tick (the caller gives the
    step that bounds the torque change) and rises by at most ``rise`` a tick (slower: a
    force switched back on at once, on a velocity estimate that lags the motion, pushes
    the hand back before the estimate sees it, which sustained a 12 Hz cycle between hand
    and controller): the controller never makes the force jump, which is what drove limit
    cycles when it switched between 0 and 1 on a lagged velocity."""
    if force * velocity < -abs(force) * margin:
        target = 1.0
    else:
        target = w / reserve
        target = 0.0 if target < 0.0 else (1.0 if target > 1.0 else target)
    lo, hi = previous - step, previous + (rise if rise < step else step)
    out = lo if target < lo else (hi if target > hi else target)
    return 0.0 if out < 0.0 else (1.0 if out > 1.0 else out)


def wave_alpha(filter_hz: float, dt: float) -> float:
    """The step of a first-order low-pass: exact for a hold of dt, gain <= 1 at every frequency."""
    return 1.0 - math.exp(-2.0 * math.pi * filter_hz * dt) if dt > 0.0 else 0.0


def limit_wave(corrected: float, incoming: float) -> float:
    """Niemeyer & Slotine's rule for a drift correction: the corrected wave never carries
    more energy than the incoming one (|u'| <= |u|)."""
    m = abs(incoming)
    if corrected > m:
        return m
    if corrected < -m:
        return -m
    return corrected


def clip3(tau: Vec3, limit: Vec3 | None) -> Vec3:
    if limit is None:
        return tau
    t0, t1, t2 = tau
    l0, l1, l2 = limit
    if -l0 <= t0 <= l0 and -l1 <= t1 <= l1 and -l2 <= t2 <= l2:  # the usual case, one test per joint
        return tau
    return (-l0 if t0 < -l0 else (l0 if t0 > l0 else t0), -l1 if t1 < -l1 else (l1 if t1 > l1 else t1),
            -l2 if t2 < -l2 else (l2 if t2 > l2 else t2))


class MasterCommand:
    """What a scheme's master hook gives: the torque (gravity included), the part of it that
    only carries the stylus's weight, e_m, and which joints feed back."""

    def __init__(self, tau: Vec3, gravity: Vec3, e: Vec3, active: tuple[bool, bool, bool]) -> None:
        self.tau = tau
        self.gravity = gravity
        self.e = e
        self.active = active


@mypyc_attr(allow_interpreted_subclasses=True)  # a plug-in scheme outside the compiled group subclasses it
class Scheme:
    """One side's scheme: its state, its settings, its hooks (the module's docstring).

    ``then`` in the master's hooks is the master's own (q, qd, qdd) at the tick whose state
    the slave's answer answers.  Torques are tuples of three floats, N*m."""

    name: ClassVar[str] = ""
    code: ClassVar[int] = -1
    max_extension: ClassVar[float] = 0.0  # |value| it sends beside the energies, per joint, at most

    def __init__(self, settings: SchemeSettings, model: PhantomOmni, torque_limit: Vec3 | None) -> None:
        self.settings = settings
        self.model = model
        self.k = model.params.k
        self.torque_limit = torque_limit
        self.observer = PortObserver()
        self.beta = [1.0, 1.0, 1.0]  # a passivity controller's factor on each joint this tick

    # -- what it does with what it receives, and without a link --------------------------
    def on_peer(self, energy: Vec3, extension: Vec3) -> None:
        self.observer.take_peer(energy)

    def on_link_lost(self) -> None:
        self.slave_idle()

    def slave_idle(self) -> None:
        """The slave is not tracking (holding or resuming): the scheme's state starts afresh."""

    # -- the master ------------------------------------------------------------------------
    def master_gravity_always(self, gravity_compensation: str) -> bool:
        """Whether the master carries N̂(theta_m) at every tick (else only where it feeds back)."""
        return True

    def master_torque(self, law: MasterLaw, dt: float, qm: Vec3, qmd: Vec3, g: Vec3,
                      then: tuple[Vec3, Vec3, Vec3], err: SlaveErrors) -> MasterCommand:
        raise NotImplementedError

    def master_passivity(self, tau: Vec3, gravity: Vec3, qmd: Vec3, dt: float) -> Vec3:
        """The master's torque after the scheme's controller (``tau`` is within the device's limits)."""
        return tau

    def master_extension(self, tau: Vec3, gravity: Vec3, qmd: Vec3) -> Vec3:
        return ZERO3

    # -- the slave -------------------------------------------------------------------------
    def slave_torque(self, law: SlaveLaw, dt: float, m: MasterState, qs: Vec3, qsd: Vec3, qsdd: Vec3,
                     start: list[float] | None) -> tuple[Vec3, SlaveOutput]:
        """The slave's torque (gravity included) and the errors it sends back; ``start``, the
        reference the slave resumed along, if it did."""
        raise NotImplementedError

    def slave_extension(self) -> Vec3:
        return ZERO3


# -- the registry ------------------------------------------------------------------------

_REGISTRY: dict[str, Any] = {}
_LOADED: list[bool] = [False]


def register(cls: Any) -> Any:
    """Add a scheme class (entry-point loading calls this too).  Its name and its wire code
    must be new; returns the class, so it serves as a decorator."""
    name, code = cls.name, cls.code
    if not isinstance(name, str) or not name or not isinstance(code, int) or not 0 <= code <= 255:
        raise ValueError(f"a scheme needs a name and a wire code in 0..255, got {name!r}, {code!r}")
    old = _REGISTRY.get(name)
    if old is cls:
        return cls
    if old is not None:
        raise ValueError(f"scheme {name!r} is registered already ({old.__module__}.{old.__qualname__})")
    for other in _REGISTRY.values():
        if other.code == code:
            raise ValueError(f"scheme {name!r}: wire code {code} is {other.name!r}'s")
    _REGISTRY[name] = cls
    return cls


def load_entry_points() -> None:
    """Register the schemes of the entry-point group not registered yet (this package's own
    first: their codes are fixed, 0, 1, 2; from BUILTIN where its metadata is not installed)."""
    found = entry_points(GROUP)
    for name, target in BUILTIN.items():
        if name not in _REGISTRY:
            register(load(found.get(name, target)))
        found.pop(name, None)
    for name in sorted(found):
        if name not in _REGISTRY:
            register(load(found[name]))


def _ensure_loaded() -> None:
    if not _LOADED[0]:
        _LOADED[0] = True
        load_entry_points()


def scheme_names() -> tuple[str, ...]:
    _ensure_loaded()
    return tuple(_REGISTRY)


def scheme_class(name: str) -> Any:
    _ensure_loaded()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown scheme {name!r}; known: {', '.join(_REGISTRY)}") from None


def scheme_codes() -> tuple[int, ...]:
    """The wire codes of every registered scheme (the decoder refuses any other)."""
    _ensure_loaded()
    return tuple(sorted(c.code for c in _REGISTRY.values()))


def max_extension() -> float:
    """The bound on the per-joint value any registered scheme sends (plausibility)."""
    _ensure_loaded()
    return max([float(c.max_extension) for c in _REGISTRY.values()] + [0.0])
