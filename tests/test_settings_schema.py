"""The settings on their schemas (common.settings.schema, msgspec): strict, unknown keys refused,
frozen, one default per key (the schema's, shown by --help and documented in docs/config.md),
loadable from a mapping (a sweep's point) and, for the shipped files, from any directory."""

import dataclasses
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from common.core.schemes import scheme_names
from common.hal import backends
from common.settings import (ConfigError, load_scenario, load_side_config, scenario_from_dict,
                             side_config_from_dict)
from common.settings.cli import build_parser
from common.settings.network import MasterNetwork, Network, read_net
from common.settings.reader import _Loader, load_yaml
from common.settings.scenario import ScenarioFile
from common.settings.schema import REQUIRED, convert, default_of, keys, shown
from common.settings.side import MasterFile, SideFile, SlaveFile

ROOT = Path(__file__).resolve().parent.parent


def refused(tmp_path, text, role="master"):
    p = tmp_path / f"{role}.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_side_config(p, role)
    assert str(exc.value).startswith(f"{p}: ") and "\n" not in str(exc.value)
    return exc.value


@pytest.mark.parametrize("text, field", [
    ("control:\n  tdpa:\n    colour: red\n", "control.tdpa.colour"),
    ("device:\n  simulated:\n    colour: red\n", "device.simulated.colour"),
    ("device:\n  openhaptics:\n    joint_map: {colour: red}\n", "device.openhaptics.joint_map.colour"),
    ("device:\n  nosuchbackend: {}\n", "device.nosuchbackend"),
    ("model:\n  colour: red\n", "model.colour"),
])
def test_an_unknown_key_is_refused_naming_the_file_and_the_field(tmp_path, text, field):
    e = refused(tmp_path, text)
    assert e.field == field and e.message == "unknown field"


def test_a_slave_refuses_the_masters_own_keys(tmp_path):
    assert refused(tmp_path, "control: {threshold_deg: [3, 7, 7]}\n", "slave").field == "control.threshold_deg"


@pytest.mark.parametrize("text, field, message", [
    ("rate_hz: true\n", "rate_hz", "must be an integer, got True"),
    ("rate_hz: '1600'\n", "rate_hz", "must be an integer, got '1600'"),
    ("control: {kp: ['400', 400, 400]}\n", "control.kp[0]", "must be a number, got '400'"),
    ("control: {kd: [40, true, 40]}\n", "control.kd[1]", "must be a number, got True"),
    ("control: {tdpa: {passivity_control: 1}}\n", "control.tdpa.passivity_control", "must be true or false, got 1"),
    ("control: {scheme: 3}\n", "control.scheme", "must be a string, got 3"),
    ("control: {tdpa: null}\n", "control.tdpa", "must not be null"),
    ("control: [1, 2]\n", "control", "must be a mapping, got list"),
    ("control: {hold_damping: [0.01, 0.01, 0.6]}\n", "control.hold_damping[2]", "must be <= 0.5, got 0.6"),
    ("control: {kp: [400, -1, 400]}\n", "control.kp[1]", "must be positive, got -1"),
    ("control: {kp: [400, 400]}\n", "control.kp", "must be a list of 3 values"),
    ("model: {constants: typo}\n", "model.constants", "must be one of paper, public_copy; got 'typo'"),
    ("control: {clutch: {schedule: [[1, 0]]}}\n", "control.clutch.schedule[0][1]", "must be positive, got 0"),
])
def test_types_are_strict_and_every_error_is_one_line_with_the_field(tmp_path, text, field, message):
    e = refused(tmp_path, text)
    assert e.field == field and message in e.message, str(e)


def test_a_registrys_choice_is_checked_against_the_registry(tmp_path):
    e = refused(tmp_path, "control: {scheme: nope}\n")
    assert e.field == "control.scheme" and ", ".join(scheme_names()) in e.message
    e = refused(tmp_path, "device: {backend: browser}\n", "slave")  # a master-only backend
    assert e.field == "device.backend" and "browser" not in e.message.split(";")[0]


def test_settings_are_frozen():
    cfg = load_side_config("config/master.yaml", "master")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.rate_hz = 800.0  # type: ignore[misc]
    for section in (cfg.model, cfg.device, convert({}, MasterFile, "x")):
        with pytest.raises(AttributeError):
            section.rate_hz = 1  # type: ignore[union-attr]
    # nothing inside is a container a caller could change behind the frozen object's back
    with pytest.raises(TypeError):
        cfg.devices["simulated"] = None  # type: ignore[index]
    with pytest.raises(TypeError):
        cfg.extra["network"]["delay_ms"] = 5.0  # type: ignore[index]


