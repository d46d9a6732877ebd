"""teleop-plot as a user runs it: ``RUN.mcap --out DIR`` writes the figures into DIR (and
nothing beside the file), says what it reads (a bar on a terminal), and its help is whole."""

import os
import subprocess
import sys

import pytest

from daemons import ROOT, run_on_a_terminal

pytestmark = pytest.mark.integration
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plot")
    scenario = tmp / "short.yaml"
    scenario.write_text((ROOT / "config/scenarios/paper.yaml").read_text().replace("duration_s: 45", "duration_s: 3"))
    rec = tmp / "rec" / "run.mcap"
    rec.parent.mkdir()
    r = subprocess.run([sys.executable, "-m", "common.experiments.cli", "--scenario", str(scenario), "--out",
                        str(tmp / "run"), "--no-figures", "--record", str(rec)], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return rec


def test_plot_of_an_mcap_writes_into_out(recording, tmp_path):
    out = tmp_path / "figs" / "here"
    r = subprocess.run([sys.executable, "-m", "common.experiments.plot", str(recording), "--out", str(out)],
                       cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(out / f"joint{j}.png") for j in (1, 2, 3)]
    assert all((out / f"joint{j}.png").stat().st_size > 10_000 for j in (1, 2, 3))
    assert not list(recording.parent.glob("*.png"))  # nothing written beside the recording
    assert f"reading {recording}" in r.stderr  # in a pipe: one line, with the messages to read


def test_plot_shows_a_bar_on_a_terminal(recording, tmp_path):
    code, text = run_on_a_terminal([sys.executable, "-m", "common.experiments.plot", str(recording),
                                    "--out", str(tmp_path)], timeout=120)
    assert code == 0, text
    assert "reading run.mcap" in text and "msg" in text and "100%" in text


def test_plot_help_is_whole():
    r = subprocess.run([sys.executable, "-m", "common.experiments.plot", "--help"], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    assert "--out DIR" in r.stdout and "MCAP recording (into the directory of the file, or --out DIR)." in \
        " ".join(r.stdout.split())
