"""The loop's modules compiled with mypyc (common.model.compiled): the same results as their
source, and never a stale compiled module in place of an edited source."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from common.model import compiled

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.integration

needs_build = pytest.mark.skipif(compiled.STATE["mode"] != "compiled",
                                 reason=f"the loop modules run from their source here ({compiled.status()}): "
                                        "nothing compiled to compare")

# each case: scenario, scheme, delay ms, jitter ms, loss, seed
CASES = [("tests/scenarios/contact_short.yaml", "paper", 0.0, 0.0, 0.0, 0),
         ("config/scenarios/wall.yaml", "paper", 100.0, 2.0, 0.02, 3),
         ("config/scenarios/wall.yaml", "tdpa", 250.0, 5.0, 0.01, 1),
         ("config/scenarios/paper.yaml", "wave", 500.0, 0.0, 0.0, 0)]

RUN = """
import hashlib, json, sys
from dataclasses import replace
from common.experiments.virtual import run_virtual
from common.settings import load_scenario, load_side_config
from common.model import compiled
out = []
for path, scheme, delay, jitter, loss, seed in json.loads(sys.argv[1]):
    sc = load_scenario(path)
    sc = replace(sc, duration_s=min(sc.duration_s, 8.0))
    m = load_side_config("config/master.yaml", "master", scheme=scheme)
    s = load_side_config("config/slave.yaml", "slave", scheme=scheme)
    r = run_virtual(sc, m, s, delay_ms=delay, jitter_ms=jitter, loss=loss, seed=seed)
    summ = {k: v for k, v in r.summary.items() if k not in ("wall_s", "speed_x_realtime", "physics_step", "loop_modules")}
    out.append({"trace": hashlib.sha256(r.trace.tobytes()).hexdigest(), "summary": summ})
print(json.dumps({"mode": compiled.status(), "runs": out}))
"""


def _runs(env_extra: dict) -> dict:
    env = dict(os.environ, **env_extra)
    r = subprocess.run([sys.executable, "-c", RUN, json.dumps(CASES)], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)


@needs_build
def test_the_compiled_loop_gives_the_traces_of_its_source_bit_for_bit():
    # TELEOP_PURE_PYTHON: the loop modules from their source and the C kernels off, against the
    # build (mypyc and the kernels): four schemes-and-links, every float of every tick the same
    fast = _runs({})
    slow = _runs({"TELEOP_PURE_PYTHON": "1"})
    assert fast["mode"] == "compiled (mypyc)"
    assert slow["mode"] == "source (TELEOP_PURE_PYTHON is set)"
    for case, a, b in zip(CASES, fast["runs"], slow["runs"]):
        assert a["trace"] == b["trace"], f"{case}: the compiled trace differs from the source's"
        assert a["summary"] == b["summary"], case


PROBE = ("import warnings, sys; warnings.simplefilter('always'); "  # any warning at import would show
         "import common.core.delay as d, common.core.side as s; from common.model import compiled; "
         "print(d.__file__); print(s.__file__); print(compiled.status())")


def _copy_package(tmp_path: Path) -> Path:
    dst = tmp_path / "pkg"
    shutil.copytree(ROOT / "common", dst / "common", ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def _probe(pkg: Path, **env_extra) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "TELEOP_PURE_PYTHON"}
    env.update(PYTHONPATH=str(pkg), **env_extra)
    return subprocess.run([sys.executable, "-c", PROBE], cwd=pkg, env=env, capture_output=True, text=True,
                          timeout=60)


@needs_build
def test_an_untouched_build_runs_compiled(tmp_path):
    pkg = _copy_package(tmp_path)
    r = _probe(pkg)
    assert r.returncode == 0, r.stderr
    delay_file, side_file, status = r.stdout.split("\n")[:3]
    assert delay_file.startswith(str(pkg)) and delay_file.endswith(".so"), delay_file
    assert side_file.endswith(".so") and status == "compiled (mypyc)" and r.stderr == ""


@needs_build
def test_a_source_edited_after_the_build_runs_from_its_source_with_one_warning(tmp_path):
    pkg = _copy_package(tmp_path)
    src = pkg / "common" / "core" / "delay.py"
    src.write_text(src.read_text() + "\n# an edit after the build\n")
    r = _probe(pkg)
    assert r.returncode == 0, r.stderr
    delay_file, side_file, status = r.stdout.split("\n")[:3]
    # all or none: the edited module and the untouched one beside it both from their source
    assert delay_file == str(src) and side_file.endswith("side.py"), (delay_file, side_file)
    assert status == "source (changed since the build: common/core/delay.py)"
    assert r.stderr == ""  # said by the commands' logs, not at import (a command's output stays its own)
    # teleop-experiment says it once, as a WARNING naming the file
    env = {k: v for k, v in os.environ.items() if k != "TELEOP_PURE_PYTHON"}
    env["PYTHONPATH"] = str(pkg)
    r = subprocess.run([sys.executable, "-m", "common.experiments.cli", "--scenario",
                        str(ROOT / "tests/scenarios/contact_short.yaml"), "--mode", "virtual", "--out",
                        str(tmp_path / "run"), "--quiet", "--no-figures", "--master-config",
                        str(ROOT / "config/master.yaml"), "--slave-config", str(ROOT / "config/slave.yaml")],
                       cwd=pkg, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    warned = [ln for ln in r.stderr.splitlines() if "WARNING" in ln and "stale" in ln]
    assert len(warned) == 1 and "common/core/delay.py" in warned[0], r.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["loop_modules"] == status


@needs_build
def test_compiled_files_without_their_record_are_not_trusted(tmp_path):
    pkg = _copy_package(tmp_path)
    (pkg / "common" / "model" / "_compiled.json").unlink()
    r = _probe(pkg)
    assert r.returncode == 0, r.stderr
    delay_file, _, status = r.stdout.split("\n")[:3]
    assert delay_file.endswith("delay.py") and status == "source (compiled files with no record of their sources)"


@needs_build
@pytest.mark.parametrize("missing", ["library", "shim"])
def test_a_build_missing_an_extension_of_the_group_runs_the_source(tmp_path, missing):
    # each module's shim imports the group's one shared library: without the library, or
    # without one module's shim, that module and (all or none) the rest run from their source
    pkg = _copy_package(tmp_path)
    if missing == "library":
        *package, name = compiled.LIBRARY.split(".")
        files = list(pkg.joinpath(*package).glob(name + "__mypyc.*"))
    else:
        files = list((pkg / "common" / "core").glob("delay.*.so"))
    assert files, f"the build has no {missing} to remove"
    for f in files:
        f.unlink()
    r = _probe(pkg)
    assert r.returncode == 0, r.stderr
    delay_file, _, status = r.stdout.split("\n")[:3]
    assert delay_file.endswith("delay.py")
    assert status == "source (the build is incomplete (an extension of the group did not compile))"


@needs_build
def test_pure_python_runs_every_loop_module_from_its_source(tmp_path):
    pkg = _copy_package(tmp_path)
    r = _probe(pkg, TELEOP_PURE_PYTHON="1")
    assert r.returncode == 0, r.stderr
    delay_file, side_file, status = r.stdout.split("\n")[:3]
    assert delay_file.endswith("delay.py") and side_file.endswith("side.py")
    assert status == "source (TELEOP_PURE_PYTHON is set)" and r.stderr == ""


def test_the_group_is_what_setup_compiles_and_every_module_exists():
    for m in compiled.MODULES:
        assert compiled.source_path(m).is_file(), m
    assert "common.model.compiled" not in compiled.MODULES  # the switch itself stays interpreted
