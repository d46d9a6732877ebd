"""The simulated Phantom Omni behaves like a device, not like a mock that echoes commands."""

import math

import numpy as np
import pytest

from common.model.dynamics import PhantomOmni, tip_position
from common.hal.backends import make_device
from common.hal.device import TRANSITIONS, DeviceError, Lifecycle, Status
from common.hal.sim.motion import ReferenceMotion
from common.hal.sim.environment import HandImpedance, JointWall, Obstacles, Operator, Sponge
from common.hal.sim.plant import SimulatedOmni

DT = 1 / 1600


def active(**kw):
    d = SimulatedOmni(**kw)
    d.configure()
    d.activate()
    return d


def test_lifecycle_table_and_misuse():
    d = SimulatedOmni()
    assert d.state is Lifecycle.UNCONFIGURED
    with pytest.raises(DeviceError):
        d.activate()
    d.configure()
    assert d.state is Lifecycle.INACTIVE
    assert d.write((0.1, 0.1, 0.1), 0.0) is Status.NOT_ACTIVE and d.applied == (0.0, 0.0, 0.0)
    d.activate()
    assert d.write((0.1, 0.1, 0.1), 0.0) is Status.OK
    d.deactivate()
    assert d.applied == (0.1, 0.1, 0.1) and d._tau == (0.0, 0.0, 0.0)
    d.shutdown()
    assert d.state is Lifecycle.FINALIZED
    assert all(target in Lifecycle for target in TRANSITIONS.values())


def test_unpowered_arm_falls_under_gravity_and_stops_at_its_joint_range():
    d = active(q0=(0.0, 0.5, 1.2), coulomb=(0, 0, 0))
    for i in range(1, 1600 * 2):
        d.read(i * DT)
    # the lower arm swings down (q3 towards 0) and the shoulder's k10 spring lifts towards pi/2
    assert d.q[2] < 1.2 - 0.3
    assert PhantomOmni().within_limits(d.q)


def test_torque_produces_the_acceleration_of_the_plant_model():
    plant = PhantomOmni()
    d = active(plant=plant, q0=(0.0, 0.6, 0.5), coulomb=(0, 0, 0), viscous=(0, 0, 0), encoder_quantum=0.0)
    tau = (0.05, -0.03, 0.02)
    d.write(tau, 0.0)
    n = 16
    d.read(n * DT / 2)  # 8 internal steps... integrate a short time
    expected = plant.forward_dynamics([0.0, 0.6, 0.5], [0, 0, 0], tau)
    h = n * DT / 2
    got = (np.array(d.qd)) / h
    assert np.allclose(got, expected, rtol=0.05)


def test_hard_stops_hold_against_full_torque():
    d = active(q0=(0.0, 0.5, 0.5))
    for i in range(1, 3200):
        d.write((0.35, 0.35, -0.35), i * DT)
        d.read(i * DT)
        assert PhantomOmni().within_limits(d.q)
    assert d.q[0] == pytest.approx(0.98)
    assert d.at_stop


def test_torque_is_saturated_and_non_finite_commands_are_rejected():
    d = active(torque_limit=(0.2, 0.2, 0.2))
    assert d.write((1.0, -1.0, 0.1), 0.0) is Status.SATURATED
    assert d.applied == (0.2, -0.2, 0.1)
    assert d.write((math.nan, 0.0, 0.0), 0.0) is Status.REJECTED
    assert d.applied == (0.0, 0.0, 0.0)


def test_encoders_quantize_and_reading_is_not_the_command():
    d = active(q0=(0.1234567, 0.5, 0.5), encoder_quantum=4e-4)
    r = d.read(DT)
    for x in r.q:
        assert abs(x / 4e-4 - round(x / 4e-4)) < 1e-9
    assert abs(r.q[0] - 0.1234567) <= 2e-4


