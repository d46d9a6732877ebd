"""Device backends as plug-ins (common.hal.backends): this package registers its own through the
entry points ``omni_teleop.devices``, and a backend defined outside it, in one module plus one
entry point, is chosen, configured and built by the settings as the built-in ones are."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from common.hal import backends

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.integration

TOY = '''
"""A backend of this test's own: a device that holds still, with one setting."""
from typing import Annotated
import msgspec
from common.hal.backends import DeviceBackend
from common.hal.device import Device, JointReading, Status


class ToySettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    hold_deg: Annotated[float, msgspec.Meta(le=90.0)] = 10.0
    torque_limit: tuple[float, float, float] = (0.35, 0.35, 0.35)


class ToyDevice(Device):
    def __init__(self, hold):
        super().__init__((0.35, 0.35, 0.35))
        self.hold = hold

    def read(self, now):
        return JointReading(now, (0.0, self.hold, self.hold), Status.OK)

    def write(self, tau, now):
        self.applied, status = self.saturate(tau)
        return status


class ToyBackend(DeviceBackend):
    name = "toy"
    settings_schema = ToySettings

    def build(self, settings, side, scenario, t0):
        import math
        return ToyDevice(math.radians(settings.hold_deg))

    def device_class(self):
        return ToyDevice


BACKEND = ToyBackend()
'''

RUN = '''
import json, sys
from common.hal import backends
from common.settings import load_side_config
from common.settings.build import build_device
from common.settings.reader import ConfigError
out = {"names": list(backends.names())}
cfg = load_side_config(sys.argv[1], "slave")
dev = build_device(cfg, None)
dev.configure(); dev.activate()
out["device"] = type(dev).__name__
out["q"] = list(dev.read(0.0).q)
try:
    load_side_config(sys.argv[2], "slave")
except ConfigError as e:
    out["error"] = str(e)
print(json.dumps(out))
'''


def test_this_package_registers_its_backends_as_entry_points():
    assert set(backends.BUILTIN) == {"simulated", "openhaptics", "browser"}
    assert set(backends.names()) >= {"simulated", "openhaptics"}
    text = (ROOT / "pyproject.toml").read_text()
    for name, target in backends.BUILTIN.items():
        assert f'{name} = "{target}"' in text  # the metadata and the source-tree fallback agree
        assert backends.backend(name).name == name


def test_a_backend_of_one_module_and_one_entry_point_is_chosen_configured_and_built(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "toy_backend.py").write_text(TOY)
    dist = site / "toy_backend-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-backend\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[omni_teleop.devices]\ntoy = toy_backend:BACKEND\n")
    good, bad = tmp_path / "slave.yaml", tmp_path / "bad.yaml"
    good.write_text("device:\n  backend: toy\n  toy:\n    hold_deg: 30\n")
    bad.write_text("device:\n  backend: toy\n  toy:\n    hold_deg: 30\n    colour: red\n")
    r = subprocess.run([sys.executable, "-c", RUN, str(good), str(bad)], cwd=ROOT, capture_output=True, text=True,
                       env={"PYTHONPATH": f"{site}:{ROOT}", "PATH": "/usr/bin:/bin"}, timeout=60)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert {"simulated", "openhaptics", "toy"} <= set(out["names"])
    assert out["device"] == "ToyDevice" and out["q"][1] == pytest.approx(0.5235987755982988)
    assert str(bad) in out["error"] and "device.toy.colour" in out["error"]


def test_an_unknown_backend_is_refused_naming_the_registrys_choices(tmp_path):
    from common.settings import load_side_config
    from common.settings.reader import ConfigError
    cfg = tmp_path / "slave.yaml"
    cfg.write_text("device:\n  backend: nope\n")
    with pytest.raises(ConfigError) as e:
        load_side_config(cfg, "slave")
    assert "device.backend" in str(e.value) and "simulated" in str(e.value) and "openhaptics" in str(e.value)
