"""The simulator's ground truth is an optional capability of a backend (``Device.truth``, a
``GroundTruth``), not state of the device base class: hardware has none, a simulated device's
reads its plant, and a layer in front of a device (the clutch) passes on its inner device's."""

import math

import pytest

from common.hal.clutch import ClutchLayer
from common.hal.device import Device, GroundTruth, JointReading, Status
from common.hal.sim.environment import JointWall, Obstacles
from common.hal.sim.plant import SimulatedOmni

pytestmark = pytest.mark.unit
DT = 1.0 / 1600.0


class Encoders(Device):
    """A device that only reports its encoders, as hardware does."""

    def read(self, now):
        return JointReading(now, (0.0, 0.3, 0.3), Status.OK)

    def write(self, tau, now):
        self.applied, status = self.saturate(tau)
        return status


def test_the_device_base_declares_no_simulator_state():
    for name in ("contact_mask", "env_torque", "true_position", "operator_audit", "scene", "in_contact"):
        assert not hasattr(Device, name), name
    dev = Encoders((0.35, 0.35, 0.35))
    assert dev.truth is None
    assert ClutchLayer(dev).truth is None  # a layer cannot invent what its device does not know


def test_a_simulated_device_knows_its_truth_and_a_layer_passes_it_on():
    env = Obstacles([JointWall(joint=0, position=0.1, side="upper", stiffness=5.0, damping=0.05)])
    sim = SimulatedOmni(q0=(0.0, 0.5, 0.5), environment=env)
    sim.configure(), sim.activate()
    layer = ClutchLayer(sim)
    assert isinstance(sim.truth, GroundTruth) and layer.truth is sim.truth
    assert sim.truth.contact_mask() == 0 and sim.truth.scene()[0]["type"] == "joint_wall"
    for i in range(1, 3200):
        sim.write((0.1, 0.0, 0.0), i * DT)
        reading = sim.read(i * DT)
    truth = layer.truth
    # what the truth says is the plant's own state, not what the encoders read
    assert truth.contact_mask() == 1 and truth.true_position() == tuple(sim.q)
    assert truth.true_position() != reading.q  # the encoders quantize
    assert truth.env_torque()[0] < 0.0  # the wall pushes joint 1 back
    assert all(math.isnan(v) for v in truth.operator_audit())  # nobody holds this one
