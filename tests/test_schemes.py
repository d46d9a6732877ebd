"""The textbook properties of the delay-robust schemes (docs/schemes.md), as property tests:
on the passivity observer and controller alone, on a 1-DOF master-slave pair over a lossy
delayed channel with random operator forces, and on the Omni through the virtual runner
(the real cores, the real wire format)."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from common.core.protocol import Endpoint, Rejected
from common.core.messages import MasterState
from common.core import schemes
from common.core.schemes import MasterCommand, PortObserver, Scheme, limit_wave, passivity_factor, wave_alpha
from common.experiments.compare import audit_point
from common.experiments.energy_audit import LIMIT_J, MAX_CHATTER, device_energy
from common.experiments.trace import COL, TRACE_COLUMNS
from common.experiments.virtual import run_virtual
from common.model.dynamics import gravity3
from common.settings import load_scenario, load_side_config

WALL = "config/scenarios/wall.yaml"
PAPER = "config/scenarios/paper.yaml"
HOLD = "tests/scenarios/wall_hold.yaml"


# -- the observer and its controller ------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.35, 0.35), st.floats(-2e-3, 2e-3), st.integers(0, 40), st.booleans()),
                min_size=1, max_size=300), st.floats(0.01, 1.0))
def test_the_passivity_controller_keeps_the_observer_non_negative_whatever_the_motion(steps, step):
    """Random forces and displacements (the motion unknown when the force is chosen: never
    "surely" absorbing); the peer's input energy arrives late, out of order or never.  While
    one tick's output at full force is below the reserve, the booked energy F . dq never
    takes W below zero (step 1: the factor free to move at once); with a smaller step the
    factor stays in [0, 1] and moves at most ``step`` a tick (the price: W may dip while it
    fades, measured on the Omni below)."""
    for st_ in (1.0, step):
        _one_port(steps, st_)


def _one_port(steps, step):
    obs = PortObserver()
    in_flight = []  # (arrival step, value)
    q, beta, reserve, sent = 0.0, 1.0, 1e-3, 0.0
    obs.observe((q, 0.0, 0.0))
    for k, (force, dq, lag, lost) in enumerate(steps):
        sent += abs(force * dq) * 0.5  # what the peer has put in so far
        if not lost:
            in_flight.append((k + lag, sent))
        for item in [x for x in in_flight if x[0] <= k]:
            obs.take_peer((item[1],) * 3)
            in_flight.remove(item)
        b = passivity_factor(obs.w(0), reserve, force, 0.0, math.inf, beta, step, step)
        assert 0.0 <= b <= 1.0 and abs(b - beta) <= step + 1e-15
        beta = b
        obs.hold(b * force, 0.0, 0.0)
        q += dq
        obs.observe((q, 0.0, 0.0))
        assert obs.w(0) >= -1e-18 or step < 1.0
        assert obs.peer_in[0] <= sent  # never more than was really sent


def test_the_observer_books_the_held_force_times_the_displacement():
    obs = PortObserver()
    obs.observe((0.0, 0.0, 0.0))
    obs.hold(0.2, -0.1, 0.0)
    obs.observe((0.01, 0.02, 0.5))
    assert obs.e_out[0] == pytest.approx(0.002) and obs.energy()[1] == pytest.approx(0.002)
    assert obs.energy() == (0.0, pytest.approx(0.002), 0.0)


@settings(max_examples=300, deadline=None)
@given(st.floats(-100, 100), st.floats(-100, 100))
def test_a_drift_correction_never_adds_wave_energy(corrected, incoming):
    assert abs(limit_wave(corrected, incoming)) <= abs(incoming)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-10, 10), min_size=1, max_size=400), st.floats(0.5, 200))
def test_the_wave_filter_takes_energy_out_at_every_horizon(x, hz):
    a, y, ex, ey = wave_alpha(hz, 1 / 1600), 0.0, 0.0, 0.0
    for v in x:
        y += a * (v - y)
        ex += v * v
        ey += y * y
        assert ey <= ex * (1 + 1e-12) + 1e-300


def test_peers_running_different_schemes_refuse_each_other_with_one_reason():
    m, s = Endpoint("master", scheme=1), Endpoint("slave", scheme=0)
    m.receive_datagram(s.encode_hello(0.0), 0.0)
    s.receive_datagram(m.encode_hello(0.0), 0.0)
    evs = s.receive_datagram(m.encode_state(MasterState(1, 0.0, (0.1, 0.5, 0.4), (0,) * 3, (0,) * 3), 0.0), 0.0)
    assert evs == [Rejected("scheme_mismatch")] and s.counters.rejected_by_reason == {"scheme_mismatch": 1}
    assert s.link.name == "WAITING"


# -- a 1-DOF pair: P-P with TDPA over a lossy delayed channel ---------------------------------

def one_dof(delay_s, loss, force, pc=True, dc=True, wall=0.05, k_wall=1000.0, seconds=6.0, seed=0):
    """Two 1-DOF inertias (2e-3 kg m^2) coupled position-position (slave K 1 N*m/rad, B
    0.05; the master's coupling a third of it, as a force-scaled pair: the slave's spring
    asks more energy than the operator puts in, so the controllers have work to do),
    the slave's reference integrated from v' = beta (v_m + drift term), the master's
    coupling scaled by its controller; a stiff wall on the slave at ``wall``.  Returns the
    observer histories, the controllers' factors and the final drift of the slave's
    reference from the master's position."""
    rng = np.random.default_rng(seed)
    dt, n, lag = 1 / 1600, int(seconds * 1600), int(round(delay_s * 1600))
    j, kc, bc, scale = 2e-3, 1.0, 0.05, 1.0 / 3.0
    xm = vm = xs = vs = 0.0
    r = 0.0
    om, os_ = PortObserver(), PortObserver()
    m2s, s2m = [None] * (lag + 1), [None] * (lag + 1)
    last_m = (0.0, 0.0, 0.0)  # (x, v, E_in) of the master, as received
    last_s = (0.0, 0.0)       # (x, E_in) of the slave, as received
    bm = bs = 1.0
    wm, ws, betas, gaps = [], [], [], []
    for k in range(n):
        t = k * dt
        got = m2s[k % (lag + 1)]
        if got is not None:
            last_m = got
            os_.take_peer((got[2],) * 3)
        got = s2m[k % (lag + 1)]
        if got is not None:
            last_s = got
            om.take_peer((got[1],) * 3)
        om.observe((xm, 0.0, 0.0))  # each port books F . dq of the tick that ended
        os_.observe((xs, 0.0, 0.0))
        # master: coupling to the slave's position as received, through its controller
        fm = scale * (kc * (last_s[0] - xm) - bc * vm)
        bm = passivity_factor(om.w(0), 1e-4, fm, vm, 0.05, bm, 1.0, 1.0) if pc else 1.0
        fm *= bm
        om.hold(fm, 0.0, 0.0)
        # slave: the reference integrated from beta * v, the force through its controller
        v = last_m[1] + (max(-0.5, min(0.5, 2.0 * (last_m[0] - r))) if dc else 0.0)
        vp = bs * v
        r += vp * dt
        fs = kc * (r - xs) + bc * (vp - vs)
        bs = passivity_factor(os_.w(0), 1e-4, fs, vs, 0.05, bs, 1.0, 1.0) if pc else 1.0
        fs *= bs
        os_.hold(fs, 0.0, 0.0)
        env = -k_wall * (xs - wall) - 0.05 * vs if xs > wall else 0.0
        vm += (force(t, xm, vm) + fm) / j * dt
        xm += vm * dt
        vs += (fs + env) / j * dt
        xs += vs * dt
        m2s[k % (lag + 1)] = None if rng.random() < loss else (xm, vm, om.energy()[0])
        s2m[k % (lag + 1)] = None if rng.random() < loss else (xs, os_.energy()[0])
        wm.append(om.w(0))
        ws.append(os_.w(0))
        betas += [bm, bs]
        gaps.append(last_m[0] - r)  # the reference's drift from the master's position
    return np.array(wm), np.array(ws), np.array(betas), abs(np.mean(gaps[-800:]))


