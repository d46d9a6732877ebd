"""The safety states of the cores, in memory on a simulated device: no sockets, no sleeps."""

import math

import pytest

from common.core.control import Gains, Thresholds
from common.model.dynamics import PhantomOmni
from common.core.messages import MasterState, SlaveErrors
from common.core.safety import MASTER_TRANSITIONS, SLAVE_TRANSITIONS, MasterMode, SafetySettings, SlaveMode
from common.hal.sim.plant import SimulatedOmni
from common.core.cores import MasterCore, SlaveCore, command
from common.settings.schema import default_of
from common.settings.side import SlaveControl

DT = 1 / 1600
GAINS = Gains((400.0,) * 3, (40.0,) * 3)
HOLD = default_of(SlaveControl, "hold_damping")  # the settings' default
Z = (0.0, 0.0, 0.0)


def slave_rig(q0=(0.0, 0.5, 0.5)):
    core = SlaveCore(PhantomOmni(), GAINS, 20.0, HOLD)
    dev = SimulatedOmni(q0=q0, encoder_quantum=0.0)
    dev.configure()
    dev.activate()
    return core, dev


def run(core, dev, t0, seconds, master_q=None, seq0=1):
    """Step the slave for ``seconds`` with a still master at master_q (None: no master)."""
    n = int(seconds / DT)
    out = []
    for i in range(n):
        t = t0 + i * DT
        if master_q is not None:
            core.on_state(MasterState(seq0 + i, t, master_q, Z, Z), t)
        tau, _ = core.step(t, dev.read(t).q)
        command(dev, tau, t)
        out.append((t, tuple(dev.q), tuple(dev.qd), tau, core.mode))
    return out


def test_the_tables_cover_every_state_and_event():
    for mode in SlaveMode:
        for ev in ("state", "link_lost", "limit"):
            assert (mode, ev) in SLAVE_TRANSITIONS
    for mode in MasterMode:
        for ev in ("link_up", "link_lost"):
            assert (mode, ev) in MASTER_TRANSITIONS


def test_waiting_commands_no_motion():
    core, dev = slave_rig()
    rows = run(core, dev, 0.0, 1.0)
    assert all(r[4] is SlaveMode.WAITING for r in rows)
    assert max(abs(v) for r in rows for v in r[2]) < 0.05  # it settles, it is not driven


def test_rendezvous_with_a_far_master_is_slow_and_ramped_then_tracks():
    core, dev = slave_rig((0.0, 0.5, 0.5))
    far = (0.5, 0.9, 0.8)
    rows = run(core, dev, 0.0, 3.0, master_q=far)
    modes = [r[4] for r in rows]
    assert modes[0] is SlaveMode.RESUMING and modes[-1] is SlaveMode.TRACKING
    assert max(abs(v) for r in rows for v in r[2]) < 0.8  # never snaps: the 0.5 rad/s walk plus tracking overshoot
    taus = [r[3][0] for r in rows]
    assert max(abs(b - a) for a, b in zip(taus, taus[1:])) < 0.01  # no torque step
    assert all(abs(a - b) < 0.01 for a, b in zip(rows[-1][1], far))
    names = [(a, ev, b) for _, a, ev, b in core.transitions]
    assert names == [("WAITING", "state", "RESUMING"), ("RESUMING", "caught_up", "TRACKING")]


def test_link_loss_holds_and_the_return_resumes():
    core, dev = slave_rig()
    run(core, dev, 0.0, 1.0, master_q=(0.0, 0.5, 0.5))
    assert core.mode is SlaveMode.TRACKING
    core.link_lost(1.0)
    assert core.mode is SlaveMode.HOLD and core.latest is None
    rows = run(core, dev, 1.0, 0.5)
    assert all(r[4] is SlaveMode.HOLD for r in rows)
    rows = run(core, dev, 1.5, 1.0, master_q=(0.2, 0.5, 0.5), seq0=10**6)
    assert rows[0][4] is SlaveMode.RESUMING and rows[-1][4] is SlaveMode.TRACKING


def test_overspeed_trips_to_hold_until_quiet():
    core = SlaveCore(PhantomOmni(), GAINS, 20.0, HOLD, safety=SafetySettings(max_speed=1.0, quiet_s=0.2))
    core.on_state(MasterState(1, 0.0, (0.0, 0.5, 0.5), Z, Z), 0.0)
    t = 0.0
    for i in range(400):  # a fast ramp of the measured angle: 3 rad/s
        t = i * DT
        core.step(t, (3.0 * t, 0.5, 0.5))
    assert core.mode is SlaveMode.HOLD and "speed" in (core.limit_reason or "")
    assert any(ev == "limit" for _, _, ev, _ in core.transitions)


def test_master_feedback_fades_out_without_link_and_ramps_in_when_the_slave_tracks():
    core = MasterCore(PhantomOmni(), GAINS, Thresholds.degrees(3, 7, 7), 20.0, gravity_compensation="thresholded")
    q = (0.0, 0.5, 0.5)
    for i in range(10):
        core.step(i * DT, q)
    big = SlaveErrors(1, 0.0, 5, (0.3, 0.0, 0.0), Z, Z, int(SlaveMode.TRACKING))
    assert core.on_errors(big, 10 * DT)
    taus = [core.step((10 + i) * DT, q)[0][0] for i in range(800)]
    assert taus[0] == pytest.approx(0.0, abs=1e-3) and abs(taus[-1]) > 0.2
    assert max(abs(b - a) for a, b in zip(taus, taus[1:])) < 0.01  # ramped in over 0.3 s
    last = taus[-1]
    core.link_lost(1.0)
    fade = [core.step(1.0 + i * DT, q)[0][0] for i in range(0, 600)]
    assert core.mode is MasterMode.NO_FEEDBACK
    assert fade[0] == pytest.approx(last) and fade[-1] == 0.0  # gone within ramp_s = 0.3 s ...
    assert max(abs(b - a) for a, b in zip([last] + fade, fade)) < 0.005  # ... at a bounded rate
    assert all(abs(x) <= abs(last) + 1e-12 for x in fade)
    resuming = SlaveErrors(2, 0.0, 800, (0.3, 0.0, 0.0), Z, Z, int(SlaveMode.RESUMING))
    core.on_errors(resuming, 1.5)
    assert core.step(1.5 + DT, q)[0] == Z  # no feedback on a slave that is still resynchronising
    tracking = SlaveErrors(3, 0.0, 1400, (0.3, 0.0, 0.0), Z, Z, int(SlaveMode.TRACKING))
    core.on_errors(tracking, 1.6)
    back = [core.step(1.6 + i * DT, q)[0][0] for i in range(1, 800)]
    assert abs(back[0]) < 0.01 and abs(back[-1]) > 0.2  # ramped from the slave's first TRACKING report


def test_non_finite_torque_never_reaches_the_device():
    dev = SimulatedOmni(q0=(0.0, 0.5, 0.5))
    dev.configure()
    dev.activate()
    assert not command(dev, (math.nan, 0.0, 0.0), 0.0)
    assert dev.applied == Z and not dev.enabled
