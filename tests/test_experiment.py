"""Deterministic virtual-time runs of the shipped scenarios, checked against the paper's claims."""

import dataclasses
import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest

from common.experiments.trace import COL, joint_cols, write_trace
from common.experiments.virtual import run_virtual
from common.experiments.metrics import intervals
from common.settings import load_scenario, load_side_config

pytestmark = pytest.mark.slow

MASTER = load_side_config("config/master.yaml", "master")
SLAVE = load_side_config("config/slave.yaml", "slave")
PAPER_BOUND_DEG = (2.0, 6.0, 6.0)  # the tracking the paper reports in free motion


@pytest.fixture(scope="module")
def runs():
    out = {}
    # "paper": the scripted operator (the paper's reproduction, contact times set by the
    # script); "reactive": paper.yaml as shipped, whose operator reacts to what it feels
    for name, path in (("free", "free"), ("paper", "paper_scripted"), ("reactive", "paper")):
        sc = load_scenario(f"config/scenarios/{path}.yaml")
        for delay in (0.0, 500.0):
            out[(name, delay)] = run_virtual(sc, MASTER, SLAVE, delay_ms=delay)
    return out


def test_a_reactive_operator_who_feels_the_contact_later_leaves_it_later(runs):
    c0 = runs[("reactive", 0.0)].summary["contacts"]
    c5 = runs[("reactive", 500.0)].summary["contacts"]
    first0, first5 = c0[0], c5[0]  # the side sponge, met first in both runs
    d0, d5 = first0["end_s"] - first0["start_s"], first5["end_s"] - first5["start_s"]
    assert d5 >= d0 + 0.3, (d0, d5)
    # and the scripted operator does not: its contact lasts what the script says at both delays
    s0, s5 = (runs[("paper", d)].summary["contacts"][0] for d in (0.0, 500.0))
    assert abs((s5["end_s"] - s5["start_s"]) - (s0["end_s"] - s0["start_s"])) < 0.2


@pytest.mark.parametrize("delay", [0.0, 500.0])
def test_free_motion_gives_exactly_zero_feedback_and_paper_level_errors(runs, delay):
    res = runs[("free", delay)]
    tr = res.trace
    t = tr[:, COL["t"]]
    after = t >= 1.0
    for j in range(3):
        tau_h = tr[after, COL[f"tau_h{j + 1}"]]
        assert np.all(tau_h == 0.0)
        e = np.degrees(np.abs(tr[after, COL[f"e_m{j + 1}"]]))
        assert e.max() < PAPER_BOUND_DEG[j]
    # the slave really moves: all three joints travel tens of degrees
    for j in range(3):
        assert np.ptp(np.degrees(tr[:, COL[f"q_s{j + 1}"]])) > 20.0
    assert not tr[:, COL["contact"]].any()
    assert res.summary["faults"] == []


def joint_contacts(tr, bit):
    t = tr[:, COL["t"]]
    mask = (tr[:, COL["contact_mask"]].astype(int) & (1 << bit)) != 0
    return intervals(mask, t, merge_gap_s=0.25)


def feedback_intervals(tr, j):
    t = tr[:, COL["t"]]
    return intervals(tr[:, COL[f"tau_h{j + 1}"]] != 0.0, t, merge_gap_s=0.25)


@pytest.mark.parametrize("delay", [0.0, 500.0])
def test_paper_feedback_on_each_joint_during_its_contacts_and_zero_elsewhere(runs, delay):
    tr = runs[("paper", delay)].trace
    t = tr[:, COL["t"]]
    back = delay / 1000.0
    for j in range(3):  # obstacle j of paper.yaml is the one that blocks joint j+1
        contacts = joint_contacts(tr, j)
        assert contacts, f"joint {j + 1} never touches its obstacle"
        allowed = np.zeros(len(t), bool)
        for a, b in contacts:
            allowed |= (t >= a) & (t <= b + back + 0.3)
            window = (t >= a) & (t <= b + back + 0.3)
            if b - a > 0.5:
                assert np.any(tr[window, COL[f"tau_h{j + 1}"]] != 0.0), f"joint {j + 1}: no feedback in {a:.2f}-{b:.2f}"
        outside = tr[~allowed, COL[f"tau_h{j + 1}"]]
        assert np.all(outside == 0.0), f"joint {j + 1}: feedback away from its contacts"