def push(amplitude, period, phase):
    """A hand (0.5 N*m/rad, 0.02 N*m*s/rad around its intended position) that reaches into
    the wall and back in bursts for 4 s, then holds the master at rest at 0."""
    def hand(t, x, v):
        target = amplitude * max(0.0, math.sin(2 * math.pi * t / period + phase)) if t < 4.0 else 0.0
        return 0.5 * (target - x) - 0.02 * v
    return hand


@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, 0.5), st.floats(0.0, 0.2), st.floats(0.05, 0.3), st.floats(0.5, 2.0), st.floats(0, 6.3),
       st.booleans())
def test_one_dof_tdpa_observers_stay_non_negative_and_controllers_only_remove(delay, loss, amp, period, phase, dc):
    wm, ws, betas, _ = one_dof(delay, loss, push(amp, period, phase), dc=dc, seconds=4.0)
    assert wm.min() >= 0.0 and ws.min() >= 0.0
    assert betas.min() >= 0.0 and betas.max() <= 1.0


@pytest.mark.parametrize("delay", [0.2, 0.5])
def test_one_dof_without_the_controllers_the_observers_go_negative_on_a_stiff_wall(delay):
    wm, ws, _, _ = one_dof(delay, 0.0, push(0.2, 1.0, 0.0), pc=False, seconds=4.0)
    assert min(wm.min(), ws.min()) < -1e-4  # so a sign error in the observer cannot pass


