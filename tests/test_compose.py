"""docker-compose.yml and the Dockerfile, checked without a Docker engine (none runs on this machine)."""

import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest
import yaml

from common.settings.cli import build_parser, load

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


def substitute(arg: str, env: dict) -> str:
    return re.sub(r"\$\{(\w+):-([^}]*)\}", lambda m: env.get(m.group(1), m.group(2)), arg)


def test_two_services_on_a_compose_network():
    assert set(COMPOSE["services"]) == {"master", "slave"}
    assert "teleop" in COMPOSE["networks"]
    for svc in COMPOSE["services"].values():
        assert svc["networks"] == ["teleop"]
        assert svc["build"] == "."
        assert svc["stop_signal"] == "SIGTERM"
        assert any(v.endswith(":/out") for v in svc["volumes"])
        assert "healthcheck" in svc


@pytest.mark.parametrize("role", ["master", "slave"])
@pytest.mark.parametrize("env", [{}, {"DELAY_MS": "500"}])
def test_every_command_and_flag_exists_and_the_cli_accepts_it(role, env):
    cmd = [substitute(a, env) for a in COMPOSE["services"][role]["command"]]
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
        assert out_arg.startswith("/out/")


def test_healthcheck_runs_a_module_that_exists(tmp_path):
    for svc in COMPOSE["services"].values():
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


@pytest.mark.integration
def test_docker_compose_config_where_available():
    docker = shutil.which("docker")
    if docker is None or subprocess.run([docker, "compose", "version"], capture_output=True).returncode != 0:
        pytest.skip("docker compose is not installed here (no Docker engine on this machine); the file is checked above")
    r = subprocess.run([docker, "compose", "-f", str(ROOT / "docker-compose.yml"), "config"], capture_output=True,
                       text=True, env={"DELAY_MS": "500", "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    assert "500" in r.stdout
