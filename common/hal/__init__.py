"""Layer 1, the hardware-abstraction layer: the device interface and lifecycle every backend
implements (``device``), the registry of backend plug-ins (``backends``: the entry points
``omni_teleop.devices``, each backend imported only when it is asked for by name), and the
backends, each with its plug-in module (``simulated``, ``openhaptics_backend``): ``sim`` (a simulated Phantom Omni and its environment) and
``openhaptics`` (libHD).  Imports only ``common.model``."""

# common.model's import runs compiled.install() before the group's modules here (device,
# sim.*) are imported: a stale compiled module never runs
from .. import model as _model  # noqa: F401

from .backends import DeviceBackend, backend, backend_class, make_device, names
from .device import TRANSITIONS, Device, DeviceError, JointReading, Lifecycle, Status

__all__ = ["TRANSITIONS", "Device", "DeviceBackend", "DeviceError", "JointReading", "Lifecycle", "Status",
           "backend", "backend_class", "make_device", "names"]
