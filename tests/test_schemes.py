"""The textbook properties of the delay-robust schemes (docs/schemes.md), as property tests:
on the passivity observer and controller alone, on a 1-DOF master-slave pair over a lossy
delayed channel with random operator forces, and on the Omni through the virtual runner
(the real cores, the real wire format)."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from common.core.protocol import Endpoint, Rejected
from common.core.messages import MasterState
from common.core.schemes import PortObserver, limit_wave, wave_alpha
from common.experiments.virtual import run_virtual
from common.model.dynamics import gravity3
from common.settings import load_scenario, load_side_config

WALL = "config/scenarios/wall.yaml"
HOLD = "tests/scenarios/wall_hold.yaml"


# -- the observer and its controller ------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(0, 0.01), st.integers(0, 40), st.booleans()),
                min_size=1, max_size=300))
def test_the_passivity_controller_keeps_the_observer_non_negative_and_only_removes(steps):
    """Random port powers; the peer's input energy arrives late, out of order or never."""
    obs = PortObserver()
    peer_total = 0.0
    in_flight = []  # (arrival step, value)
    for k, (power, dt, lag, lost) in enumerate(steps):
        peer_total += abs(power) * dt * 0.5  # what the peer has put in so far
        if not lost:
            in_flight.append((k + lag, peer_total))
        for item in [x for x in in_flight if x[0] <= k]:
            obs.take_peer((item[1],) * 3)
            in_flight.remove(item)
        beta = obs.scale(0, power, 0.001)
        assert 0.0 <= beta <= 1.0
        obs.account(0, beta * power, 0.001)
        assert obs.w(0) >= 0.0
        assert obs.peer_in[0] <= peer_total  # never more than was really sent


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
    f_prev = 0.0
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
        # master: coupling to the slave's position as received
        fm = scale * (kc * (last_s[0] - xm) - bc * vm)
        bm = om.scale(0, fm * vm, dt) if pc else 1.0
        fm *= bm
        om.account(0, fm * vm, dt)
        # slave: reference velocity through the admittance controller
        v = last_m[1] + (max(-0.5, min(0.5, 2.0 * (last_m[0] - r))) if dc else 0.0)
        bs = os_.scale(0, f_prev * v, dt) if pc else 1.0
        vp = bs * v
        os_.account(0, f_prev * vp, dt)
        r += vp * dt
        fs = kc * (r - xs) + bc * (vp - vs)
        f_prev = fs
        env = -k_wall * (xs - wall) - 0.05 * vs if xs > wall else 0.0
        vm += (force(t, xm, vm) + fm) / j * dt
        xm += vm * dt
        vs += (fs + env) / j * dt
        xs += vs * dt
        m2s[k % (lag + 1)] = None if rng.random() < loss else (xm, vm, om.e_in[0])
        s2m[k % (lag + 1)] = None if rng.random() < loss else (xs, os_.e_in[0])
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


@pytest.mark.parametrize("delay", [0.05, 0.2, 0.5])
def test_one_dof_without_the_controllers_the_observers_go_negative_on_a_stiff_wall(delay):
    wm, ws, _, _ = one_dof(delay, 0.0, push(0.2, 1.0, 0.0), pc=False, seconds=4.0)
    assert min(wm.min(), ws.min()) < -1e-4  # so a sign error in the observer cannot pass


def test_one_dof_drift_grows_with_delay_and_the_compensator_shrinks_it():
    gaps = {d: one_dof(d, 0.0, push(0.2, 1.0, 0.0), dc=False)[3] for d in (0.05, 0.2, 0.5)}
    assert gaps[0.05] < gaps[0.2] < gaps[0.5]
    for d in (0.05, 0.2, 0.5):
        assert one_dof(d, 0.0, push(0.2, 1.0, 0.0), dc=True)[3] < 0.2 * gaps[d]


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
@settings(max_examples=4, deadline=None)
@given(st.sampled_from([50.0, 250.0, 500.0, 1000.0]), st.floats(0, 10), st.floats(0, 0.05), st.integers(0, 99))
def test_omni_tdpa_observers_never_negative_and_controllers_only_remove(delay, jitter, loss, seed):
    m, s = configs("tdpa")
    worst = {"w": math.inf, "beta_lo": 1.0, "beta_hi": 0.0}

    def probe(t, master, slave):
        for core in (master.core, slave.core):
            worst["w"] = min(worst["w"], *(core.observer.w(i) for i in range(3)))
            worst["beta_lo"] = min(worst["beta_lo"], *core.beta)
            worst["beta_hi"] = max(worst["beta_hi"], *core.beta)
    res = run_virtual(short(WALL, 8.0), m, s, delay_ms=delay, jitter_ms=jitter, loss=loss, seed=seed, probe=probe)
    assert worst["w"] >= 0.0, worst
    assert 0.0 <= worst["beta_lo"] and worst["beta_hi"] <= 1.0
    assert res.trace[:, 22].min() >= 0.0 and res.trace[:, 23].min() >= 0.0  # the trace's columns say the same
    assert res.summary["scheme"]["energy_generated_j"] == {"master_port": 0.0, "slave_port": 0.0}


@pytest.mark.slow
@pytest.mark.parametrize("delay", [50.0, 500.0])
def test_omni_without_the_controllers_the_observers_go_negative_on_the_wall(delay):
    m, s = configs("tdpa", passivity_control=False)
    res = run_virtual(load_scenario(WALL), m, s, delay_ms=delay)
    assert min(res.trace[:, 22].min(), res.trace[:, 23].min()) < -1e-4


@pytest.mark.slow
def test_omni_drift_grows_with_delay_and_the_compensator_shrinks_it_without_breaking_passivity():
    gap = {}
    for delay in (100.0, 500.0):
        for dc in (False, True):
            res = run_virtual(load_scenario(WALL), *configs("tdpa", drift_compensation=dc), delay_ms=delay)
            gap[(delay, dc)] = max(res.summary["scheme"]["drift_after_contact_rad"])
            assert min(res.trace[:, 22].min(), res.trace[:, 23].min()) >= 0.0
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
        if c._r is not None and c._tau is not None and t > 6.0 and slave.device.contact_mask:
            qs = c.last[0]
            g = gravity3(c.model.params.k, qs[1], qs[2])
            rows.append((t, c.latest.q[0] - c._r[0], c._tau[0] - g[0]))
    run_virtual(load_scenario(HOLD), m, s, delay_ms=delay, probe=probe)
    a = np.array(rows)
    gap, force = a[:, 1].mean(), a[:, 2].mean()
    b = m.scheme.wave.impedance[0]
    assert len(a) > 3000 and force > 0.005
    assert 0.8 < gap / (force * (delay / 1000.0) / b) < 1.25