def test_coulomb_friction_holds_a_small_torque():
    d = active(q0=(0.0, 0.5, 0.5), coulomb=(5e-3, 0, 0), encoder_quantum=0.0)
    d.write((3e-3, 0.0, 0.0), 0.0)
    d.read(1.0)
    assert abs(d.q[0]) < 0.03  # below breakaway: only the creep of the regularised Coulomb model
    d2 = active(q0=(0.0, 0.5, 0.5), coulomb=(0.0, 0, 0), encoder_quantum=0.0)
    d2.write((3e-3, 0.0, 0.0), 0.0)
    d2.read(1.0)
    assert d2.q[0] > 0.3


def test_joint_wall_pushes_back_only_when_penetrated():
    wall = JointWall(joint=0, position=0.2, side="upper", stiffness=3.0, damping=0.0)
    out = [0.0, 0.0, 0.0]
    assert not wall.torque_on((0.1, 0.5, 0.5), (0, 0, 0), out) and out == [0.0, 0.0, 0.0]
    assert wall.torque_on((0.3, 0.5, 0.5), (0, 0, 0), out)
    assert out[0] == pytest.approx(-0.3)


def test_sponge_force_is_normal_and_never_pulls():
    sp = Sponge(point=(0.0, 0.0, -0.135), normal=(1.0, 0.0, 0.0), stiffness=200.0, damping=0.0, friction=0.0)
    q = (0.2, 0.5, 0.5)  # q1 > 0 puts the tip at x < 0: inside
    x = tip_position(*q)
    assert x[0] < 0
    out = [0.0, 0.0, 0.0]
    assert sp.torque_on(q, (0, 0, 0), out)
    J = PhantomOmni().jacobian(q)
    assert np.allclose(out, J.T @ np.array([200.0 * -x[0], 0, 0]))
    assert out[0] < 0  # pushes q1 back out
    out = [0.0, 0.0, 0.0]
    # moving out fast: damping would pull, the contact force is clipped at zero instead
    sp2 = Sponge(point=(0.0, 0.0, -0.135), normal=(1.0, 0.0, 0.0), stiffness=200.0, damping=1e4, friction=0.0)
    sp2.torque_on(q, (-5.0, 0, 0), out)
    assert out == pytest.approx([0.0, 0.0, 0.0])


def test_slave_is_stopped_by_an_obstacle_fixed_in_space():
    env = Obstacles([JointWall(joint=0, position=0.1, side="upper", stiffness=5.0, damping=0.05)])
    d = active(q0=(0.0, 0.5, 0.5), environment=env)
    for i in range(1, 3200):
        d.write((0.1, 0.0, 0.0), i * DT)
        d.read(i * DT)
    assert d.truth is not None and d.truth.contact_mask() == d.contact_mask == 1
    assert 0.1 < d.q[0] < 0.1 + 0.1 / 5.0 + 0.01  # equilibrium penetration tau/k


def test_operator_drags_the_master_along_its_script_and_yields_to_feedback():
    motion = ReferenceMotion([[0.0, 0.0, 0.5, 0.5], [2.0, 0.3, 0.5, 0.5]])
    op = Operator(motion, HandImpedance(), PhantomOmni().params)
    d = active(q0=(0.0, 0.5, 0.5), environment=op)
    for i in range(1, 1600 * 3):
        d.read(i * DT)
    assert d.q[0] == pytest.approx(0.3, abs=0.01)
    d.write((-0.2, 0.0, 0.0), 3.0)
    for i in range(1600 * 3, 1600 * 5):
        d.read(i * DT)
    assert d.q[0] == pytest.approx(0.3 - 0.2 / 4.0, abs=0.01)  # the hand's stiffness is 4 N*m/rad


def test_backends_load_by_name():
    d = make_device("simulated", q0=(0.0, 0.5, 0.5))
    assert isinstance(d, SimulatedOmni)
    with pytest.raises(DeviceError, match="unknown device backend"):
        make_device("nope")
    with pytest.raises(DeviceError, match="outside the joint limits"):
        SimulatedOmni(q0=(0.0, 0.0, 1.5))


