"""Busy ports and output paths, as a user meets them: a port really taken by a socket this test holds.  A
daemon refuses to start with one line naming the port, exit 2, before any work (no trace
file made); a realtime teleop-experiment says which port, at once."""

import os
import socket
import subprocess
import sys
import time

import pytest

from daemons import ROOT, free_udp_port

pytestmark = pytest.mark.integration
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


def run(*args: str, timeout: float = 60) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=ENV, capture_output=True, text=True,
                       timeout=timeout)
    return r, time.monotonic() - t0


@pytest.mark.parametrize("role", ["master", "slave"])
def test_a_daemon_given_a_foxglove_port_in_use_exits_2_naming_it(tmp_path, role):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        r, _ = run(role, "--foxglove-port", str(port), "--duration", "5", "--record", str(tmp_path / "t.csv"),
                   "--summary-json", str(tmp_path / "s.json"),
                   "--listen", f"127.0.0.1:{free_udp_port()}", "--peer", f"127.0.0.1:{free_udp_port()}")
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(port) in lines[0] and "in use" in lines[0], r.stderr
    assert not (tmp_path / "t.csv").exists() and not (tmp_path / "s.json").exists()  # no work done


def test_a_daemon_given_a_udp_port_in_use_exits_2_before_recording(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 0))
        port = held.getsockname()[1]
        r, _ = run("master", "--duration", "5", "--record", str(tmp_path / "t.mcap"),
                   "--listen", f"127.0.0.1:{port}", "--peer", f"127.0.0.1:{free_udp_port()}")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"127.0.0.1:{port}" in r.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "t.mcap").exists()


@pytest.mark.parametrize("which", [0, 1])
def test_realtime_experiment_with_a_udp_port_in_use_fails_at_once_naming_it(tmp_path, which):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("127.0.0.1", 0))
        ports = [free_udp_port(), free_udp_port()]
        ports[which] = held.getsockname()[1]
        r, took = run("common.experiments.cli", "--mode", "realtime", "--scenario", "config/scenarios/paper.yaml",
                      "--out", str(tmp_path / "run"), "--ports", f"{ports[0]},{ports[1]}", "--no-figures")
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert str(ports[which]) in last and "in use" in last, r.stderr
    assert took < 10


@pytest.mark.parametrize("mode", ["virtual", "realtime"])
def test_an_experiment_whose_record_path_cannot_be_written_fails_before_running(tmp_path, mode):
    rec = tmp_path / "no" / "such" / "dir" / "run.mcap"
    r, _ = run("common.experiments.cli", "--mode", mode, "--scenario", "config/scenarios/paper.yaml",
               "--out", str(tmp_path / "run"), "--record", str(rec), "--ports", f"{free_udp_port()},{free_udp_port()}")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "--record" in r.stderr and "does not exist" in r.stderr
    assert not (tmp_path / "run" / "summary.json").exists() and not (tmp_path / "run" / "master.csv").exists()
