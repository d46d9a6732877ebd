"""``teleop-doctor``: bring-up checks of a real Phantom Omni / Touch through OpenHaptics.

It never enables force output: every check runs with zero torque.  In order, each printed
as ``ok``, ``note`` or ``FAIL`` with what to fix:

1. the HD library: every place it is looked for (``--library``, the config key
   ``device.openhaptics.library``, ``$TELEOP_LIBHD``, the loader's ``libHD.so``, the
   versioned ``libHD.so.3*``), which one loads;
2. the compiled servo callback (``common.hal._hdservo``);
3. the device opened by name: the configured one, else HD_DEFAULT_DEVICE, "Default
   Device", "Default PHANToM"; model, vendor, driver, serial;
4. the device nodes (``/dev/ttyACM*`` for a Touch, ``/dev/fw*`` for a FireWire Omni):
   owner, mode, whether this user can open them (root, or a udev rule);
5. calibration: style and state, checked and updated by the running servo loop;
6. the servo rate measured over ``--rate-s`` (libHD runs it at 1 kHz) and the slowest callback;
7. the live joint angles in the model's convention for ``--live-s``;
8. every HD error seen, decoded with ``hdGetErrorString``.

Exit 0: ready; 1: something to fix (listed at the end); 2: bad command line or config.
"""

from __future__ import annotations

import argparse
import glob
import logging
import math
import os
import stat
import sys
import time

from ..hal import hdapi
from ..hal.device import DeviceError
from ..settings.reader import ConfigError
from .interrupts import quits_cleanly

EXIT_OK, EXIT_PROBLEMS, EXIT_USAGE = 0, 1, 2
NODE_GLOBS = ("/dev/ttyACM*", "/dev/fw*")
MIN_RATE_HZ = 900.0


