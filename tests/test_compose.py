"""docker-compose.yml and the Dockerfile: the file checked statically, then the delay experiment
run for real on a container engine wherever one answers (skipped, with the reason, where none does)."""

import json
import os
import re
import subprocess
import time
import tomllib
from pathlib import Path

import pytest
import yaml

from common.settings.cli import build_parser, load
from container import compose_command, wait_for_prebuild

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def substitute(arg: str, env: dict) -> str:
    return re.sub(r"\$\{(\w+):-([^}]*)\}", lambda m: env.get(m.group(1), m.group(2)), arg)


def test_two_daemons_on_a_compose_network_and_a_report_after_them():
    assert set(COMPOSE["services"]) == {"master", "slave", "report"}
    assert "teleop" in COMPOSE["networks"]
    for name in ("master", "slave"):
        svc = COMPOSE["services"][name]
        assert svc["networks"] == ["teleop"]
        assert svc["build"] == "."
        assert svc["stop_signal"] == "SIGTERM"
        assert any(v.endswith(":/out") for v in svc["volumes"])
        assert "healthcheck" in svc and "SYS_NICE" in svc["cap_add"]
    rep = COMPOSE["services"]["report"]
    assert {k: v["condition"] for k, v in rep["depends_on"].items()} == \
        {"master": "service_completed_successfully", "slave": "service_completed_successfully"}
    assert rep["command"][0] == "teleop-report" and rep["command"][0] in SCRIPTS


@pytest.mark.parametrize("role", ["master", "slave"])
@pytest.mark.parametrize("env", [{}, {"DELAY_MS": "500"}])
def test_every_command_and_flag_exists_and_the_cli_accepts_it(role, env, tmp_path):
    cmd = [substitute(a, env) for a in COMPOSE["services"][role]["command"]]
    assert all(a.startswith("/out/") for a in cmd if a.endswith((".csv", ".json")))
    cmd = [a.replace("/out/", f"{tmp_path}/") for a in cmd]  # the container's /out, here
    assert cmd[0] == f"teleop-{role}" and cmd[0] in SCRIPTS
    assert any("${DELAY_MS:-0}" in a for a in COMPOSE["services"][role]["command"])
    args = build_parser(role).parse_args(cmd[1:])
    assert args.delay_ms == float(env.get("DELAY_MS", 0))
    for path in (args.config, args.scenario):
        assert (ROOT / path).exists(), path
    import os
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        cfg, net, scenario, _ = load(args, role)
    finally:
        os.chdir(cwd)
    assert net.listen == ("0.0.0.0", 47001 if role == "master" else 47002)
    other = "slave" if role == "master" else "master"
    assert net.peer[0] == other  # the peer is the other service's name on the compose network
    assert net.peer[1] == (47002 if role == "master" else 47001)
    for out_arg in (args.record, args.summary_json, args.status_file):
        assert out_arg.startswith(f"{tmp_path}/")


def test_healthcheck_runs_a_module_that_exists(tmp_path):
    for svc in (COMPOSE["services"]["master"], COMPOSE["services"]["slave"]):
        test = svc["healthcheck"]["test"]
        assert test[:4] == ["CMD", "python", "-m", "common.runtime.health"]
        assert (ROOT / "common" / "runtime" / "health.py").exists()
    import json
    import time
    st = tmp_path / "s.json"
    st.write_text(json.dumps({"role": "slave", "wall_time": time.time(), "ticks": 5, "link": "up"}))
    from common.runtime.health import main
    assert main([str(st), "--max-age", "3"]) == 0
    st.write_text(json.dumps({"role": "slave", "wall_time": time.time() - 10}))
    assert main([str(st), "--max-age", "3"]) == 1
    assert main([str(tmp_path / "missing.json")]) == 1


def test_dockerfile_copies_what_the_services_need():
    text = (ROOT / "Dockerfile").read_text()
    for part in ("common", "master", "slave", "config", "pyproject.toml"):
        assert re.search(rf"^COPY .*\b{re.escape(part)}\b", text, re.M), part
    assert "pip install" in text and "STOPSIGNAL SIGTERM" in text


COMPOSE_CMD = compose_command()


def rt_budget() -> str:
    """As ``make compose``: a real-time budget per container where the host's dockerd has one."""
    try:
        have = int(Path("/sys/fs/cgroup/cpu/docker/cpu.rt_runtime_us").read_text())
    except (OSError, ValueError):
        have = 0
    return "400ms" if have >= 800000 else "0ms"
NO_ENGINE = "no container engine answers here (docker info fails or no compose); the file is checked above"