def test_paper_contact_times_are_those_of_section_5(runs):
    tr = runs[("paper", 0.0)].trace
    expect = {0: [(9, 12), (18, 30)], 1: [(14, 15), (17, 18), (27, 30)], 2: [(25, 30)]}
    for j, spans in expect.items():
        fb = feedback_intervals(tr, j)
        assert len(fb) == len(spans), (j, fb)
        for (a, b), (ea, eb) in zip(fb, spans):
            assert abs(a - ea) < 1.5 and abs(b - eb) < 1.5, (j, fb)


def test_delay_postpones_feedback_by_the_return_delay_and_leaves_t_e_alone(runs):
    t0, t5 = runs[("paper", 0.0)].trace, runs[("paper", 500.0)].trace
    for j in range(3):
        c0, c5 = joint_contacts(t0, j), joint_contacts(t5, j)
        f0, f5 = feedback_intervals(t0, j), feedback_intervals(t5, j)
        assert len(f0) == len(f5)
        for (ca0, _), (ca5, _), (fa0, fb0), (fa5, fb5) in zip(c0, c5, f0, f5):
            lag0, lag5 = fa0 - ca0, fa5 - ca5  # contact at the slave -> feedback at the master
            assert lag5 - lag0 == pytest.approx(0.5, abs=0.1)
        s0 = runs[("paper", 0.0)].summary["joints"][f"joint{j + 1}"]["episodes"]
        s5 = runs[("paper", 500.0)].summary["joints"][f"joint{j + 1}"]["episodes"]
        assert len(s0) == len(s5) > 0
        for e0, e5 in zip(s0, s5):
            ratio = e5["t_e_s"] / e0["t_e_s"]
            assert 1 / 1.5 <= ratio <= 1.5


def test_torques_stay_within_device_limits_and_finite(runs):
    for res in runs.values():
        tr = res.trace
        assert np.all(np.isfinite(tr))
        for name in ("tau_s1", "tau_s2", "tau_s3", "tau_h1", "tau_h2", "tau_h3"):
            assert np.abs(tr[:, COL[name]]).max() <= 0.35 + 1e-12


def test_same_inputs_give_the_same_trace_byte_for_byte(tmp_path):
    sc = dataclasses.replace(load_scenario("config/scenarios/paper.yaml"), duration_s=3.0)
    digests = []
    for i in range(2):
        res = run_virtual(sc, MASTER, SLAVE, delay_ms=500.0)
        p = tmp_path / f"trace{i}.csv"
        write_trace(p, res.trace)
        digests.append(hashlib.sha256(p.read_bytes()).hexdigest())
    assert digests[0] == digests[1]


def test_cli_writes_trace_and_summary(tmp_path):
    sc = tmp_path / "short.yaml"
    sc.write_text(open("config/scenarios/free.yaml").read().replace("duration_s: 40", "duration_s: 2"))
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "common.experiments.cli", "--scenario", str(sc), "--delay-ms", "500",
                        "--mode", "virtual", "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    for col in ("t", "q_m1", "q_m2", "q_m3", "q_s1", "q_s2", "q_s3", "e_m1", "e_m2", "e_m3",
                "tau_s1", "tau_s2", "tau_s3", "tau_h1", "tau_h2", "tau_h3", "contact"):
        assert col in header
    rows = (out / "trace.csv").read_text().splitlines()[1:]
    assert len(rows) == 3200
    s = json.loads((out / "summary.json").read_text())
    assert s["delay_ms_each_way"] == 500.0
    for j in (1, 2, 3):
        assert {"free", "contact", "episodes"} <= set(s["joints"][f"joint{j}"])


def test_the_summary_is_the_same_whether_time_is_searched_or_masked(runs):
    """The metrics' windows (contacts, threshold episodes) are slices found by binary search
    where the time column is in order, and masks where it is not: both give the same summary
    of the same run, and the episodes of one error the same list."""
    from common.experiments import metrics
    tr = runs[("paper", 500.0)].trace
    t, e = tr[:, COL["t"]], tr[:, COL["e_m1"]]
    for eps in (np.radians(1.0), np.radians(3.0)):
        assert metrics.threshold_episodes(t, e, eps, 0.25, True) == metrics.threshold_episodes(t, e, eps, 0.25, False)
    args = (tr[:, COL["t"]], tr[:, joint_cols("e_m")], tr[:, joint_cols("tau_h")], tr[:, COL["contact"]], MASTER.thresholds.eps,
            0.0, 1.0)
    searched = metrics.summarize(*args)
    real = metrics._in_order
    try:
        metrics._in_order = lambda t: False
        masked = metrics.summarize(*args)
    finally:
        metrics._in_order = real
    assert searched == masked and searched["contacts"] and any(j["episodes"] for j in searched["joints"].values())
    assert not metrics._in_order(t[::-1])
