"""The MCAP time line, read back from the files the real commands write: every message of a
daemon's recording (the static topics too: robot_description, /tf_static, /scene) lies within
the data's time span, and a merged realtime file has one /tf that never goes back in time."""

import os
import subprocess
import sys
from collections import defaultdict

import pytest
from mcap.reader import make_reader

from daemons import ROOT, free_udp_port

pytestmark = pytest.mark.integration
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def log_times(path) -> dict[str, list[int]]:
    out = defaultdict(list)
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out[channel.topic].append(message.log_time)
    return out


@pytest.mark.parametrize("role", ["master", "slave"])
def test_every_topic_of_a_daemons_mcap_lies_within_its_data(tmp_path, role):
    rec = tmp_path / f"{role}.mcap"
    r = subprocess.run([sys.executable, "-m", role, "--duration", "1.5", "--record", str(rec),
                        "--scenario", "config/scenarios/wall.yaml",
                        "--listen", f"127.0.0.1:{free_udp_port()}", "--peer", f"127.0.0.1:{free_udp_port()}"],
                       cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    times = log_times(rec)
    data = times[f"/{role}/joint_states"]
    assert len(data) > 1000
    lo, hi = min(data), max(data)
    assert lo > 10**9  # CLOCK_MONOTONIC: the machine's uptime, not 0
    expected = {f"/{role}/robot_description", "/tf_static", "/tf", f"/{role}/status"} | (
        {"/scene"} if role == "slave" else set())
    assert expected <= set(times)
    for topic, ts in times.items():
        assert lo <= min(ts) and max(ts) <= hi, topic


def test_a_merged_realtime_mcap_has_one_monotonic_tf(tmp_path):
    text = (ROOT / "config/scenarios/paper.yaml").read_text()
    scenario = tmp_path / "short.yaml"
    scenario.write_text(text.replace("duration_s: 45", "duration_s: 2"))
    rec = tmp_path / "run.mcap"
    r = subprocess.run([sys.executable, "-m", "common.experiments.cli", "--mode", "realtime", "--scenario",
                        str(scenario), "--out", str(tmp_path / "run"), "--no-figures", "--record", str(rec),
                        "--ports", f"{free_udp_port()},{free_udp_port()}"],
                       cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with open(rec, "rb") as f:  # in the order the file holds them
        tf = [m.log_time for _, ch, m in make_reader(f).iter_messages(log_time_order=False) if ch.topic == "/tf"]
    assert len(tf) > 100
    assert all(b >= a for a, b in zip(tf, tf[1:]))
    times = log_times(rec)
    lo = min(min(times["/master/joint_states"]), min(times["/slave/joint_states"]))
    hi = max(max(times["/master/joint_states"]), max(times["/slave/joint_states"]))
    for topic, ts in times.items():
        assert lo <= min(ts) and max(ts) <= hi, topic
