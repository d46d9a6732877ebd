"""Layer 1, the hardware-abstraction layer: the device interface and lifecycle every backend
implements (``device``), a registry that imports a backend only when it is asked for by
name, and the backends: ``sim`` (a simulated Phantom Omni and its environment) and
``openhaptics`` (libHD).  Imports only ``common.model``."""

# common.model's import runs compiled.install() before the group's modules here (device,
# sim.*) are imported: a stale compiled module never runs
from .. import model as _model  # noqa: F401

from .device import (BACKENDS, TRANSITIONS, Device, DeviceError, JointReading, Lifecycle, Status,
                     backend_class, make_device)

__all__ = ["BACKENDS", "TRANSITIONS", "Device", "DeviceError", "JointReading", "Lifecycle", "Status",
           "backend_class", "make_device"]
