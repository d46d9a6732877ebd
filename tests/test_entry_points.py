"""``common.model.entry_points`` against ``importlib.metadata``, which it stands in for.

The reader must find what importlib.metadata finds, on this venv and on paths built to hold
what the specification allows: a distribution installed twice (the first on the path is the
installed one), names spelled with ``-``, ``_`` and ``.``, an egg-info folder, comments, a
folder without entry points, and a zip archive (where the reader hands over)."""

import json
import os
import subprocess
import sys
import zipfile
from importlib.metadata import entry_points as reference
from pathlib import Path

import pytest

from common.model.entry_points import entry_points, load

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parent.parent
GROUPS = ("omni_teleop.schemes", "omni_teleop.devices", "console_scripts", "pytest11", "no.such.group")


def _reference(group):
    return {ep.name: ep.value for ep in reference(group=group)}


@pytest.mark.parametrize("group", GROUPS)
def test_this_environment_gives_what_importlib_metadata_gives(group):
    assert entry_points(group) == _reference(group)


def test_this_package_registers_its_schemes_and_devices():
    assert {"paper", "tdpa", "wave"} <= set(entry_points("omni_teleop.schemes"))
    assert {"simulated", "openhaptics"} <= set(entry_points("omni_teleop.devices"))


def _dist(root: Path, folder: str, text: str | None) -> None:
    d = root / folder
    d.mkdir(parents=True)
    (d / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {folder.partition('-')[0]}\nVersion: 1\n")
    if text is not None:
        (d / "entry_points.txt").write_text(text)


_COMPARE = """
import json, sys
from importlib.metadata import entry_points as reference
from common.model.entry_points import _metadata_dirs, entry_points
groups = sys.argv[1:]
print(json.dumps({"fast_path": _metadata_dirs() is not None,
                  "ours": {g: entry_points(g) for g in groups},
                  "reference": {g: {ep.name: ep.value for ep in reference(group=g)} for g in groups}}))
"""


def _both(paths, groups):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(p) for p in paths] + [str(ROOT)]))
    r = subprocess.run([sys.executable, "-c", _COMPARE, *groups], env=env, capture_output=True, text=True,
                       cwd=Path(paths[0]).parent, check=True)
    return json.loads(r.stdout)


def test_paths_that_hold_duplicates_spellings_and_egg_info_agree(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    _dist(a, "Omni_Teleop.Extra-2.0.dist-info",
          "# a comment\n[omni_teleop.schemes]\nfirst = pkg.first:Scheme\n  shared = pkg.a:Scheme  \n\n"
          "[omni_teleop.devices]\nrig = pkg.rig:BACKEND\n")
    # the same distribution again, later on the path: not the installed one, never read
    _dist(b, "omni_teleop.extra-1.0.dist-info", "[omni_teleop.schemes]\nshadowed = pkg.old:Scheme\n")
    _dist(b, "legacy_plugin.egg-info", "[omni_teleop.schemes]\nlegacy = legacy.mod:Scheme [extra]\n")
    _dist(b, "second-0.1.dist-info", "[omni_teleop.schemes]\nshared = pkg.b:Scheme\n")
    _dist(b, "no_entry_points-3.dist-info", None)
    got = _both([a, b], ["omni_teleop.schemes", "omni_teleop.devices"])
    assert got["fast_path"]
    assert got["ours"] == got["reference"]
    assert "shadowed" not in got["ours"]["omni_teleop.schemes"]
    assert got["ours"]["omni_teleop.schemes"]["legacy"] == "legacy.mod:Scheme [extra]"
    assert got["ours"]["omni_teleop.devices"] == {"rig": "pkg.rig:BACKEND", **entry_points("omni_teleop.devices")}


def test_a_zip_archive_on_the_path_is_read_by_importlib_metadata(tmp_path):
    archive = tmp_path / "plugins.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("zipped-1.0.dist-info/METADATA", "Metadata-Version: 2.1\nName: zipped\nVersion: 1.0\n")
        z.writestr("zipped-1.0.dist-info/entry_points.txt", "[omni_teleop.schemes]\nzipped = zipped:Scheme\n")
    got = _both([archive], ["omni_teleop.schemes"])
    assert not got["fast_path"]
    assert got["ours"] == got["reference"] and "zipped" in got["ours"]["omni_teleop.schemes"]


def test_load_follows_entry_point_load():
    from importlib.metadata import EntryPoint

    for value in ("common.core.coupling:PaperScheme", "os.path:join", "os:path.join", "json",
                  "common.hal.simulated:BACKEND [extra]"):
        assert load(value) is EntryPoint(name="x", value=value, group="g").load()