def test_one_dof_the_drift_compensator_closes_the_gap_the_controllers_leave():
    """While the slave's controller holds its force back, the reference waits (v' = beta v)
    and falls behind the master; the compensator closes that gap with energy the port has."""
    for d in (0.05, 0.2, 0.5):
        gap = one_dof(d, 0.0, push(0.2, 1.0, 0.0), dc=False)[3]
        assert gap > 1e-3
        assert one_dof(d, 0.0, push(0.2, 1.0, 0.0), dc=True)[3] < 0.2 * gap


# -- the Omni, through the real cores and wire ------------------------------------------------

def configs(scheme, **tdpa_or_wave):
    m = load_side_config("config/master.yaml", "master", scheme=scheme)
    s = load_side_config("config/slave.yaml", "slave", scheme=scheme)
    if tdpa_or_wave:
        sub = getattr(m.scheme, scheme)
        new = dataclasses.replace(m.scheme, **{scheme: dataclasses.replace(sub, **tdpa_or_wave)})
        m, s = dataclasses.replace(m, scheme=new), dataclasses.replace(s, scheme=new)
    return m, s


def short(path, seconds):
    return dataclasses.replace(load_scenario(path), duration_s=seconds)


@pytest.mark.slow
@settings(max_examples=6, deadline=None)
@given(st.sampled_from(["tdpa", "wave"]), st.sampled_from([WALL, PAPER]), st.floats(0.0, 1000.0), st.floats(0, 10),
       st.floats(0, 0.05), st.integers(0, 99), st.floats(0.5, 2.0), st.floats(6.0, 12.0))
def test_omni_the_controllers_and_channel_put_no_energy_into_the_devices(scheme, path, delay, jitter, loss, seed,
                                                                         stiff, seconds):
    """Random scenarios (wall.yaml or paper.yaml cut to 6-12 s, the hand 0.5-2 times as
    stiff and damped), delays 0-1000 ms, jitter and loss: the energy put into both
    devices, audited from the trace alone, stays within 2 mJ and the master's torque jumps
    by more than 0.1 N*m on at most 20 ticks."""
    hand = load_scenario(path).hand
    a = audit_point(path, scheme, delay, jitter, loss, seed, {
        "duration_s": seconds, "operator.hand.stiffness": [stiff * x for x in hand.stiffness],
        "operator.hand.damping": [stiff * x for x in hand.damping]})
    assert a["energy_in_max_j"] <= LIMIT_J and a["chatter_ticks"] <= MAX_CHATTER, a


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["tdpa", "wave"])
@pytest.mark.parametrize("path", [WALL, PAPER])
@pytest.mark.parametrize("delay", [0.0, 500.0, 1000.0])
def test_omni_whole_scenarios_pass_the_energy_audit(scheme, path, delay):
    a = audit_point(path, scheme, delay)
    assert a["passes"], a


