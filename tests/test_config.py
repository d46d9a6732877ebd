"""Bad configuration: one line naming the file and the field, exit code 2."""

import subprocess
import sys
from pathlib import Path

import pytest

from common.settings.reader import ConfigError
from common.settings import load_scenario, load_side_config

GOOD_SCENARIO = """
name: t
duration_s: 1.0
operator:
  waypoints_deg:
    - [0.0, 0, 30, 20]
    - [1.0, 5, 30, 20]
"""


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_shipped_configs_and_scenarios_load():
    m = load_side_config("config/master.yaml", "master")
    s = load_side_config("config/slave.yaml", "slave")
    assert m.rate_hz == s.rate_hz == 1600
    for p in Path("config/scenarios").glob("*.yaml"):
        sc = load_scenario(p)
        assert sc.duration_s > 0


@pytest.mark.parametrize("text, field", [
    ("rate_hz: -5\n", "rate_hz"),
    ("control: {kp: [400, 0, 400]}\n", "control.kp[1]"),
    ("control: {kd: [40, 40]}\n", "control.kd"),
    ("control: {threshold_deg: [3, -7, 7]}\n", "control.threshold_deg[1]"),
    ("control: {kp: [400, .nan, 400]}\n", "control.kp[1]"),
    ("control: {kp: [400, .inf, 400]}\n", "control.kp[1]"),
    ("control: {kp: [400, abc, 400]}\n", "control.kp[1]"),
    ("estimator: {bandwidth_hz: 900}\n", "estimator.bandwidth_hz"),
    ("gain: 3\n", "gain"),
    ("device: {backend: usb}\n", "device.backend"),
    ("device: {simulated: {substeps: 1.5}}\n", "device.simulated.substeps"),
    ("model: {coriolis: typo}\n", "model.coriolis"),
])
def test_bad_side_config_names_the_field(tmp_path, text, field):
    p = write(tmp_path, "master.yaml", text)
    with pytest.raises(ConfigError) as exc:
        load_side_config(p, "master")
    assert exc.value.field == field
    assert str(exc.value).startswith(str(p))
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("patch, field", [
    ("duration_s: 1.0", "duration_s"),
    ("duration_s: 0", "duration_s"),
    ("name: t\nspeed: 3", "speed"),
    ("delay_ms: -1\nname: t", "delay_ms"),
    ("    - [1.0, 5, 30, 20]", "operator.waypoints_deg[1]"),
])
def test_bad_scenario_names_the_field(tmp_path, patch, field):
    text = GOOD_SCENARIO
    if patch == "duration_s: 1.0":
        text = text.replace("duration_s: 1.0\n", "")
    elif patch == "duration_s: 0":
        text = text.replace("duration_s: 1.0", "duration_s: 0")
    elif patch.startswith("name: t\n"):
        text = text.replace("name: t", patch)
    elif patch.startswith("delay_ms"):
        text = text.replace("name: t", patch)
    else:
        text = text.replace(patch, "    - [0.0, 5, 30]")
    p = write(tmp_path, "sc.yaml", text)
    with pytest.raises(ConfigError) as exc:
        load_scenario(p)
    assert exc.value.field == field


def test_missing_and_non_yaml_files(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_scenario(tmp_path / "nope.yaml")
    p = write(tmp_path, "bad.yaml", "a: [1, 2\nb: }")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_scenario(p)
    p = write(tmp_path, "list.yaml", "- 1\n- 2\n")
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load_side_config(p, "slave")


@pytest.mark.integration
@pytest.mark.parametrize("command", [
    ["common.experiments.cli", "--scenario", "tests/scenarios/contact_short.yaml", "--quiet"],
    ["common.experiments.cli", "--scenario", "tests/scenarios/contact_short.yaml", "--mode", "realtime", "--quiet"],
    ["common.experiments.sweep", "--grid", "config/sweeps/wall_stability.yaml", "--quiet"],
    ["common.experiments.study", "--scenario", "tests/scenarios/contact_short.yaml"],
    ["common.experiments.study", "--schemes", "paper", "--scenarios", "tests/scenarios/contact_short.yaml",
     "--delays", "0"],
], ids=["experiment", "experiment-realtime", "sweep", "study", "study-schemes"])
def test_an_output_directory_that_cannot_be_made_is_one_line_and_exit_2(tmp_path, command):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for out in (blocker, blocker / "below"):  # a file in its place, and a file in the way of its parents
        r = subprocess.run([sys.executable, "-m", *command, "--out", str(out)], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2, r.stderr
        lines = [ln for ln in r.stderr.splitlines() if ln.strip() and "INFO" not in ln]
        assert len(lines) == 1 and "--out" in lines[0] and str(out) in lines[0], r.stderr
        assert "Traceback" not in r.stderr


@pytest.mark.integration
def test_cli_exits_2_with_one_line_naming_file_and_field(tmp_path):
    p = write(tmp_path, "master.yaml", "control: {kp: [400, -1, 400]}\n")
    r = subprocess.run([sys.executable, "-m", "common.experiments.cli", "--scenario", "config/scenarios/free.yaml",
                        "--master-config", str(p), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1
    assert str(p) in lines[0] and "control.kp[1]" in lines[0]
    r = subprocess.run([sys.executable, "-m", "common.experiments.cli", "--scenario", str(tmp_path / "missing.yaml"),
                        "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "missing.yaml" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.integration
@pytest.mark.parametrize("text, field, message", [
    ("rate_hz: 1600\nrate_hz: 800\n", "rate_hz", "given twice (lines 1 and 2)"),
    ("control:\n  kp: [400, 400, 400]\n  kd: [1, 1, 1]\n  kp: [1, 1, 1]\n", "control.kp", "given twice"),
    ("control: null\n", "control", "must not be null"),
    ("control:\n  kp: null\n", "control.kp", "must not be null"),
    ("rate_hz: 1600.5\n", "rate_hz", "must be an integer"),
    ("rate_hz: " + "9" * 5000 + "\n", "rate_hz", "too large"),
    ("control: {kp: [1" + "0" * 30 + ", 400, 400]}\n", "control.kp[0]", "too large"),
], ids=["duplicate", "duplicate-nested", "null-section", "null-value", "fraction", "5000-digits", "huge"])
def test_the_daemon_refuses_a_config_with_one_line_naming_file_and_field(tmp_path, text, field, message):
    """Through the real command: what YAML would take silently (the last of two keys, a
    null for a default) or could not take at all (a 5000-digit integer) is one line, exit 2."""
    p = write(tmp_path, "bad.yaml", text)
    r = subprocess.run([sys.executable, "-m", "slave", "--config", str(p)], capture_output=True, text=True,
                       timeout=60)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr[-2000:]
    assert f"{p}: {field}: " in lines[0] and message in lines[0]


@pytest.mark.integration
def test_a_bad_key_file_names_the_flag_or_the_config_key_it_came_from(tmp_path):
    key = write(tmp_path, "k.key", "not hex")
    key.chmod(0o600)
    cfg = write(tmp_path, "slave.yaml", f"network:\n  key_file: {key}\n")
    for args, named in ((["--key-file", str(key)], "command line: --key-file: "),
                        (["--config", str(cfg)], f"{cfg}: network.key_file: ")):
        r = subprocess.run([sys.executable, "-m", "slave", *args], capture_output=True, text=True, timeout=60)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and named in lines[0] and "hex" in lines[0], r.stderr
