"""teleop-sweep: the same results.csv on every backend, on a real Dask cluster of separate
processes (loopback, then across network namespaces), failures recorded, bad grids refused."""

import csv
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from daemons import ROOT, run_on_a_terminal

pytestmark = pytest.mark.integration
BIN = Path(sys.executable).parent
GRID = """base: config/scenarios/paper.yaml
duration_s: 6
grid:
  scheme: [paper, tdpa]
  delay_ms: [0, 500]
"""


def sweep(*args, env=None, prefix=(), timeout=300):
    return subprocess.run([*prefix, str(BIN / "teleop-sweep"), *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


def results(path: Path) -> list[dict]:
    with open(path / "results.csv") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r.pop("wall_s")
    return rows


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    (tmp / "g.yaml").write_text(GRID)
    r = sweep("--grid", str(tmp / "g.yaml"), "--out", str(tmp / "local"), "--backend", "local", "--workers", "2")
    assert r.returncode == 0, r.stderr
    return tmp, results(tmp / "local")


def test_one_row_per_point_in_grid_order_with_the_figures_of_merit(local_run):
    tmp, rows = local_run
    assert [(r["scheme"], r["delay_ms"]) for r in rows] == [("paper", "0"), ("paper", "500"), ("tdpa", "0"),
                                                             ("tdpa", "500")]
    assert all(r["error"] == "" for r in rows)
    # tdpa: passive as audited from the trace (its own observers may dip by a few uJ: docs/schemes.md)
    assert float(rows[2]["energy_into_devices_j"]) <= 2e-3 and float(rows[3]["energy_into_devices_j"]) <= 2e-3
    assert float(rows[1]["energy_into_devices_j"]) > 2e-3  # paper at 500 ms is not
    assert float(rows[1]["free_error_deg_j1"]) > float(rows[0]["free_error_deg_j1"])  # the delay shows
    assert (tmp / "local" / "report.md").exists() and (tmp / "local" / "heatmap_energy_generated_j.png").exists()


def test_dask_local_cluster_gives_the_same_results(local_run):
    tmp, rows = local_run
    r = sweep("--grid", str(tmp / "g.yaml"), "--out", str(tmp / "dask"), "--backend", "dask", "--workers", "2",
              "--no-figures", "--quiet")
    assert r.returncode == 0, r.stderr
    assert results(tmp / "dask") == rows
    assert not (tmp / "dask" / "heatmap_energy_generated_j.png").exists()


def _free_port(host="127.0.0.1"):
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _cluster(host, port, scheduler_prefix=(), worker_prefixes=((), ()), logs=None):
    """Dask's own commands: ``dask scheduler`` and two ``dask worker`` processes."""
    dask = str(BIN / "dask")
    procs = [subprocess.Popen([*scheduler_prefix, dask, "scheduler", "--host", host, "--port", str(port),
                               "--no-dashboard"], cwd=ROOT, stdout=logs, stderr=subprocess.STDOUT)]
    time.sleep(1.0)
    for prefix in worker_prefixes:
        procs.append(subprocess.Popen([*prefix, dask, "worker", f"tcp://{host}:{port}", "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard"], cwd=ROOT, stdout=logs,
                                      stderr=subprocess.STDOUT))
    return procs


def _wait_workers(address, n, prefix=(), timeout=60):
    code = (f"import sys, time\nfrom distributed import Client\nc = Client('{address}', timeout='30s')\n"
            f"t = time.time()\nwhile len(c.scheduler_info()['workers']) < {n}:\n"
            f"    time.sleep(0.2)\n    assert time.time() - t < {timeout}\nprint(len(c.scheduler_info()['workers']))\n")
    r = subprocess.run([*prefix, sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=timeout + 30)
    assert r.returncode == 0, r.stderr[-2000:]


def _stop(procs):
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()


def test_a_real_cluster_of_dask_processes_on_loopback(local_run, tmp_path):
    tmp, rows = local_run
    port = _free_port()
    with open(tmp_path / "cluster.log", "w") as log:
        procs = _cluster("127.0.0.1", port, logs=log)
        try:
            _wait_workers(f"tcp://127.0.0.1:{port}", 2)
            r = sweep("--grid", str(tmp / "g.yaml"), "--out", str(tmp_path / "out"), "--backend", "dask",
                      "--scheduler", f"tcp://127.0.0.1:{port}", "--quiet")
            assert r.returncode == 0, r.stderr
            assert "dask: 2 workers" in r.stderr
            assert results(tmp_path / "out") == rows
        finally:
            _stop(procs)


def _netns_reason():
    if os.geteuid() != 0:
        return "needs root for network namespaces"
    if shutil.which("ip") is None:
        return "needs iproute2 (ip)"
    probe = f"tsw-probe-{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create a network namespace: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def test_a_dask_cluster_across_network_namespaces(local_run, tmp_path):
    """Scheduler, two workers and the sweep's client each in a namespace of its own, joined
    by a bridge inside a fifth (the host's own network is never touched)."""
    reason = _netns_reason()
    if reason:
        pytest.skip(reason)
    tmp, rows = local_run
    tag = os.getpid() % 10000
    hub = f"tswh{tag}"
    nodes = {"sched": ("10.231.78.1", f"tsws{tag}"), "w1": ("10.231.78.2", f"tsw1{tag}"),
             "w2": ("10.231.78.3", f"tsw2{tag}"), "client": ("10.231.78.4", f"tswc{tag}")}
    cmds = [["ip", "netns", "add", hub], ["ip", "-n", hub, "link", "add", "br0", "type", "bridge"],
            ["ip", "-n", hub, "link", "set", "br0", "up"]]
    for i, (name, (ip, ns)) in enumerate(nodes.items()):
        a, b = f"sw{tag}a{i}", f"sw{tag}b{i}"
        cmds += [["ip", "netns", "add", ns], ["ip", "link", "add", a, "type", "veth", "peer", "name", b],
                 ["ip", "link", "set", a, "netns", ns], ["ip", "link", "set", b, "netns", hub],
                 ["ip", "-n", hub, "link", "set", b, "master", "br0"], ["ip", "-n", hub, "link", "set", b, "up"],
                 ["ip", "-n", ns, "addr", "add", f"{ip}/24", "dev", a], ["ip", "-n", ns, "link", "set", a, "up"],
                 ["ip", "-n", ns, "link", "set", "lo", "up"]]
    inns = {name: ["ip", "netns", "exec", ns] for name, (ip, ns) in nodes.items()}
    procs = []
    try:
        for c in cmds:
            subprocess.run(c, check=True, capture_output=True)
        sched_ip = nodes["sched"][0]
        with open(tmp_path / "cluster.log", "w") as log:
            procs = _cluster(sched_ip, 8786, scheduler_prefix=inns["sched"],
                             worker_prefixes=(inns["w1"], inns["w2"]), logs=log)
            _wait_workers(f"tcp://{sched_ip}:8786", 2, prefix=inns["client"])
            r = sweep("--grid", str(tmp / "g.yaml"), "--out", str(tmp_path / "out"), "--backend", "dask",
                      "--scheduler", f"tcp://{sched_ip}:8786", "--quiet", prefix=inns["client"])
            assert r.returncode == 0, r.stderr + (tmp_path / "cluster.log").read_text()[-2000:]
            assert "dask: 2 workers" in r.stderr
            assert results(tmp_path / "out") == rows
        log_text = (tmp_path / "cluster.log").read_text()
        assert "10.231.78.2" in log_text and "10.231.78.3" in log_text  # the workers, from their namespaces
    finally:
        _stop(procs)
        for ns in [hub] + [ns for _, ns in nodes.values()]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def test_a_point_that_fails_is_recorded_and_the_rest_go_on(tmp_path):
    (tmp_path / "g.yaml").write_text("base: config/scenarios/wall.yaml\nduration_s: 3\ngrid:\n"
                                     "  obstacles.0.stiffness: [2000, -5]\n  scheme: [tdpa]\n")
    r = sweep("--grid", str(tmp_path / "g.yaml"), "--out", str(tmp_path / "out"), "--quiet")
    assert r.returncode == 1, r.stderr  # something failed: said by the exit code, after every file is written
    rows = results(tmp_path / "out")
    assert rows[0]["error"] == "" and rows[0]["peak_env_torque_nm"] != ""
    assert "stiffness" in rows[1]["error"] and "config/scenarios/wall.yaml" in rows[1]["error"]
    assert "Failed: 1." in (tmp_path / "out" / "report.md").read_text()


@pytest.mark.parametrize("text, field", [
    ("grid:\n  delay_ms: [0]\n", "base"),
    ("base: nowhere.yaml\ngrid:\n  delay_ms: [0]\n", "base"),
    ("base: config/scenarios/wall.yaml\ngrid:\n  delay_ms: 0\n", "grid.delay_ms"),
    ("base: config/scenarios/wall.yaml\ngrid:\n  bogus.key: [1]\n", "grid.bogus.key"),
    ("base: config/scenarios/wall.yaml\nduration_s: -1\ngrid:\n  delay_ms: [0]\n", "duration_s"),
    ("base: config/scenarios/wall.yaml\ngird:\n  delay_ms: [0]\n", "gird"),
])
def test_a_bad_grid_is_one_line_naming_the_file_and_field_exit_2(tmp_path, text, field):
    g = tmp_path / "g.yaml"
    g.write_text(text)
    r = sweep("--grid", str(g), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and str(g) in r.stderr and field in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_shipped_grids_are_valid(monkeypatch):
    from common.experiments.sweep import points, read_grid
    monkeypatch.chdir(ROOT)  # a grid names its files from the project's root
    grids = sorted((ROOT / "config" / "sweeps").glob("*.yaml"))
    assert grids
    for g in grids:
        grid = read_grid(str(g.relative_to(ROOT)))
        assert len(points(grid)) >= 2


def test_a_progress_bar_on_a_terminal_and_plain_lines_in_a_pipe(tmp_path):
    (tmp_path / "g.yaml").write_text("base: config/scenarios/paper.yaml\nduration_s: 1\ngrid:\n  delay_ms: [0, 100]\n")
    rc, text = run_on_a_terminal([str(BIN / "teleop-sweep"), "--grid", str(tmp_path / "g.yaml"), "--out",
                                  str(tmp_path / "tty"), "--no-figures"], timeout=120)
    assert rc == 0
    assert "sweep: 100%" in text and "2/2" in text
    r = sweep("--grid", str(tmp_path / "g.yaml"), "--out", str(tmp_path / "pipe"), "--no-figures")
    assert r.returncode == 0 and "%|" not in r.stderr and "[2/2]" in r.stderr
