"""Every flag and configuration key the docs name (README.md, docs/config.md) and every flag
of every console script, run for real through the installed console scripts.

The runs below are the record: ``test_every_documented_flag_and_key_is_run`` fails when a
flag or key is documented (or added to a parser) without a run that uses it.  It reads the
runs from this module's source (each ``run``/``popen`` call, the flags of its argument list
and of the lists it unpacks), so it holds alone, whatever ran before it.  A flag that
is only parsed proves nothing: the status-file crash went out because no run used
``--status-file``.
"""

import json
import os
import re
import secrets
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

import fakehd
from daemons import ROOT, free_udp_port, read_csv

pytestmark = pytest.mark.integration

BIN = Path(sys.executable).parent
SHORT = "tests/scenarios/contact_short.yaml"


def free_tcp_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def script(name: str) -> list[str]:
    exe = BIN / name
    assert exe.exists(), f"console script {name} is not installed in {BIN}"
    return [str(exe)]


def run(name: str, args: list[str], timeout: float = 120, env=None, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(script(name) + args, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env=env, **kw)


def popen(name: str, args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(script(name) + args, cwd=ROOT, stdout=open(log, "w"), stderr=subprocess.STDOUT)


def _flatten(d, prefix=""):
    out = set()
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.add(key)
        if isinstance(v, dict):
            out |= _flatten(v, key + ".")
    return out


def side_config(role: str, tmp: Path, key_file: Path) -> dict:
    """A config that sets every key of docs/config.md for ``role``, each to a working value."""
    cfg = {
        "rate_hz": 1600,
        "control": {"kp": [400, 400, 400], "kd": [40, 40, 40], "hold_damping": [0.01, 0.01, 0.005],
                    "scheme": "paper",
                    "tdpa": {"passivity_control": True, "drift_compensation": True, "drift_gain": 2.0,
                             "drift_max_speed": 0.5},
                    "wave": {"impedance": [0.1, 0.1, 0.05], "filter_hz": 15, "drift_correction": True,
                             "drift_gain": 2.0}},
        "estimator": {"bandwidth_hz": 20},
        "model": {"constants": "public_copy" if role == "slave" else "paper", "coriolis": "christoffel"},
        "device": {"backend": "simulated",
                   "simulated": {"substeps": 2, "encoder_quantum": 4e-4, "torque_limit": [0.35, 0.35, 0.35],
                                 "restitution": 0.0 if role == "master" else 0.2},
                   "openhaptics": {"library": "/nonexistent/libHD.so", "device_name": "Default Device",
                                   "torque_limit": [0.3, 0.3, 0.3],
                                   "joint_map": {"sign": [1, 1, 1], "offset_deg": [0, 0, 0], "elbow": "absolute"},
                                   "watchdog_ms": 20, "ramp_ms": 20, "recover_ms": 100,
                                   "calibration_timeout_s": 5, "servo_rt_priority": 60, "clutch_button": 1}},
        "network": {"listen": "127.0.0.1:1", "peer": "127.0.0.1:2", "delay_ms": 5, "jitter_ms": 0, "loss": 0,
                    "burst_enter": 0.0, "burst_exit": 1.0, "duplicate": 0, "reorder": False,
                    "outages": [[1.5, 0.01]], "seed": 1, "link_timeout_ms": 150, "max_age_ms": 0,
                    "hello_interval_ms": 50, "key_file": str(key_file), "insecure": False,
                    "timer": "sleep" if role == "master" else "timerfd", "pm_qos": role == "slave",
                    "rt_priority": 0, "tick_phase": 0.0 if role == "master" else 0.5, "cpu": None},
    }
    if role == "master":
        cfg["control"]["threshold_deg"] = [3, 7, 7]
        cfg["control"]["gravity_compensation"] = "always"
        cfg["control"]["feedback_gain"] = 0.9
        cfg["control"]["clutch"] = {"reengage_s": 0.4, "schedule": [[0.5, 0.2]]}
        cfg["device"]["browser"] = {"http": "127.0.0.1:18799", "stiffness": 180.0, "damping": 4.0, "reach_m": 0.03,
                                    "max_speed": 0.4, "jump_m": 0.2}
    return cfg


SCENARIO = {
    "name": "every_key", "duration_s": 2.0, "delay_ms": 20, "startup_s": 0.5,
    "operator": {"waypoints_deg": [[0.0, 0, 30, 20], [1.0, 10, 32, 22], [2.0, 0, 30, 20]],
                 "sines": [{"joint": 3, "amplitude_deg": 2, "period_s": 1.0, "phase_deg": 10, "start_s": 0.2}],
                 "hand": {"stiffness": [4, 4, 4], "damping": [0.06, 0.06, 0.04], "gravity_support": 1.0, "mass": 0.55},
                 "model": "reactive",
                 "reactive": {"reaction_s": 0.15, "hold_level": 0.02, "withdraw_level": 0.03, "hold_s": 0.5,
                              "adapt_s": 0.4}},
    "obstacles": [{"type": "joint_wall", "joint": 1, "side": "upper", "position_deg": 6, "stiffness": 4.0,
                   "damping": 0.02},
                  {"type": "sponge", "point": [0.0, 0.2, 0.0], "normal": [0, -1, 0], "stiffness": 120,
                   "damping": 2, "friction": 1}],
    "device": {"profile": "identified"},
    "model_error": {"k_scale": [1.02] * 10, "viscous": [2e-4] * 3, "coulomb": [3e-3] * 3},
    "slave_start_deg": [0, 30, 20],
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    key = tmp / "teleop.key"
    key.write_text(secrets.token_hex(32) + "\n")
    key.chmod(0o600)
    paths = {"key": key}
    for role in ("master", "slave"):
        p = tmp / f"{role}.yaml"
        p.write_text(yaml.safe_dump(side_config(role, tmp, key)))
        paths[role] = p
    sc = tmp / "every_key.yaml"
    sc.write_text(yaml.safe_dump(SCENARIO))
    paths["scenario"] = sc
    return tmp, paths


def test_the_daemons_run_with_every_flag_and_every_key(files):
    tmp, f = files
    mport, sport = free_udp_port(), free_udp_port()
    common = ["--scenario", str(f["scenario"]), "--rate-hz", "1600", "--duration", "2.5", "--log-level", "INFO",
              "--scheme", "tdpa"]
    s = popen("teleop-slave", ["--config", str(f["slave"]), "--listen", f"127.0.0.1:{sport}",
                               "--peer", f"127.0.0.1:{mport}", "--record", str(tmp / "slave.csv"),
                               "--summary-json", str(tmp / "slave.json"), "--status-file", str(tmp / "slave.status"),
                               "--foxglove-port", str(free_tcp_port()), *common], tmp / "slave.log")
    m = popen("teleop-master", ["--config", str(f["master"]), "--listen", f"127.0.0.1:{mport}",
                                "--peer", f"127.0.0.1:{sport}", "--record", str(tmp / "master.csv"),
                                "--summary-json", str(tmp / "master.json"), "--status-file", str(tmp / "master.status"),
                                "--delay-ms", "10", "--jitter-ms", "2", "--loss", "0.01", "--seed", "7",
                                "--duplicate", "0.01", "--reorder", "--burst-loss", "0.001:0.5",
                                "--outage", "1.0:0.01", "--link-timeout-ms", "100", "--max-age-ms", "200",
                                "--key-file", str(f["key"]), "--cpu", str(min(os.sched_getaffinity(0))),
                                "--rt-priority", "0", "--insecure", *common], tmp / "master.log")
    # while they run, the healthcheck that compose uses (python -m common.runtime.health) says
    # healthy: its main called here, so that each look takes a millisecond, not an interpreter's
    # start (two of those a look could outlast a loaded machine's short run)
    import contextlib
    import io

    from common.runtime import health
    healthy = {}
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and len(healthy) < 2 and m.poll() is None:
        for role in ("master", "slave"):
            said = io.StringIO()
            with contextlib.redirect_stdout(said):
                code = health.main([str(tmp / f"{role}.status")])
            if code == 0:
                healthy[role] = said.getvalue()
        time.sleep(0.05)
    assert m.wait(30) == 0 and s.wait(30) == 0, (tmp / "master.log").read_text()[-2000:]
    assert set(healthy) == {"master", "slave"}
    for role in ("master", "slave"):
        status = json.loads((tmp / f"{role}.status").read_text())
        assert status["state"] == "stopped" and status["exit_reason"] == "duration" and status["role"] == role
        assert "Traceback" not in (tmp / f"{role}.log").read_text()
    ms, ss = (json.loads((tmp / f"{r}.json").read_text()) for r in ("master", "slave"))
    inj = ms["injected"]
    assert (inj["delay_ms"], inj["jitter_ms"], inj["loss"], inj["seed"], inj["duplicate"], inj["reorder"]) == \
        (10.0, 2.0, 0.01, 7, 0.01, True)
    assert inj["burst"] == [0.001, 0.5] and inj["outages"] == [[1.0, 0.01]]
    assert ms["link_timeout_ms"] == 100 and ms["max_age_ms"] == 200 and ms["rt_priority"] == 0
    assert ms["authenticated"] and ss["authenticated"] and ms["rate_hz"] == 1600
    assert ms["listen"] == f"127.0.0.1:{mport}" and ss["peer"] == f"127.0.0.1:{mport}"
    # the slave's file values where no flag overrides them
    assert ss["injected"]["delay_ms"] == 5 and ss["injected"]["outages"] == [[1.5, 0.01]]
    assert ss["link_timeout_ms"] == 150 and ss["max_age_ms"] is None and ss["cpu_latency_qos"] in (True, False)
    assert ms["cpu_latency_qos"] is False  # pm_qos: false
    assert "pinned to CPU" in (tmp / "master.log").read_text()
    header, rows = read_csv(tmp / "slave.csv")
    assert len(rows) > 1000 and any(r[header.index("link_ok")] == 1.0 for r in rows)
    assert ss["rx_accepted"] > 500 and ms["rx_accepted"] > 500


def test_the_browser_master_flags(files, tmp_path):
    """--backend, --http, --http-insecure, --feedback-gain as a user runs them (the page
    itself in a real browser: tests/test_browser.py)."""
    tmp, f = files
    mport, sport, hport = free_udp_port(), free_udp_port(), free_tcp_port()
    pair = ["--listen", f"127.0.0.1:{mport}", "--peer", f"127.0.0.1:{sport}", "--rt-priority", "0"]
    r = run("teleop-master", ["--http", f"0.0.0.0:{hport}", *pair, "--duration", "1"], timeout=60)
    assert r.returncode == 2 and "--http-insecure" in r.stderr.splitlines()[-1], r.stderr
    r = run("teleop-master", ["--feedback-gain", "1.5", *pair, "--duration", "1"], timeout=60)
    assert r.returncode == 2 and "--feedback-gain" in r.stderr.splitlines()[-1], r.stderr
    s = popen("teleop-slave", ["--listen", f"127.0.0.1:{sport}", "--peer", f"127.0.0.1:{mport}", "--duration", "4",
                               "--rt-priority", "0"], tmp_path / "slave.log")
    r = run("teleop-master", ["--backend", "browser", "--http", f"0.0.0.0:{hport}", "--http-insecure",
                              "--feedback-gain", "0.5", *pair, "--duration", "2.5",
                              "--summary-json", str(tmp_path / "m.json"), "--status-file", str(tmp_path / "m.status"),
                              "--record", str(tmp_path / "m.csv")], timeout=60)
    assert r.returncode == 0, r.stderr
    assert s.wait(30) == 0
    assert f"browser page at http://0.0.0.0:{hport}/" in r.stderr
    summary = json.loads((tmp_path / "m.json").read_text())
    assert summary["device"] == "browser" and summary["browser"]["pages"] == 0
    status = json.loads((tmp_path / "m.status").read_text())
    assert status["feedback_gain_set"] == 0.5 and status["clutch"] is False
    header, rows = read_csv(tmp_path / "m.csv")
    assert header[-6:] == ["clutch", "feedback_gain", "clutch_offset1", "clutch_offset2", "clutch_offset3", "link_ok"]
    assert rows[-1][header.index("feedback_gain")] == 0.5


def test_the_experiment_study_and_plot_commands_with_every_flag(files, tmp_path):
    tmp, f = files
    for m in ("master", "slave"):  # the experiment's configs without the daemons' key and addresses
        cfg = side_config(m, tmp, f["key"])
        cfg["network"] = {k: v for k, v in cfg["network"].items() if k not in ("key_file", "listen", "peer")}
        (tmp_path / f"{m}.yaml").write_text(yaml.safe_dump(cfg))
    cfgs = ["--master-config", str(tmp_path / "master.yaml"), "--slave-config", str(tmp_path / "slave.yaml")]
    r = run("teleop-experiment", ["--scenario", str(f["scenario"]), "--delay-ms", "100", "--mode", "virtual",
                                  "--out", str(tmp_path / "v"), "--quiet", "--no-figures", "--scheme", "wave",
                                  "--record", str(tmp_path / "v.mcap"), *cfgs])
    assert r.returncode == 0, r.stderr
    sv = json.loads((tmp_path / "v" / "summary.json").read_text())
    assert sv["delay_ms_each_way"] == 100 and not (tmp_path / "v" / "joint1.png").exists()
    assert sv["scheme"]["name"] == "wave" and "energy_generated_j" in sv["scheme"]
    header = (tmp_path / "v" / "trace.csv").read_text().splitlines()[0].split(",")
    assert header[-13:-8] == ["energy_m", "energy_s", "tau_env1", "tau_env2", "tau_env3"]
    assert header[-8:] == ["tau_op1", "tau_op2", "tau_op3", "felt_op1", "felt_op2", "felt_op3", "op_state", "op_clock"]
    assert (tmp_path / "v.mcap").stat().st_size > 10000
    ports = f"{free_udp_port()},{free_udp_port()}"
    # realtime on the 2 s scenario of every key (contact_short's 5 s of real time proved no more)
    r = run("teleop-experiment", ["--scenario", str(f["scenario"]), "--mode", "realtime", "--ports", ports,
                                  "--out", str(tmp_path / "rt"), "--record", str(tmp_path / "rt.mcap"),
                                  "--foxglove-port", str(free_tcp_port()), *cfgs],
            timeout=90)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "rt.mcap").stat().st_size > 10000  # both daemons' traces, merged into one MCAP
    assert all((tmp_path / "rt" / f"joint{j}.png").exists() for j in (1, 2, 3))
    shutil.rmtree(tmp_path / "v", ignore_errors=True)
    for j in (1, 2, 3):
        (tmp_path / "rt" / f"joint{j}.png").unlink()
    r = run("teleop-plot", [str(tmp_path / "rt")])
    assert r.returncode == 0 and all((tmp_path / "rt" / f"joint{j}.png").exists() for j in (1, 2, 3))
    r = run("teleop-study", ["--scenario", str(f["scenario"]), "--mode", "virtual", "--out", str(tmp_path / "st"),
                             "--delays", "0,100", "--compare-gravity", "--scheme", "paper", *cfgs])
    assert r.returncode == 0, r.stderr
    assert "t_e per episode" in (tmp_path / "st" / "report.md").read_text()
    r = run("teleop-study", ["--schemes", "paper,tdpa,wave", "--scenarios", f"{f['scenario']},{SHORT}",
                             "--delays", "0,100", "--jitter-ms", "2", "--loss", "0.01", "--workers", "2",
                             "--out", str(tmp_path / "cmp"), *cfgs])
    assert r.returncode == 0, r.stderr
    cmp = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert len(cmp) == 12 and {c["scheme"] for c in cmp} == {"paper", "tdpa", "wave"}
    assert all(c["jitter_ms"] == (2.0 if c["delay_ms"] else 0.0) and c["loss"] == 0.01 for c in cmp)
    text = (tmp_path / "cmp" / "compare.md").read_text()
    assert "`tdpa`: the controllers and the channel put at most" in text
    assert all((tmp_path / "cmp" / f"{n}_vs_delay.png").exists() for n in ("every_key", "contact_short"))


def test_the_doctor_with_every_flag(files, tmp_path):
    """teleop-doctor against the fake libHD: ready, needs the inkwell, no library, no such
    device, a bad config; the slave config of this module sets every openhaptics key."""
    lib = fakehd.build()
    if lib is None:
        pytest.skip("needs a C compiler (gcc) to build the fake libHD")
    tmp, f = files
    env = dict(os.environ, FAKEHD_REPORT=str(tmp_path / "fake.json"))
    r = run("teleop-doctor", ["--library", lib, "--config", str(f["slave"]), "--device", "Default Device",
                              "--rate-s", "1", "--live-s", "0.5", "--calibration-timeout-s", "3",
                              "--log-level", "INFO"], env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout
    assert "ok    HD library " + lib in out and "calibration: ok, style inkwell" in out
    rate = float(re.search(r"servo rate (\d+) Hz", out).group(1))
    assert 900 <= rate <= 1100
    assert out.count("joints (model convention, deg)") >= 2 and "ready:" in out
    rep = json.loads((tmp_path / "fake.json").read_text())
    assert rep["violations"] == 0 and rep["torque_while_disabled"] == 0 and not rep["initialized"]
    assert rep["force_enabled"] == 0  # the doctor never turns force output on
    # a device whose calibration waits for the stylus
    r = run("teleop-doctor", ["--library", lib, "--calibration-timeout-s", "0.5"],
            env=dict(env, FAKEHD_CALIBRATION="manual:100000000"))
    assert r.returncode == 1 and "put the stylus in the inkwell" in r.stdout, r.stdout
    # an HD error at init is decoded with hdGetErrorString, for every default name tried
    r = run("teleop-doctor", ["--library", lib], env=dict(env, FAKEHD_INIT_ERROR="0x0302"))
    assert r.returncode == 1 and r.stdout.count("HD_COMM_ERROR") >= 3 and "Communication error" in r.stdout
    assert "no device opened" in r.stdout
    r = run("teleop-doctor", ["--library", str(tmp_path / "none" / "libHD.so")], env=env)
    assert r.returncode == 1 and "TELEOP_LIBHD" in r.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("device:\n  openhaptics:\n    watchdog_ms: -1\n")
    r = run("teleop-doctor", ["--config", str(bad)], env=env)
    assert r.returncode == 2 and "device.openhaptics.watchdog_ms" in r.stderr and str(bad) in r.stderr


def test_the_sweep_with_every_flag(tmp_path):
    """teleop-sweep on a real Dask cluster (Dask's own scheduler and worker commands), every
    flag given; tests/test_sweep.py has the backends compared and the failure cases."""
    port = free_tcp_port()
    dask = str(BIN / "dask")
    log = open(tmp_path / "cluster.log", "w")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)]
    time.sleep(1.0)
    procs.append(subprocess.Popen([dask, "worker", f"tcp://127.0.0.1:{port}", "--nworkers", "1", "--nthreads", "1",
                                   "--no-dashboard"], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT))
    try:
        (tmp_path / "g.yaml").write_text("base: tests/scenarios/contact_short.yaml\nduration_s: 2\n"
                                         "master_config: config/master.yaml\nslave_config: config/slave.yaml\n"
                                         "grid:\n  delay_ms: [0, 50]\n  jitter_ms: [1]\n  loss: [0.01]\n  seed: [3]\n"
                                         "  control.kp: [[400, 400, 400]]\n  slave.control.kd: [[40, 40, 40]]\n"
                                         "  obstacles.0.stiffness: [4.0]\n")
        r = run("teleop-sweep", ["--grid", str(tmp_path / "g.yaml"), "--out", str(tmp_path / "out"), "--backend",
                                 "dask", "--scheduler", f"tcp://127.0.0.1:{port}", "--workers", "1", "--quiet",
                                 "--no-figures"], timeout=180)
        assert r.returncode == 0, r.stderr + (tmp_path / "cluster.log").read_text()[-2000:]
        rows = (tmp_path / "out" / "results.csv").read_text().splitlines()
        assert len(rows) == 3 and rows[0].startswith("delay_ms,jitter_ms,loss,seed,control.kp,slave.control.kd,")
        # --resume of a whole sweep: nothing left to run, the same rows written again (tests/test_interrupts.py
        # has a sweep cut short and resumed)
        r = run("teleop-sweep", ["--resume", str(tmp_path / "out"), "--quiet", "--no-figures"], timeout=120)
        assert r.returncode == 0 and "2 of 2 points done, 0 to run" in r.stderr, r.stderr
        assert (tmp_path / "out" / "results.csv").read_text().splitlines() == rows
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=15)