def test_the_audit_sees_the_energy_a_non_passive_torque_puts_in():
    """The audit itself, on a trace made by hand: a slave pushed along by a constant 0.1 N*m
    over 0.01 rad has received 1 mJ; held still it has received nothing."""
    n = 11
    tr = np.zeros((n, len(TRACE_COLUMNS)))
    k = load_side_config("config/master.yaml", "master").model.build().params.k
    tr[:, COL["q_s1"]] = np.linspace(0.0, 0.01, n)
    tr[:, COL["tau_s1"]] = 0.1
    tr[:, COL["q_s2"]], tr[:, COL["q_m2"]] = 0.5, 0.5
    for c in ("tau_s", "tau_h"):
        g = gravity3(k, 0.5, 0.0)
        tr[:, COL[f"{c}2"]], tr[:, COL[f"{c}3"]] = g[1], g[2]
    tr[5, COL["tau_h1"]] = 0.2  # one jump up and one down
    a = device_energy(tr, k)
    assert a["energy_in_max_j"] == pytest.approx(1e-3) and a["chatter_ticks"] == 2


@pytest.mark.slow
@pytest.mark.parametrize("delay", [50.0, 500.0])
def test_omni_without_the_controllers_the_observers_go_negative_on_the_wall(delay):
    m, s = configs("tdpa", passivity_control=False)
    res = run_virtual(load_scenario(WALL), m, s, delay_ms=delay)
    assert min(res.trace[:, COL["energy_m"]].min(), res.trace[:, COL["energy_s"]].min()) < -1e-4


@pytest.mark.slow
def test_omni_drift_grows_with_delay_and_the_compensator_shrinks_it_without_breaking_passivity():
    gap = {}
    for delay in (100.0, 500.0):
        for dc in (False, True):
            m, s = configs("tdpa", drift_compensation=dc)
            res = run_virtual(load_scenario(WALL), m, s, delay_ms=delay)
            gap[(delay, dc)] = max(res.summary["scheme"]["drift_after_contact_rad"])
            assert device_energy(res.trace, m.model.build().params.k)["energy_in_max_j"] <= LIMIT_J
    assert gap[(500.0, False)] > gap[(100.0, False)]
    assert gap[(500.0, True)] < 0.2 * gap[(500.0, False)]


@pytest.mark.slow
@pytest.mark.parametrize("delay", [100.0, 250.0])
def test_omni_waves_in_contact_the_gap_is_force_times_delay_over_impedance(delay):
    """Quasi-static contact: the wave channel is a spring of stiffness b/T, so the master's
    position (as the slave last heard it) leads the slave's commanded one by F T / b."""
    m, s = configs("wave", drift_correction=False)
    rows = []

    def probe(t, master, slave):
        c = slave.core
        x = c.scheme.x
        if x is not None and c._tau is not None and t > 6.0 and slave.device.contact_mask:
            qs = c.last[0]
            g = gravity3(c.model.params.k, qs[1], qs[2])
            rows.append((t, c.latest.q[0] - x[0], c._tau[0] - g[0]))
    run_virtual(load_scenario(HOLD), m, s, delay_ms=delay, probe=probe)
    a = np.array(rows)
    gap, force = a[:, 1].mean(), a[:, 2].mean()
    b = m.scheme.wave.impedance[0]
    assert len(a) > 3000 and force > 0.005
    assert 0.8 < gap / (force * (delay / 1000.0) / b) < 1.25


# -- a scheme as a plug-in: one class and one entry point ----------------------------------

class SpringScheme(Scheme):
    """The test's own scheme: the slave tracks the master with eq 24, the master feels a
    joint spring (0.5 N*m/rad) towards the slave's position as the slave last answered."""

    name = "spring"
    code = 7
    max_extension = 0.0

    def master_torque(self, law, dt, qm, qmd, g, then, err):
        em = tuple(then[0][i] - err.e[i] - qm[i] for i in range(3))
        return MasterCommand(tuple(g[i] + 0.5 * em[i] for i in range(3)), g, em, (True, True, True))

    def slave_torque(self, law, dt, m, qs, qsd, qsdd, start):
        out = law.compute(m.q, m.qd, m.qdd, qs, qsd, qsdd)
        return out.tau, out