@pytest.mark.parametrize("network, field", [({"delay_ms": True}, "network.delay_ms"),
                                            ({"bogus": 1}, "network.bogus")])
def test_the_network_section_is_checked_when_a_config_is_loaded_from_python(network, field):
    """(not only when a daemon reads it with its flags)"""
    with pytest.raises(ConfigError) as e:
        side_config_from_dict({"network": network}, "slave", source="<point>")
    assert e.value.path == "<point>" and e.value.field == field


@pytest.mark.parametrize("role", ["master", "slave"])
def test_a_config_from_a_dict_equals_the_one_from_its_yaml_file(role):
    path = f"config/{role}.yaml"
    assert side_config_from_dict(load_yaml(path), role, source=path) == load_side_config(path, role)


def test_a_scenario_from_a_dict_equals_the_one_from_its_yaml_file():
    for path in sorted((ROOT / "config" / "scenarios").glob("*.yaml")):
        a, b = scenario_from_dict(load_yaml(path), source=str(path)), load_scenario(path)
        for f in dataclasses.fields(a):
            if f.name != "motion":
                assert getattr(a, f.name) == getattr(b, f.name), (path, f.name)
        assert a.motion._t == b.motion._t and a.motion._q == b.motion._q and a.motion.sines == b.motion.sines


def test_an_error_in_a_mapping_names_its_source():
    with pytest.raises(ConfigError) as e:
        side_config_from_dict({"control": {"kp": [400, "x", 400]}}, "master", source="<sweep point 3>")
    assert str(e.value) == "<sweep point 3>: control.kp[1]: must be a number, got 'x'"
    with pytest.raises(ConfigError) as e:
        scenario_from_dict({"duration_s": 1, "operator": {"waypoints_deg": [[0, 0, 0, 0]], "sines": [{"joint": 4}]}},
                           source="<point>")
    assert e.value.path == "<point>" and e.value.field == "operator.sines[0].joint"


def test_degrees_in_the_yaml_are_radians_in_the_settings():
    import math
    m = side_config_from_dict({"control": {"threshold_deg": [3, 7, 7]}}, "master")
    assert m.thresholds.eps == (math.radians(3), math.radians(7), math.radians(7))
    oh = side_config_from_dict({"device": {"openhaptics": {"joint_map": {"offset_deg": [90, 0, -45]}}}}, "master")
    assert oh.openhaptics.joint_offset == (math.pi / 2, 0.0, -math.pi / 4)


def test_a_flags_value_is_checked_by_the_schema_and_the_error_names_the_flag():
    with pytest.raises(ConfigError) as e:
        read_net({}, "slave", "x.yaml", {"rt_priority": 120}, {"rt_priority": "--rt-priority"})
    assert str(e.value) == "command line: --rt-priority: must be <= 99, got 120"
    with pytest.raises(ConfigError) as e:
        read_net({"listen": "nowhere"}, "slave", "x.yaml")
    assert str(e.value) == "x.yaml: network.listen: must be HOST:PORT, got 'nowhere'"


def test_help_shows_the_schemas_defaults():
    text = " ".join(build_parser("master").format_help().split())
    for schema, key, flag in ((MasterFile, "rate_hz", "--rate-hz"), (MasterNetwork, "rt_priority", "--rt-priority"),
                              (MasterNetwork, "listen", "--listen"), (MasterNetwork, "link_timeout_ms",
                                                                      "--link-timeout-ms")):
        help_of = text.split(f"{flag} {key.upper()}", 2)[-1].split(" --", 1)[0]
        assert f"(default {shown(default_of(schema, key))})" in help_of, (flag, help_of)