# flags of other programs that the docs name: dockerd's real-time budget; Dask's scheduler and
# worker commands (run for real by test_the_sweep_with_every_flag and tests/test_sweep.py);
# setup.py's build_ext and mypy's, as make runs them (docs/performance.md)
OTHER_PROGRAMS = {"--cpu-rt-runtime", "--host", "--port", "--nworkers", "--nthreads", "--inplace", "--parallel",
                  "--cache-dir"}


def _documented_flags() -> set[str]:
    text = "".join((ROOT / p).read_text() for p in ("README.md", "docs/config.md", "docs/openhaptics.md",
                                                    "docs/sweep.md", "docs/schemes.md", "docs/performance.md",
                                                    "docs/recording.md", "docs/operator.md", "docs/wall.md"))
    # the benchmark scripts' own flags are run by tests/test_bench.py
    from test_bench import RUNS as BENCH_RUNS
    bench = {a for _, args, _ in BENCH_RUNS for a in args if a.startswith("--")}
    return set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", text)) - OTHER_PROGRAMS - bench


def _documented_keys() -> set[str]:
    keys = set()
    for line in (ROOT / "docs" / "config.md").read_text().splitlines():
        if line.startswith("| `"):
            first = line.split("|")[1]
            keys |= set(re.findall(r"`([a-z_][a-z0-9_.]*)`", first))
    return keys


