"""Device profiles (``device.profile``): the identified arm's friction and gravity reach the
simulated plants, each arm its own, and config/scenarios/free_identified.yaml runs."""

import json
import math
import subprocess
import sys

import pytest

from common.hal.sim.profiles import PROFILES
from common.model.dynamics import OmniParameters
from common.settings import load_scenario, load_side_config
from common.settings.build import build_device
from daemons import ROOT

# the values of 0xemkey/4ChannelBiLateralTeleop@9362f4fb29345d756efb8ce53eef1e1171afc3eb,
# dob_logs/results/inertia_left.json and inertia_right.json ("b_visc", "c_coulomb_nm"), as read
LEFT = {"b": (0.06367205641770121, 0.01806396569206051, 0.011857761132608325),
        "c": (0.01605721662846601, 0.017194969371945583, 0.018896864433135138)}
RIGHT = {"b": (0.06767476072231221, 0.014231502507199945, 0.03690681190421933),
         "c": (0.012936385189512439, 0.024364308130943636, 0.014430319901311143)}
# gravity_left_minimal.json: (q, g_nm) at its 10 poses (shoulder and elbow)
POSES = [((0.3968, 0.8495), (0.0661, 0.0611)), ((0.7543, 1.0559), (0.0548, 0.0728)),
         ((0.7484, 1.2149), (0.0543, 0.0746)), ((1.3585, 1.4930), (0.0115, 0.0742)),
         ((0.6130, 1.3797), (0.0677, 0.0789)), ((0.5083, 0.6345), (0.0702, 0.0422)),
         ((0.7435, 1.1988), (0.0489, 0.0742)), ((0.2755, 1.0283), (0.0692, 0.0676)),
         ((0.4411, 1.1753), (0.0728, 0.0756)), ((0.1746, 0.7455), (0.0667, 0.0608))]


def test_the_identified_profile_gives_each_arm_its_friction_and_the_measured_gravity():
    sc = load_scenario("config/scenarios/free_identified.yaml")
    assert sc.model_error.profile == "identified"
    for role, arm in (("master", LEFT), ("slave", RIGHT)):
        dev = build_device(load_side_config(f"config/{role}.yaml", role), sc)
        assert dev.viscous == pytest.approx(arm["b"], rel=1e-3)
        assert dev.coulomb == pytest.approx(arm["c"], rel=1e-3)
        k = dev.plant.params.k
        # the plant's gravity against the 10 measured poses: a few mN*m, where the paper's misses by tens
        for (q2, q3), (g2, g3) in POSES:
            assert abs(k[7] * math.cos(q2) + k[9] * (q2 - math.pi / 2) - g2) < 0.01
            assert abs(k[8] * math.sin(q3) - g3) < 0.01
    paper = OmniParameters().k
    worst = max(abs(paper[7] * math.cos(q2) + paper[9] * (q2 - math.pi / 2) - g2) for (q2, _), (g2, _) in POSES)
    assert worst > 0.04
    assert "4ChannelBiLateralTeleop" in PROFILES["identified"].source and "9362f4fb" in PROFILES["identified"].source


def test_the_default_profile_is_the_simulated_omni_of_before():
    sc = load_scenario("config/scenarios/wall.yaml")
    assert sc.model_error.profile == "simulated"
    dev = build_device(load_side_config("config/slave.yaml", "slave"), sc)
    assert dev.viscous == (2e-4, 2e-4, 2e-4) and dev.coulomb == (3e-3, 3e-3, 3e-3)
    assert dev.plant.params.k == OmniParameters().k


@pytest.mark.slow
def test_free_identified_runs_and_reports_its_free_motion_errors(tmp_path):
    r = subprocess.run([sys.executable, "-m", "common.experiments.cli", "--scenario",
                        "config/scenarios/free_identified.yaml", "--mode", "virtual", "--no-figures",
                        "--out", str(tmp_path / "run")], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    free = [s["joints"][f"joint{j}"]["free"]["max_abs_deg"] for j in (1, 2, 3)]
    assert all(x is not None and x > 0.5 for x in free)  # measured, of the paper's order, not below a degree
