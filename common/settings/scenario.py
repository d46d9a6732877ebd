"""Scenarios (config/scenarios/*.yaml): the operator's motion, the hand, the obstacles,
the delay and the plants' model error, in SI units once read."""

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from msgspec import UNSET, Meta, UnsetType, field

from ..hal.sim.environment import HandImpedance, JointWall, Sponge
from ..hal.sim.profiles import DEFAULT_PROFILE, PROFILES
from ..model.dynamics import OmniParameters
from ..hal.sim.operator import ReactiveSettings
from ..hal.sim.motion import ReferenceMotion, Sine
from .reader import ConfigError, load_yaml
from .schema import Origin, Schema, convert

MAX_DELAY_MS = 5000.0

Positive = Annotated[float, Meta(gt=0)]
NonNeg = Annotated[float, Meta(ge=0)]
Vec3 = tuple[float, float, float]
Joint = Annotated[int, Meta(ge=1, le=3)]
# the simulator's classes hold their own defaults: the schema reads them from there
_HAND, _REACTIVE = HandImpedance(), ReactiveSettings()
_WALL, _SPONGE = JointWall(0, 0.0), Sponge((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))


class SineSection(Schema, frozen=True):
    """One of ``operator.sines``."""
    joint: Joint
    amplitude_deg: float
    period_s: Positive
    phase_deg: float = 0.0
    start_s: NonNeg = 0.0


class HandSection(Schema, frozen=True):
    """``operator.hand``."""
    stiffness: tuple[Positive, Positive, Positive] = _HAND.stiffness
    damping: tuple[NonNeg, NonNeg, NonNeg] = _HAND.damping
    gravity_support: Annotated[float, Meta(ge=0, le=2.0)] = _HAND.gravity_support
    mass: Annotated[float, Meta(ge=0, le=5.0)] = _HAND.mass


class ReactiveSection(Schema, frozen=True):
    """``operator.reactive``."""
    reaction_s: Annotated[float, Meta(ge=0, le=2.0)] = _REACTIVE.reaction_s
    hold_level: Annotated[float, Meta(gt=0, le=1.0)] = _REACTIVE.hold_level
    withdraw_level: Annotated[float, Meta(gt=0, le=1.0)] = _REACTIVE.withdraw_level
    hold_s: Annotated[float, Meta(ge=0, le=30.0)] = _REACTIVE.hold_s
    adapt_s: Annotated[float, Meta(ge=0, le=10.0)] = _REACTIVE.adapt_s


class OperatorSection(Schema, frozen=True):
    """``operator``."""
    waypoints_deg: Annotated[tuple[tuple[float, float, float, float], ...], Meta(min_length=1)]
    """[t_s, q1_deg, q2_deg, q3_deg], times increasing strictly."""
    sines: tuple[SineSection, ...] = ()
    hand: HandSection = field(default_factory=HandSection)
    model: Literal["scripted", "reactive"] = "scripted"
    reactive: ReactiveSection = field(default_factory=ReactiveSection)


class JointWallSection(Schema, tag_field="type", tag="joint_wall", frozen=True):
    joint: Joint
    position_deg: float
    side: Literal["upper", "lower"] = "upper" if _WALL.side == "upper" else "lower"
    stiffness: Positive = _WALL.stiffness
    damping: NonNeg = _WALL.damping


class SpongeSection(Schema, tag_field="type", tag="sponge", frozen=True):
    point: Vec3
    normal: Vec3
    stiffness: Positive = _SPONGE.stiffness
    damping: NonNeg = _SPONGE.damping
    friction: NonNeg = _SPONGE.friction


class ProfileSection(Schema, frozen=True):
    """``device`` of a scenario: what the simulated plants are made of."""
    profile: str = DEFAULT_PROFILE


class ModelErrorSection(Schema, frozen=True):
    """``model_error``: the profile's (``device.profile``) where a key is absent."""
    k_scale: tuple[Positive, Positive, Positive, Positive, Positive, Positive, Positive, Positive, Positive,
                   Positive] | UnsetType = UNSET
    viscous: tuple[NonNeg, NonNeg, NonNeg] | UnsetType = UNSET
    coulomb: tuple[NonNeg, NonNeg, NonNeg] | UnsetType = UNSET