def _parser_flags() -> dict[str, set[str]]:
    from common.experiments.cli import build_parser as experiment
    from common.experiments.sweep import build_parser as sweep
    from common.runtime.doctor import build_parser as doctor
    from common.experiments.study import build_parser as study
    from common.settings.cli import build_parser as daemon
    out = {}
    # both daemons have one parser (common.settings.cli): its flags count as run when either daemon runs them
    for prog, p in (("daemons", daemon("master")), ("teleop-experiment", experiment()), ("teleop-study", study()),
                      ("teleop-doctor", doctor()), ("teleop-sweep", sweep())):
        out[prog] = {o for a in p._actions for o in a.option_strings if o.startswith("--") and o != "--help"}
    return out


def _flags_run_by_this_module() -> dict[str, set[str]]:
    """program -> the flags its ``run``/``popen`` calls in this module pass: the string
    constants starting with ``--`` in the call's argument list, and in each list it unpacks
    (``*common``) as assigned in the same function."""
    import ast
    tree = ast.parse(Path(__file__).read_text())
    used: dict[str, set[str]] = {}

    def flags(node) -> set[str]:
        return {n.value for n in ast.walk(node) if isinstance(n, ast.Constant) and isinstance(n.value, str)
                and n.value.startswith("--")}

    for fn in (n for n in tree.body if isinstance(n, ast.FunctionDef)):
        lists = {t.id: a.value for a in ast.walk(fn) if isinstance(a, ast.Assign) for t in a.targets
                 if isinstance(t, ast.Name)}
        for call in ast.walk(fn):
            if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and call.func.id in ("run", "popen")
                    and len(call.args) >= 2 and isinstance(call.args[0], ast.Constant)):
                continue
            found = flags(call.args[1])
            for star in (n for n in ast.walk(call.args[1]) if isinstance(n, ast.Starred)):
                if isinstance(star.value, ast.Name) and star.value.id in lists:
                    found |= flags(lists[star.value.id])
            used.setdefault(call.args[0].value, set()).update(found)
    return used


def test_the_record_of_runs_is_read_from_the_calls():
    used = _flags_run_by_this_module()
    # a flag in the call's own list, and one in a list it unpacks (the daemons' *common)
    assert "--insecure" in used["teleop-master"] and "--scheme" in used["teleop-slave"]
    assert "--compare-gravity" in used["teleop-study"] and "--compare-gravity" not in used["teleop-experiment"]


def test_every_documented_flag_and_key_is_run():
    used = _flags_run_by_this_module()
    used["daemons"] = used.get("teleop-master", set()) | used.get("teleop-slave", set())
    everything = set().union(*used.values())
    missing = sorted(_documented_flags() - everything)
    assert not missing, f"documented flags no test runs: {missing}"
    for prog, flags in _parser_flags().items():
        assert flags <= used.get(prog, set()), f"{prog}: flags never run: {sorted(flags - used.get(prog, set()))}"
    keys = _flatten(side_config("master", Path("."), Path("k"))) | _flatten(side_config("slave", Path("."), Path("k")))
    keys |= _flatten(SCENARIO)
    missing = sorted(k for k in _documented_keys() if k not in keys)
    assert not missing, f"documented keys no run sets: {missing}"
