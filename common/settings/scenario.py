"""Scenarios (config/scenarios/*.yaml): the operator's motion, the hand, the obstacles,
the delay and the plants' model error, in SI units once read."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..hal.sim.environment import HandImpedance, JointWall, Sponge
from ..hal.sim.profiles import DEFAULT_PROFILE, PROFILES
from ..model.dynamics import OmniParameters
from ..hal.sim.operator import ReactiveSettings
from ..hal.sim.motion import ReferenceMotion, Sine
from .reader import Section, load_yaml

MAX_DELAY_MS = 5000.0


@dataclass(frozen=True)
class ModelError:
    """How the simulated plants differ from the controllers' model (``device.profile`` gives
    the defaults, the ``model_error`` keys override them)."""

    k_scale: tuple[float, ...] = (1.0,) * 10
    viscous: tuple[float, float, float] = (2e-4, 2e-4, 2e-4)      # N*m*s/rad (the master's)
    coulomb: tuple[float, float, float] = (3e-3, 3e-3, 3e-3)      # N*m (the master's)
    slave_viscous: tuple[float, float, float] | None = None       # the slave's, where it differs
    slave_coulomb: tuple[float, float, float] | None = None
    profile: str = DEFAULT_PROFILE

    def friction(self, role: str) -> dict:
        """The plant's friction of ``role`` as SimulatedOmni's keyword arguments."""
        if role == "slave":
            return {"viscous": self.slave_viscous or self.viscous, "coulomb": self.slave_coulomb or self.coulomb}
        return {"viscous": self.viscous, "coulomb": self.coulomb}


def _model_error(top: Section) -> ModelError:
    dev = top.section("device")
    name = dev.string("profile", DEFAULT_PROFILE, choices=tuple(PROFILES))
    dev.done()
    prof = PROFILES[name]
    scale = [1.0] * 10
    if prof.gravity is not None:  # the plants' k8..k10, as factors of the paper's constants
        paper = OmniParameters.paper().k
        scale[7:10] = [g / p for g, p in zip(prof.gravity, paper[7:10])]
    me = top.section("model_error")
    has_v, has_c = me.has("viscous"), me.has("coulomb")
    out = ModelError(
        k_scale=me.vector("k_scale", 10, default=scale, positive=True),
        viscous=me.vector("viscous", default=list(prof.master_viscous), nonneg=True),
        coulomb=me.vector("coulomb", default=list(prof.master_coulomb), nonneg=True),
        slave_viscous=None if has_v else prof.slave_viscous,
        slave_coulomb=None if has_c else prof.slave_coulomb,
        profile=name,
    )
    me.done()
    return out


@dataclass(frozen=True)
class Scenario:
    name: str
    path: str
    duration_s: float
    delay_ms: float
    motion: ReferenceMotion
    hand: HandImpedance
    obstacles: tuple
    model_error: ModelError
    slave_start: tuple[float, float, float]
    startup_s: float
    operator_model: str = "scripted"
    reactive: ReactiveSettings = ReactiveSettings()


def _deg(v: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(math.radians(x) for x in v)


def load_scenario(path: str | Path) -> Scenario:
    top = Section(load_yaml(path), path)
    name = top.string("name", Path(path).stem)
    duration = top.number("duration_s", positive=True, maximum=3600.0)
    delay = top.number("delay_ms", 0.0, nonneg=True, maximum=MAX_DELAY_MS)
    startup = top.number("startup_s", 1.0, nonneg=True)

    op = top.section("operator", default_empty=False)
    raw = op.raw_list("waypoints_deg")
    waypoints = []
    for i, w in enumerate(raw):
        key = f"waypoints_deg[{i}]"
        if not isinstance(w, list) or len(w) != 4:
            raise op.error(key, f"must be [t_s, q1_deg, q2_deg, q3_deg], got {w!r}")
        vals = [op._check_number(f"{key}[{j}]", x, False, False, None, None, False) for j, x in enumerate(w)]
        waypoints.append([vals[0]] + [math.radians(x) for x in vals[1:]])
    if not waypoints:
        raise op.error("waypoints_deg", "needs at least one waypoint")
    for i in range(1, len(waypoints)):
        if waypoints[i][0] <= waypoints[i - 1][0]:
            raise op.error(f"waypoints_deg[{i}]", "times must increase strictly")
    sines = []
    for s in op.items("sines"):
        joint = int(s.number("joint", integer=True, minimum=1, maximum=3))
        sines.append(Sine(joint=joint - 1,
                          amplitude=math.radians(s.number("amplitude_deg")),
                          period=s.number("period_s", positive=True),
                          phase=math.radians(s.number("phase_deg", 0.0)),
                          start=s.number("start_s", 0.0, nonneg=True)))
        s.done()
    hand_sec = op.section("hand")
    hand = HandImpedance(
        stiffness=hand_sec.vector("stiffness", default=list(HandImpedance().stiffness), positive=True),
        damping=hand_sec.vector("damping", default=list(HandImpedance().damping), nonneg=True),
        gravity_support=hand_sec.number("gravity_support", 1.0, nonneg=True, maximum=2.0),
        mass=hand_sec.number("mass", HandImpedance().mass, nonneg=True, maximum=5.0),
    )
    hand_sec.done()
    model = op.string("model", "scripted", choices=("scripted", "reactive"))
    rs = op.section("reactive")
    d = ReactiveSettings()
    reactive = ReactiveSettings(
        reaction_s=rs.number("reaction_s", d.reaction_s, nonneg=True, maximum=2.0),
        hold_level=rs.number("hold_level", d.hold_level, positive=True, maximum=1.0),
        withdraw_level=rs.number("withdraw_level", d.withdraw_level, positive=True, maximum=1.0),
        hold_s=rs.number("hold_s", d.hold_s, nonneg=True, maximum=30.0),
        adapt_s=rs.number("adapt_s", d.adapt_s, nonneg=True, maximum=10.0))
    rs.done()
    op.done()
    motion = ReferenceMotion(waypoints, sines)

    obstacles = []
    for ob in top.items("obstacles"):
        kind = ob.string("type", choices=("joint_wall", "sponge"))
        if kind == "joint_wall":
            obstacles.append(JointWall(
                joint=int(ob.number("joint", integer=True, minimum=1, maximum=3)) - 1,
                position=math.radians(ob.number("position_deg")),
                side=ob.string("side", "upper", choices=("upper", "lower")),
                stiffness=ob.number("stiffness", 3.0, positive=True),
                damping=ob.number("damping", 0.01, nonneg=True)))
        else:
            normal = ob.vector("normal")
            norm = math.sqrt(sum(x * x for x in normal))
            if norm < 1e-9:
                raise ob.error("normal", "must not be zero")
            obstacles.append(Sponge(
                point=ob.vector("point"),
                normal=tuple(x / norm for x in normal),  # type: ignore[arg-type]
                stiffness=ob.number("stiffness", 300.0, positive=True),
                damping=ob.number("damping", 2.0, nonneg=True),
                friction=ob.number("friction", 1.0, nonneg=True)))
        ob.done()

    model_error = _model_error(top)
    if top.has("slave_start_deg"):
        slave_start = _deg(top.vector("slave_start_deg"))
    else:
        slave_start = motion.start_position
    top.done()
    return Scenario(name=name, path=str(path), duration_s=duration, delay_ms=delay, motion=motion,
                    hand=hand, obstacles=tuple(obstacles), model_error=model_error,
                    slave_start=slave_start, startup_s=startup, operator_model=model, reactive=reactive)  # type: ignore[arg-type]