class ScenarioFile(Schema, frozen=True):
    """A scenario file (config/scenarios/*.yaml)."""
    duration_s: Annotated[float, Meta(gt=0, le=3600.0)]
    operator: OperatorSection
    name: str | UnsetType = UNSET                      # the file's name
    delay_ms: Annotated[float, Meta(ge=0, le=MAX_DELAY_MS)] = 0.0
    startup_s: NonNeg = 1.0
    obstacles: tuple[JointWallSection | SpongeSection, ...] = ()
    device: ProfileSection = field(default_factory=ProfileSection)
    model_error: ModelErrorSection = field(default_factory=ModelErrorSection)
    slave_start_deg: Vec3 | UnsetType = UNSET          # the first waypoint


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


def _model_error(top: ScenarioFile, source: str) -> ModelError:
    name = top.device.profile
    if name not in PROFILES:
        raise ConfigError(source, "device.profile", f"must be one of {', '.join(PROFILES)}; got {name!r}")
    prof = PROFILES[name]
    scale = [1.0] * 10
    if prof.gravity is not None:  # the plants' k8..k10, as factors of the paper's constants
        paper = OmniParameters.paper().k
        scale[7:10] = [g / p for g, p in zip(prof.gravity, paper[7:10])]
    me = top.model_error
    return ModelError(
        k_scale=tuple(scale) if isinstance(me.k_scale, UnsetType) else me.k_scale,
        viscous=prof.master_viscous if isinstance(me.viscous, UnsetType) else me.viscous,
        coulomb=prof.master_coulomb if isinstance(me.coulomb, UnsetType) else me.coulomb,
        slave_viscous=prof.slave_viscous if isinstance(me.viscous, UnsetType) else None,
        slave_coulomb=prof.slave_coulomb if isinstance(me.coulomb, UnsetType) else None,
        profile=name,
    )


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


def _deg(v: tuple[float, ...]) -> tuple[float, float, float]:
    return (math.radians(v[0]), math.radians(v[1]), math.radians(v[2]))


def load_scenario(path: str | Path) -> Scenario:
    """A scenario file (a shipped one, ``config/scenarios/paper.yaml``, from any directory)."""
    return scenario_from_dict(load_yaml(path), source=str(path))


def scenario_from_dict(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """A scenario from a mapping as its YAML would give it (a sweep's grid point): the same
    checks as a file's, an error naming ``source`` and the field; ``name`` defaults to the
    stem of ``source``."""
    top = convert(data, ScenarioFile, source)
    op = Origin(source, "operator")
    waypoints: list[list[float]] = []
    for i, w in enumerate(top.operator.waypoints_deg):
        if waypoints and w[0] <= waypoints[-1][0]:
            raise op.error(f"waypoints_deg[{i}]", "times must increase strictly")
        waypoints.append([w[0], math.radians(w[1]), math.radians(w[2]), math.radians(w[3])])
    sines = [Sine(joint=s.joint - 1, amplitude=math.radians(s.amplitude_deg), period=s.period_s,
                  phase=math.radians(s.phase_deg), start=s.start_s) for s in top.operator.sines]
    h = top.operator.hand
    hand = HandImpedance(stiffness=h.stiffness, damping=h.damping, gravity_support=h.gravity_support, mass=h.mass)
    r = top.operator.reactive
    reactive = ReactiveSettings(reaction_s=r.reaction_s, hold_level=r.hold_level, withdraw_level=r.withdraw_level,
                                hold_s=r.hold_s, adapt_s=r.adapt_s)
    motion = ReferenceMotion(waypoints, sines)
    obstacles: list[JointWall | Sponge] = []
    for i, ob in enumerate(top.obstacles):
        if isinstance(ob, JointWallSection):
            obstacles.append(JointWall(joint=ob.joint - 1, position=math.radians(ob.position_deg), side=ob.side,
                                       stiffness=ob.stiffness, damping=ob.damping))
        else:
            norm = math.sqrt(sum(x * x for x in ob.normal))
            if norm < 1e-9:
                raise ConfigError(source, f"obstacles[{i}].normal", "must not be zero")
            obstacles.append(Sponge(point=ob.point, normal=(ob.normal[0] / norm, ob.normal[1] / norm,
                                                             ob.normal[2] / norm),
                                    stiffness=ob.stiffness, damping=ob.damping, friction=ob.friction))
    model_error = _model_error(top, source)
    slave_start = motion.start_position if isinstance(top.slave_start_deg, UnsetType) else _deg(top.slave_start_deg)
    return Scenario(name=Path(source).stem if isinstance(top.name, UnsetType) else top.name, path=source,
                    duration_s=top.duration_s, delay_ms=top.delay_ms, motion=motion, hand=hand,
                    obstacles=tuple(obstacles), model_error=model_error, slave_start=slave_start,
                    startup_s=top.startup_s, operator_model=top.operator.model, reactive=reactive)
