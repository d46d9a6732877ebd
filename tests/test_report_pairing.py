"""The study report pairs the two runs' events by time, not by their order, and a figure
shades the contacts of its own joint's obstacles only."""

import json

import numpy as np
import pytest

from common.experiments.plot import contact_intervals, obstacle_joints
from common.experiments.study import build_report, pair_by_time


def ep(start, t_e=0.5):
    return {"start_s": start, "end_s": start + t_e, "t_e_s": t_e, "peak_error_deg": 5.0}


def test_an_episode_missing_in_one_run_leaves_the_others_paired_with_their_own():
    # at 500 ms each way the delayed run's episodes come about a second later; its second
    # episode of the first run has no partner (index pairing compared 2 with 3: "10 s later")
    first = [ep(2.0), ep(8.0), ep(14.0)]
    second = [ep(3.1), ep(15.2), ep(25.0)]
    pairs = pair_by_time(first, second, shift=1.0, window=1.5)
    assert [(a and a["start_s"], b and b["start_s"]) for a, b in pairs] == [
        (2.0, 3.1), (8.0, None), (14.0, 15.2), (None, 25.0)]
    # every event appears once, in time order
    assert sorted(e["start_s"] for p in pairs for e in p if e) == [2.0, 3.1, 8.0, 14.0, 15.2, 25.0]


def test_pairs_never_cross_and_take_the_nearest_in_time():
    first = [ep(1.0), ep(1.4)]
    second = [ep(2.05), ep(2.5)]
    pairs = pair_by_time(first, second, shift=1.0, window=1.0)
    assert [(a["start_s"], b["start_s"]) for a, b in pairs] == [(1.0, 2.05), (1.4, 2.5)]


def _summary(episodes2, contacts):
    j = {"threshold_deg": 7.0, "free": {"rms_deg": 1.0, "max_abs_deg": 2.0}, "contact": {"rms_deg": None, "max_abs_deg": None},
         "tau_h_free_nonzero_ticks": 0, "tau_h_max_abs_nm": 0.1}
    return {"joints": {"joint1": {**j, "episodes": []}, "joint2": {**j, "episodes": episodes2},
                       "joint3": {**j, "episodes": []}}, "contacts": contacts}


def test_the_report_states_onsets_from_paired_episodes_only(tmp_path):
    a, b = tmp_path / "delay_0ms", tmp_path / "delay_500ms"
    a.mkdir(), b.mkdir()
    c0 = [{"start_s": 1.8, "end_s": 3.3}, {"start_s": 12.0, "end_s": 13.0}]
    c5 = [{"start_s": 2.3, "end_s": 4.1}, {"start_s": 12.5, "end_s": 13.6}]
    (a / "summary.json").write_text(json.dumps(_summary([ep(2.0), ep(12.2)], c0)))
    (b / "summary.json").write_text(json.dumps(_summary([ep(3.0), ep(7.0), ep(13.1)], c5)))
    report = build_report({0.0: a, 500.0: b}, "config/scenarios/wall.yaml", "virtual")
    assert "starts 0.90–1.00 s later" in report  # not 5 s, which index pairing gave (7.0 against 12.2)
    assert "1 without a partner in time" in report
    assert "Plants: device profile `simulated`" in report
    assert "paper, free max" in report


def test_a_joints_figure_shades_only_the_contacts_of_the_obstacles_that_push_it():
    n = 4000
    t = np.arange(n) / 1600.0
    mask = np.zeros(n)
    env = np.zeros((n, 3))
    mask[500:1500] = 1                       # obstacle 0: pushes joint 1 (a little on joint 3)
    env[500:1500, 0] = np.linspace(0, 0.2, 1000)
    env[500:1500, 2] = np.linspace(0, 0.02, 1000)
    mask[1200:2500] += 4                     # obstacle 2 meanwhile: a joint wall on joint 3
    env[1200:2500, 2] += np.linspace(0, 0.3, 1300)
    tr = {"t": t, "contact": (mask > 0).astype(float), "contact_mask": mask,
          **{f"tau_env{j + 1}": env[:, j] for j in range(3)}}
    assert obstacle_joints(tr) == {0: 0b001, 2: 0b100}
    shade = contact_intervals(tr)
    assert shade[1] == [pytest.approx((t[500], t[1500]), abs=1e-9)]
    assert shade[2] == []
    assert shade[3] == [pytest.approx((t[1200], t[2500]), abs=1e-9)]