def test_a_scheme_added_by_an_entry_point_runs_a_virtual_experiment(tmp_path, monkeypatch):
    dist = tmp_path / "omni_teleop_spring-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: omni-teleop-spring\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[{schemes.GROUP}]\nspring = {__name__}:SpringScheme\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        schemes.load_entry_points()
        assert schemes.scheme_class("spring") is SpringScheme and 7 in schemes.scheme_codes()
        m, s = configs("spring")
        res = run_virtual(short(WALL, 4.0), m, s, delay_ms=50.0)
        tr = res.trace
        assert res.summary["scheme"]["name"] == "spring"
        assert res.summary["wire"]["master_rx_rejected"] == 0 and res.summary["wire"]["slave_rx_rejected"] == 0
        assert res.summary["wire"]["master_rx_accepted"] > 3000 and res.summary["wire"]["slave_rx_accepted"] > 3000
        # the slave followed the master and the master felt the spring in contact
        assert tr[:, COL["contact"]].any()
        assert np.abs(tr[-1, COL["q_m1"]] - tr[-1, COL["q_s1"]]) < 0.02
        k = m.model.build().params.k
        g = np.array([gravity3(k, a, b)[0] for a, b in tr[:, [COL["q_m2"], COL["q_m3"]]]])
        assert np.abs(tr[:, COL["tau_h1"]] - g).max() > 0.01
        # a peer running another scheme refuses it by its wire code
        a, b = Endpoint("master", scheme=SpringScheme.code), Endpoint("slave", scheme=0)
        a.receive_datagram(b.encode_hello(0.0), 0.0)
        b.receive_datagram(a.encode_hello(0.0), 0.0)
        evs = b.receive_datagram(a.encode_state(MasterState(1, 0.0, (0.1, 0.5, 0.4), (0,) * 3, (0,) * 3), 0.0), 0.0)
        assert evs == [Rejected("scheme_mismatch")]
    finally:
        schemes._REGISTRY.pop("spring", None)


def test_this_packages_schemes_are_its_entry_points():
    """pyproject.toml's entry points and the registry's fallback for an uninstalled tree agree."""
    tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from Python 3.11")
    with open(Path(__file__).resolve().parent.parent / "pyproject.toml", "rb") as f:
        eps = tomllib.load(f)["project"]["entry-points"][schemes.GROUP]
    assert eps == schemes.BUILTIN
    assert schemes.scheme_names()[:3] == ("paper", "tdpa", "wave")
    assert [schemes.scheme_class(n).code for n in ("paper", "tdpa", "wave")] == [0, 1, 2]


def test_the_comparison_runs_its_points_through_the_sweeps_runner_with_its_seed():
    """teleop-study --schemes and teleop-sweep give one point the same run: the comparison's
    summary gives exactly the sweep's row (a point with jitter and loss, where the seed
    matters)."""
    from common.experiments import compare, sweep
    short_scenario = "tests/scenarios/contact_short.yaml"
    got = compare._point((short_scenario, "tdpa", 100.0, 3.0, 0.02, "config/master.yaml", "config/slave.yaml"))
    shared = sweep.prepare({"base": short_scenario, "master_config": "config/master.yaml",
                            "slave_config": "config/slave.yaml", "duration_s": None})
    row = sweep.run_point(shared, {"scheme": "tdpa", "delay_ms": 100.0, "jitter_ms": 3.0, "loss": 0.02})
    assert row["error"] == ""
    assert sweep.metrics(got["summary"]) == {k: v for k, v in row.items() if k not in ("error", "wall_s")}
    other = sweep.run_point(shared, {"scheme": "tdpa", "delay_ms": 100.0, "jitter_ms": 3.0, "loss": 0.02, "seed": 7})
    del other["wall_s"], row["wall_s"]
    assert other != row  # the seed reaches the delay lines: a different seed, a different run