class Report:
    def __init__(self, out=sys.stdout) -> None:
        self.out = out
        self.problems: list[str] = []

    def ok(self, what: str) -> None:
        print(f"ok    {what}", file=self.out, flush=True)

    def note(self, what: str) -> None:
        print(f"note  {what}", file=self.out, flush=True)

    def fail(self, what: str, fix: str) -> None:
        print(f"FAIL  {what}\n      fix: {fix}", file=self.out, flush=True)
        self.problems.append(what)  # the recap names each problem; its fix is printed once, above


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="teleop-doctor", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", help="a side's YAML (config/slave.yaml): its device.openhaptics section is used")
    p.add_argument("--library", help="path to libHD.so (over the config key and $TELEOP_LIBHD)")
    p.add_argument("--device", help="HD device name to open (default: HD_DEFAULT_DEVICE, then the default names)")
    p.add_argument("--rate-s", type=float, default=2.0, help="measure the servo rate over S seconds (default 2)")
    p.add_argument("--live-s", type=float, default=3.0, help="print live joint angles for S seconds (default 3)")
    p.add_argument("--calibration-timeout-s", type=float, default=10.0,
                   help="wait this long for calibration (stylus in the inkwell; default 10)")
    p.add_argument("--log-level", default="WARNING", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return p


def _settings(args):
    if not args.config:
        from ..settings.side import OpenHapticsSettings
        return OpenHapticsSettings()
    from ..settings.side import load_side_config
    return load_side_config(args.config, "slave").openhaptics


def check_library(rep: Report, path: str | None) -> hdapi.HDLibrary | None:
    tried = hdapi.library_candidates(path)
    try:
        lib = hdapi.HDLibrary(path)
    except DeviceError as exc:
        cause = str(exc).split("; install", 1)[0]  # the library's own advice is the fix line's, said once
        rep.fail(f"HD library: {cause}", f"install OpenHaptics, or give its libHD.so with --library, the config key "
                 f"{hdapi.CONFIG_KEY} or {hdapi.ENV_LIBRARY} (looked for: {', '.join(tried)})")
        return None
    rep.ok(f"HD library {lib.path} (looked for: {', '.join(tried)})")
    return lib


def check_servo_callback(rep: Report) -> bool:
    """The compiled servo callback (common/hal/_hdservo.c), which the openhaptics backend needs."""
    import importlib
    try:
        mod = importlib.import_module("common.hal._hdservo")
    except ImportError as exc:
        rep.fail(f"servo callback common.hal._hdservo not built ({exc})",
                 "install the project where a C compiler is (make, or pip install -e .)")
        return False
    rep.ok(f"servo callback compiled ({getattr(mod, '__file__', 'common.hal._hdservo')})")
    return True


def check_nodes(rep: Report) -> None:
    nodes = sorted(n for pattern in NODE_GLOBS for n in glob.glob(pattern))
    if not nodes:
        rep.note("no /dev/ttyACM* (Touch) or /dev/fw* (FireWire Omni) device node here; the library opened "
                 "the device by its own means, or the device is not plugged in")
        return
    for node in nodes:
        st = os.stat(node)
        usable = os.access(node, os.R_OK | os.W_OK)
        desc = f"{node}: mode {stat.filemode(st.st_mode)}, uid {st.st_uid}, gid {st.st_gid}"
        if usable:
            rep.ok(desc + (" (root)" if os.geteuid() == 0 else " (this user can open it)"))
        else:
            rep.fail(desc + ": this user cannot open it",
                     f"run as root, or add a udev rule, e.g. KERNEL==\"{os.path.basename(node).rstrip('0123456789')}*\", "
                     "MODE=\"0666\" in /etc/udev/rules.d/99-haptic.rules, then replug")


def open_device(rep: Report, settings, args, log):
    from ..hal.openhaptics import JointMap, OpenHapticsOmni
    names = [args.device] if args.device else ([settings.device_name] if settings.device_name else
                                               list(hdapi.DEVICE_NAMES))
    jm = JointMap(settings.joint_sign, settings.joint_offset, settings.elbow)
    for name in names:
        shown = "HD_DEFAULT_DEVICE" if name is None else repr(name)
        try:
            dev = OpenHapticsOmni(library=args.library or settings.library, device_name=name,
                                  torque_limit=settings.torque_limit, joint_map=jm,
                                  calibration_timeout_s=args.calibration_timeout_s, log=log)
        except DeviceError as exc:
            rep.fail(f"servo callback: {exc}", "install the project where a C compiler is (pip install -e .)")
            return None
        try:
            dev.configure()
        except hdapi.HDError as exc:
            if exc.function == "hdInitDevice":
                rep.note(f"device {shown}: {exc}")
                continue
            rep.fail(f"device {shown}: {exc}", "see the HD error above; unplug and replug the device, check its "
                     "configuration with the vendor's Touch_Setup / PHANToM Configuration")
            return None
        except DeviceError as exc:
            style = hdapi.STYLE_NAMES.get(dev.calibration_style, "unknown")
            rep.fail(f"device {shown} opened, then: {exc} (calibration style {style})",
                     "put the stylus in the inkwell (Omni/Touch) and run teleop-doctor again"
                     if "calibrat" in str(exc) else "see the message")
            return None
        hd = dev.hd
        rep.ok(f"device {shown}: {hd.get_string(hdapi.HD_DEVICE_MODEL_TYPE)}, vendor "
               f"{hd.get_string(hdapi.HD_DEVICE_VENDOR)}, driver {hd.get_string(hdapi.HD_DEVICE_DRIVER_VERSION)}, "
               f"serial {hd.get_string(hdapi.HD_DEVICE_SERIAL_NUMBER)}")
        rep.ok(f"calibration: {hdapi.CALIBRATION_NAMES.get(dev.calibration, hex(dev.calibration or 0))}, "
               f"style {hdapi.STYLE_NAMES.get(dev.calibration_style, 'unknown')}")
        return dev
    rep.fail("no device opened by any name tried", "plug the device in, check it with the vendor's Touch_Setup, "
             "and name it with --device or device.openhaptics.device_name")
    return None


def measure(rep: Report, dev, rate_s: float, live_s: float) -> None:
    s0, t0 = dev.servo.stats()["ticks"], time.monotonic()
    time.sleep(rate_s)
    st = dev.servo_stats()
    rate = (st["ticks"] - s0) / (time.monotonic() - t0)
    line = f"servo rate {rate:.0f} Hz over {rate_s:g} s, slowest callback {st['max_callback_s'] * 1e6:.0f} us"
    if rate >= MIN_RATE_HZ:
        rep.ok(line)
    else:
        rep.fail(line, "libHD runs the servo loop at 1 kHz: another program may hold the device, or the machine is "
                 "overloaded; close other haptic programs")
    end = time.monotonic() + live_s
    while time.monotonic() < end:
        r = dev.read(time.monotonic())
        deg = ", ".join(f"{math.degrees(v):7.2f}" for v in r.q)
        print(f"      joints (model convention, deg): {deg}", flush=True)
        time.sleep(0.2)
    st = dev.servo_stats()
    seen = {c: n for c, n in st["force_errors"].items() if n}
    for code, n in seen.items():
        rep.note(f"HD error {hdapi.error_name(code)} x{n}: {dev.hd.error_string(code)} (libHD recovers)")
    if st["fatal"]:
        rep.fail(f"HD error {hdapi.error_name(st['fatal'])}: {dev.hd.error_string(st['fatal'])}",
                 "a communication or scheduler error: check the cable and that no other program uses the device")
    if st["usage_errors"]:
        rep.fail(f"{st['usage_errors']} API usage errors, last {hdapi.error_name(st['last_error'])}: "
                 f"{dev.hd.error_string(st['last_error'])}", "a bug of this project: please report it")
    if not seen and not st["fatal"] and not st["usage_errors"]:
        rep.ok("no HD error")


@quits_cleanly("teleop-doctor")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=getattr(logging, args.log_level), format="%(levelname)s %(message)s")
    for flag in ("rate_s", "live_s", "calibration_timeout_s"):
        v = getattr(args, flag)
        if not (math.isfinite(v) and v >= 0):
            print(f"teleop-doctor: --{flag.replace('_', '-')}: must be a non-negative number, got {v}", file=sys.stderr)
            return EXIT_USAGE
    try:
        settings = _settings(args)
    except ConfigError as exc:
        print(f"teleop-doctor: {exc}", file=sys.stderr)
        return EXIT_USAGE
    rep = Report()
    log = logging.getLogger("teleop.doctor")
    lib = check_library(rep, args.library or settings.library)
    check_servo_callback(rep)
    check_nodes(rep)
    dev = open_device(rep, settings, args, log) if lib is not None else None
    if dev is not None:
        try:
            measure(rep, dev, args.rate_s, args.live_s)
        finally:
            try:
                dev.shutdown()
                rep.ok("device released (scheduler stopped, callback unscheduled, device disabled)")
            except DeviceError as exc:
                rep.fail(f"releasing the device: {exc}", "unplug and replug the device")
    if rep.problems:
        print(f"\n{len(rep.problems)} to fix:", *(f"  - {p}" for p in rep.problems), sep="\n")
        return EXIT_PROBLEMS
    print("\nready: the device can be used with device.backend: openhaptics")
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