@pytest.mark.integration
def test_a_console_script_run_from_another_directory_finds_the_shipped_configs(tmp_path):
    script = Path(sys.executable).parent / "teleop-experiment"
    if not script.exists():
        pytest.skip("no console script installed next to this interpreter")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([str(script), "--scenario", str(ROOT / "tests/scenarios/contact_short.yaml"), "--out",
                        str(tmp_path / "out"), "--no-figures", "--quiet"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "out" / "trace.csv").is_file()
    # the documented relative paths of the shipped files, from a directory that has none of them
    code = ("from common.settings import load_scenario, load_side_config\n"
            "print(load_scenario('config/scenarios/paper.yaml').name, load_side_config('config/slave.yaml', 'slave')"
            ".rate_hz)")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0 and r.stdout.split() == ["paper", "1600.0"], r.stderr[-2000:]
    # and a relative path the user gives still means the working directory's file
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "slave.yaml").write_text("rate_hz: 800\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0 and r.stdout.split() == ["paper", "800.0"], r.stderr[-2000:]


def test_a_sweep_point_is_read_from_its_mappings_without_writing_a_file(tmp_path, monkeypatch):
    from common.experiments import sweep
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    writes = []
    real_open = open

    def watching_open(file, mode="r", *args, **kwargs):
        if any(c in mode for c in "wax+"):
            writes.append(str(file))
        return real_open(file, mode, *args, **kwargs)

    shared = sweep.prepare({"base": str(ROOT / "tests/scenarios/contact_short.yaml"),
                            "master_config": "config/master.yaml", "slave_config": "config/slave.yaml",
                            "duration_s": 0.3})
    monkeypatch.setattr("builtins.open", watching_open)
    summary = sweep.run_summary(shared, {"scheme": "tdpa", "control.kp": [300, 300, 300]})
    with pytest.raises(ConfigError) as e:
        sweep.run_summary(shared, {"master.control.kd": [40, "x", 40]})
    monkeypatch.undo()
    assert summary["scheme"]["name"] == "tdpa"
    assert writes == [] and list(scratch.iterdir()) == []
    assert e.value.path == "config/master.yaml" and e.value.field == "control.kd[1]"


# docs/config.md is checked against the schemas: every key it documents exists with the documented
# default, and every key of the schemas is documented.  Defaults another setting gives (a role's,
# a profile's, the file's name) are documented in words.
IN_WORDS = {"network.listen", "network.peer", "network.tick_phase", "network.max_age_ms", "name",
            "model_error.k_scale", "model_error.viscous", "model_error.coulomb", "slave_start_deg"}


def _schema_keys() -> tuple[dict, dict]:
    side = {**keys(MasterFile), **keys(SlaveFile)}
    for raw in keys(SideFile):
        if isinstance(default_of(SideFile, raw.split(".")[0]), dict):
            side.pop(raw)
    side["device.backend"] = "simulated"
    for name in sorted(backends.BUILTIN):
        side.update(keys(backends.backend(name).settings_schema, f"device.{name}"))
    side.update(keys(Network, "network") | {"network.listen": REQUIRED, "network.peer": REQUIRED})
    return side, keys(ScenarioFile)


def _documented() -> tuple[dict, dict]:
    text = (ROOT / "docs" / "config.md").read_text()
    tables = []
    for head in ("## config/master.yaml, config/slave.yaml", "## config/scenarios/*.yaml"):
        block = text.split(head, 1)[1].split("\n## ", 1)[0]
        rows = {}
        for line in block.splitlines():
            m = re.match(r"\| (`[^|]+`) \| ([^|]+) \|", line)
            if m:
                names = re.findall(r"`([^`]+)`", m[1])
                values = [v.strip() for v in m[2].split(",")] if len(names) > 1 else [m[2].strip()]
                rows.update(zip(names, values))
        tables.append(rows)
    return tables[0], tables[1]


def _same(doc: str, default) -> bool:
    import yaml
    try:
        value = yaml.load(doc, Loader=_Loader)
    except yaml.YAMLError:
        return False
    norm = (lambda v: [norm(x) for x in v] if isinstance(v, (list, tuple)) else v)
    return norm(value) == norm(default) or (doc == "(required)" and default == REQUIRED)


@pytest.mark.parametrize("which", [0, 1], ids=["side", "scenario"])
def test_docs_config_md_documents_every_schema_key_with_its_default(which):
    schema, documented = _schema_keys()[which], _documented()[which]
    assert sorted(set(schema) - set(documented)) == [], "keys of the schema missing from docs/config.md"
    assert sorted(set(documented) - set(schema)) == [], "keys in docs/config.md that the schema does not have"
    wrong = {k: (documented[k], schema[k]) for k in schema if k not in IN_WORDS and not _same(documented[k], schema[k])}
    assert wrong == {}, "docs/config.md's default differs from the schema's"