def test_inlined_step_matches_the_model_forward_dynamics():
    # the simulator writes the dynamics out for speed; it must be the model's, for both C forms
    for form in ("christoffel", "printed"):
        plant = PhantomOmni(coriolis_form=form)
        rng = np.random.default_rng(3)
        for _ in range(50):
            q0 = (rng.uniform(-0.5, 0.5), rng.uniform(0.3, 1.2), rng.uniform(0.3, 1.2))
            if not plant.within_limits(q0):
                continue
            qd0 = rng.uniform(-2, 2, 3)
            tau = rng.uniform(-0.2, 0.2, 3)
            d = active(plant=plant, q0=q0, viscous=(0, 0, 0), coulomb=(0, 0, 0), encoder_quantum=0.0)
            d.qd = list(qd0)
            d.write(tuple(tau), 0.0)
            d.read(d.h)  # one physics step
            expected = qd0 + d.h * plant.forward_dynamics(q0, qd0, tau)
            assert np.allclose(d.qd, expected, rtol=1e-10, atol=1e-13)


def test_vectorised_motion_equals_the_scalar_one():
    from common.settings import load_scenario
    motion = load_scenario("config/scenarios/paper.yaml").motion
    ts = np.linspace(-1.0, 50.0, 4001)
    q, qd = motion.evaluate_many(ts)
    for i in range(0, len(ts), 7):
        qs, qds, _ = motion.evaluate(float(ts[i]))
        assert np.allclose(q[i], qs, atol=1e-12) and np.allclose(qd[i], qds, atol=1e-10)


def test_motion_is_smooth_across_waypoints():
    motion = ReferenceMotion([[0.0, 0.0, 0.5, 0.5], [1.0, 0.3, 0.6, 0.4], [2.0, 0.0, 0.5, 0.5]])
    for tw in (1.0, 2.0):
        a, b = motion.evaluate(tw - 1e-6), motion.evaluate(tw + 1e-6)
        for x, y in zip(a, b):
            assert np.allclose(x, y, atol=1e-4)


@pytest.mark.parametrize("env_kind", ["obstacles", "operator", "none"])
def test_compiled_step_equals_the_python_step(env_kind):
    import os
    from common.hal.sim import plant as sim
    if sim._plant is None:
        pytest.skip("the compiled step was not built here (no C compiler when the package was installed)")
    if os.environ.get("TELEOP_PURE_PYTHON"):
        pytest.skip("TELEOP_PURE_PYTHON is set: the compiled step is disabled")
    from common.settings import load_scenario
    sc = load_scenario("config/scenarios/paper.yaml")

    def make():
        if env_kind == "obstacles":
            env = Obstacles(sc.obstacles)
        elif env_kind == "operator":
            env = Operator(sc.motion, sc.hand, PhantomOmni().params, resample_s=DT, duration_s=5.0)
        else:
            env = None
        return active(q0=(0.0, 0.5, 0.35), environment=env, coulomb=(4e-3, 4e-3, 3e-3))
    a, b = make(), make()
    assert a.kernel == "compiled"
    b._compiled = None  # the Python reference
    if env_kind == "operator":
        assert a.environment._spec is not None
        b.environment._spec = None  # the hand's Python arithmetic too
    rng = np.random.default_rng(5)
    masks, stops = set(), set()
    for i in range(1, 4000):
        tau = tuple(rng.uniform(-0.2, 0.3, 3)) if i < 2500 else (0.35, -0.35, 0.35)  # then into the stops
        for d in (a, b):
            d.write(tau, i * DT)
            d.read(i * DT)
        assert np.allclose(a.q, b.q, atol=1e-12) and np.allclose(a.qd, b.qd, atol=1e-10), i
        assert a.env_torque == b.env_torque or env_kind != "operator"  # the hand: bit for bit
        assert a.contact_mask == b.contact_mask and a.at_stop == b.at_stop
        masks.add(a.contact_mask)
        stops.add(a.at_stop)
    assert a.t == b.t
    if env_kind != "operator":  # (the hand keeps the master off its stops)
        assert True in stops  # the comparison went through the hard stops
    if env_kind == "obstacles":
        assert len(masks) > 1  # and through contacts