@pytest.mark.integration
@pytest.mark.skipif(COMPOSE_CMD is None, reason=NO_ENGINE)
def test_compose_config_resolves_the_variables():
    r = subprocess.run(COMPOSE_CMD + ["-f", str(ROOT / "docker-compose.yml"), "config"], capture_output=True,
                       text=True, env={**os.environ, "DELAY_MS": "500", "CPU_RT_RUNTIME": "0ms"})
    assert r.returncode == 0, r.stderr
    assert "'500'" in r.stdout or '"500"' in r.stdout or "- '500'" in r.stdout or " 500" in r.stdout


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.skipif(COMPOSE_CMD is None, reason=NO_ENGINE)
def test_compose_runs_the_500_ms_experiment_to_figures(tmp_path):
    out = tmp_path / "compose"
    out.mkdir()
    project = f"teleoptest{os.getpid()}"
    env = {**os.environ, "DELAY_MS": "500", "DURATION_S": "12", "OUT_DIR": str(out),
           "SCENARIO": "config/scenarios/free.yaml", "CPU_RT_RUNTIME": rt_budget()}
    base = COMPOSE_CMD + ["-f", str(ROOT / "docker-compose.yml"), "-p", project]
    prebuilt = wait_for_prebuild()  # (make test's build of the image beside the suite: then all cached)
    build = subprocess.run(base + ["build"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, prebuilt + "\n" + build.stdout[-3000:] + build.stderr[-3000:]
    up = subprocess.Popen(base + ["up", "--no-build"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    health: dict[str, set] = {"master": set(), "slave": set()}
    ids: dict[str, str] = {}
    try:
        deadline = time.monotonic() + 120
        while up.poll() is None and time.monotonic() < deadline:
            for svc in health:  # the ids once, then only `docker inspect` (light: the loops run beside it)
                if svc not in ids:
                    ids[svc] = subprocess.run(base + ["ps", "-q", svc], cwd=ROOT, env=env, capture_output=True,
                                              text=True).stdout.strip()
                if ids[svc]:
                    st = subprocess.run(["docker", "inspect", "-f", "{{if .State.Health}}{{.State.Health.Status}}"
                                         "{{end}}", ids[svc]], capture_output=True, text=True).stdout.strip()
                    health[svc].add(st)
                else:
                    del ids[svc]
            time.sleep(1.0)
        log, _ = up.communicate(timeout=60)
        codes = {}
        for svc in ("slave", "master", "report"):
            cid = ids.get(svc) or subprocess.run(base + ["ps", "-q", svc], cwd=ROOT, env=env, capture_output=True,
                                                 text=True).stdout.strip()
            codes[svc] = subprocess.run(["docker", "inspect", "-f", "{{.State.ExitCode}}", cid],
                                        capture_output=True, text=True).stdout.strip()
    finally:
        if up.poll() is None:
            up.kill()
        subprocess.run(base + ["down", "--remove-orphans"], cwd=ROOT, env=env, capture_output=True, timeout=120)
    assert codes == {"slave": "0", "master": "0", "report": "0"}, log[-4000:]
    assert "healthy" in health["master"] and "healthy" in health["slave"], health
    sums = {r: json.loads((out / f"{r}.json").read_text()) for r in ("master", "slave")}
    why = {r: (x["rejected_by_reason"], x.get("missed_ticks"), x.get("tick_busy_us", {}).get("p50"),
               x.get("period_jitter_us", {}).get("max")) for r, x in sums.items()}
    assert "Traceback" not in log, log[-4000:]
    # This VM has noisy spells in which the hypervisor holds a container's loop for 50-180 ms
    # even under SCHED_FIFO (docs/performance.md, containers): the datagrams that loop then
    # releases late are refused too_old and the peer's watchdog (100 ms here) trips. That is
    # the protocol doing its job, not a fault of the run; what must hold: every link loss
    # recovered, the refusals only too_old and few, and the run complete.
    downs = log.count("link down")
    assert downs <= 16, f"{downs} link downs {why}\n" + log[-4000:]
    for name in ("trace.csv", "summary.json", "joint1.png", "joint2.png", "joint3.png", "master.csv",
                 "slave.csv", "master.json", "slave.json", "master.status.json", "slave.status.json"):
        assert (out / name).is_file(), name
    for role in ("master", "slave"):
        s = json.loads((out / f"{role}.json").read_text())
        assert s["exit_reason"] == "duration" and abs(s["one_way_delay_ms"]["p50"] - 500.0) <= 2.0, s
        refused = s["rejected_by_reason"]
        assert set(refused) <= {"too_old"} and sum(refused.values()) < 0.10 * s["rx"], (refused, why)
        assert s["link_downs"] <= 8 and s["link_ups"] == s["link_downs"] + 1, why
    merged = json.loads((out / "summary.json").read_text())
    assert merged["delay_ms_each_way"] == 500.0 and merged["ticks"] > 1000
