"""The device backends as plug-ins: the entry-point group ``omni_teleop.devices`` and the base class.

A backend is one module holding a ``DeviceBackend`` (its name, its settings schema, how it
builds its device from them) and one entry point naming it, after python-can's backends::

    [project.entry-points."omni_teleop.devices"]
    simulated = "common.hal.simulated:BACKEND"

Every registered backend's section of a side's YAML (``device.<name>``) is converted by the
settings into its own schema (``settings_schema``: a frozen msgspec Struct that refuses unknown
keys, its bounds in ``Meta``; the hal's one use of the settings' library) and the choices of ``device.backend`` are the registry's names, so that a
new backend touches no central file.  The plug-in modules stay light: the device class, and
whatever binding it needs (libHD's, for openhaptics), is imported only when the backend is
chosen.  This package's own backends are also known without its metadata installed (a
source tree on PYTHONPATH), by the same names (``BUILTIN``), and found without reading the
entry points at all: scanning every installed distribution (``common.model.entry_points``)
is paid only when a name outside this package is asked for.
"""

from __future__ import annotations

from typing import Any, Mapping

from ..model.entry_points import entry_points, load
from .device import Device, DeviceError, Vec3

GROUP = "omni_teleop.devices"
BUILTIN = {"simulated": "common.hal.simulated:BACKEND", "openhaptics": "common.hal.openhaptics_backend:BACKEND",
           "browser": "common.hal.browser_backend:BACKEND"}
"""This package's own entry points (pyproject.toml), for a tree run without its metadata installed."""

MAX_TORQUE = 1.0
"""N*m per joint, the most a backend's torque_limit may say: over twice what a Phantom Omni's
motors give (about 0.45)."""

_FOUND: dict[str, str] = {}


class DeviceBackend:
    """What a backend tells the settings and the side's builder."""

    name = ""

    settings_schema: type | None = None
    """The backend's settings (None: it has none, and ``device.<name>`` must be empty): a ``msgspec.Struct`` (``frozen=True, forbid_unknown_fields=True``)
    whose fields are the keys of ``device.<name>``, each with its default and bounds
    (``Annotated[float, msgspec.Meta(gt=0, le=1.0)]``); the settings convert the section into it
    strictly, so an unknown key, a wrong type or a value out of bounds is one line naming the
    file and ``device.<name>.<key>``.  A check msgspec cannot state: its ``__post_init__``,
    raising ValueError("KEY: what is wrong") (the error then names ``device.<name>.KEY``)."""

    roles: tuple[str, ...] = ("master", "slave")
    """The sides it can be (``browser``: a master only)."""

    def torque_limit(self, settings: Any, devices: Mapping[str, Any]) -> Vec3:
        """The joints' torque limits in these settings, N*m (the gains are checked against
        them); ``devices``: every backend's settings, for one that runs on another's plant."""
        return settings.torque_limit

    def build(self, settings: Any, side: Any, scenario: Any, t0: float) -> Device:
        """The device, unconfigured, for one side (``side``: its SideConfig, for role, rate and
        model; ``scenario``: the scenario or None, for a backend that hosts an environment)."""
        raise NotImplementedError

    def device_class(self) -> type[Device]:
        """The device class, imported now (``make_device``)."""
        raise NotImplementedError


def parse_hostport(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (an IPv6 host in brackets or not) as (host, port 1..65535); ValueError if not
    (the settings' check of an address, a backend's and the network's)."""
    if ":" not in text:
        raise ValueError(f"must be HOST:PORT, got {text!r}")
    host, _, port = text.rpartition(":")
    host = host.strip("[]")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"port must be an integer, got {port!r}") from None
    if not 0 < p < 65536:
        raise ValueError(f"port must be 1..65535, got {p}")
    if not host:
        raise ValueError("host is empty")
    return host, p


def registered() -> dict[str, str]:
    """Backend name -> ``module:attribute`` of its plug-in, from the entry points (nothing imported)."""
    if not _FOUND:
        _FOUND.update(entry_points(GROUP))
        _FOUND.update(BUILTIN)  # this package's names are its own
    return dict(_FOUND)


def names(wanted: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The choices of ``device.backend``: every registered backend; where all of ``wanted``
    are this package's own, just those (the entry points unread)."""
    if wanted and all(w in BUILTIN for w in wanted):
        return tuple(sorted(BUILTIN))
    return tuple(sorted(registered()))


def backend(name: str) -> DeviceBackend:
    try:
        target = BUILTIN[name] if name in BUILTIN else registered()[name]
    except KeyError:
        raise DeviceError(f"unknown device backend {name!r}; known: {', '.join(names())}") from None
    return load(target)


def backend_class(name: str) -> type[Device]:
    return backend(name).device_class()


def make_device(name: str, **kwargs: Any) -> Device:
    return backend_class(name)(**kwargs)
