"""The OpenHaptics binding, for real, against a fake libHD compiled here with gcc."""

import ctypes
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from common.hal.device import DeviceError, Lifecycle, Status, make_device
from common.hal.openhaptics import (HD_CALIBRATION_NEEDS_MANUAL_INPUT, HD_CALIBRATION_NEEDS_UPDATE,
                                HD_CALIBRATION_OK, OpenHapticsOmni)

SRC = Path(__file__).parent / "fake_hd" / "fake_hd.c"


@pytest.fixture(scope="session")
def libpath(tmp_path_factory):
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        pytest.skip("needs a C compiler (gcc) to build the fake libHD")
    out = tmp_path_factory.mktemp("fakehd") / "libHD.so"
    subprocess.run([gcc, "-shared", "-fPIC", "-pthread", "-O1", "-Wall", "-o", str(out), str(SRC)], check=True)
    return str(out)


@pytest.fixture
def fake(libpath):
    lib = ctypes.CDLL(libpath)
    lib.fakehd_log.restype = ctypes.c_char_p
    lib.fakehd_frames.restype = ctypes.c_long
    lib.fakehd_violations.restype = ctypes.c_long
    lib.fakehd_torque_while_disabled.restype = ctypes.c_long
    lib.fakehd_reset(0, HD_CALIBRATION_OK, -1)
    yield lib
    lib.fakehd_reset(0, HD_CALIBRATION_OK, -1)


def torques(fake):
    s, a = (ctypes.c_double * 3)(), (ctypes.c_double * 3)()
    fake.fakehd_torque(s, a)
    return list(s), list(a)


def wait_frames(fake, n=20, timeout=5.0):
    start = fake.fakehd_frames()
    deadline = time.monotonic() + timeout
    while fake.fakehd_frames() < start + n:
        if time.monotonic() > deadline:
            raise AssertionError("the fake scheduler did not run")
        time.sleep(0.002)


def test_missing_library_gives_one_clear_error(monkeypatch):
    monkeypatch.delenv("TELEOP_LIBHD", raising=False)
    with pytest.raises(DeviceError) as exc:
        make_device("openhaptics", library="/nonexistent/libHD.so")
    msg = str(exc.value)
    assert "OpenHaptics" in msg and "libHD" in msg
    assert "device.openhaptics.library" in msg and "TELEOP_LIBHD" in msg
    assert "\n" not in msg


def test_library_found_through_the_environment_variable(monkeypatch, libpath, fake):
    monkeypatch.setenv("TELEOP_LIBHD", libpath)
    dev = OpenHapticsOmni()
    assert dev.hd.path == libpath


def test_lifecycle_call_order_units_and_frame_discipline(libpath, fake):
    fake.fakehd_set_angles(ctypes.c_double(0.1), ctypes.c_double(0.5), ctypes.c_double(0.4))
    dev = OpenHapticsOmni(library=libpath, torque_limit=(0.35, 0.35, 0.35))
    dev.configure()
    assert dev.state is Lifecycle.INACTIVE
    wait_frames(fake)
    r = dev.read(0.0)
    assert r.q == pytest.approx((0.1, 0.5, 0.4)) and r.status is Status.NOT_ACTIVE
    assert dev.write((0.1, 0.1, 0.1), 0.0) is Status.NOT_ACTIVE
    wait_frames(fake)
    assert torques(fake)[1] == [0.0, 0.0, 0.0]
    dev.activate()
    assert fake.fakehd_force_enabled() == 1
    assert dev.write((0.1, -0.2, 0.05), 0.0) is Status.OK
    wait_frames(fake)
    set_, applied = torques(fake)
    assert applied == pytest.approx([100.0, -200.0, 50.0])  # mN*m at the device edge
    assert dev.read(0.0).status is Status.OK
    assert dev.write((1.0, 0.0, 0.0), 0.0) is Status.SATURATED
    wait_frames(fake)
    assert torques(fake)[1][0] == pytest.approx(350.0)
    assert dev.write((float("nan"), 0.0, 0.0), 0.0) is Status.REJECTED
    wait_frames(fake)
    assert torques(fake)[1] == [0.0, 0.0, 0.0]
    dev.deactivate()
    assert fake.fakehd_force_enabled() == 0
    dev.shutdown()
    assert fake.fakehd_initialized() == 0
    assert fake.fakehd_violations() == 0
    assert fake.fakehd_torque_while_disabled() == 0
    log = fake.fakehd_log().decode().strip(",").split(",")
    assert log == ["hdInitDevice", "hdCheckCalibration", "hdScheduleAsynchronous", "hdStartScheduler",
                   "hdEnable", "hdDisable", "hdDisable", "hdStopScheduler", "hdUnschedule", "hdDisableDevice"]


def test_init_failure_names_the_hd_error(libpath, fake):
    fake.fakehd_reset(1, HD_CALIBRATION_OK, -1)
    dev = OpenHapticsOmni(library=libpath)
    with pytest.raises(DeviceError, match="HD_DEVICE_FAULT"):
        dev.configure()
    assert dev.state is Lifecycle.UNCONFIGURED


def test_uncalibrated_device_is_refused_and_released(libpath, fake):
    fake.fakehd_reset(0, HD_CALIBRATION_NEEDS_MANUAL_INPUT, -1)
    dev = OpenHapticsOmni(library=libpath)
    with pytest.raises(DeviceError, match="not calibrated"):
        dev.configure()
    assert fake.fakehd_initialized() == 0


def test_calibration_update_is_applied(libpath, fake):
    fake.fakehd_reset(0, HD_CALIBRATION_NEEDS_UPDATE, -1)
    dev = OpenHapticsOmni(library=libpath)
    dev.configure()
    assert "hdUpdateCalibration" in fake.fakehd_log().decode()
    dev.shutdown()


def test_servo_failure_faults_the_device_and_zeroes_torque(libpath, fake):
    fake.fakehd_reset(0, HD_CALIBRATION_OK, 30)  # hdBeginFrame fails after 30 frames
    dev = OpenHapticsOmni(library=libpath)
    dev.configure()
    dev.activate()
    dev.write((0.1, 0.1, 0.1), 0.0)
    deadline = time.monotonic() + 5
    while dev.read(0.0).status is not Status.FAULT:
        assert time.monotonic() < deadline, "the servo error never surfaced"
        time.sleep(0.005)
    assert "HD_COMM_ERROR" in dev.fault_reason
    assert dev.write((0.1, 0.1, 0.1), 0.0) is Status.FAULT
    dev.deactivate()
    dev.shutdown()
    assert fake.fakehd_initialized() == 0


def _openhaptics_config(tmp_path, library=None):
    text = Path("config/slave.yaml").read_text().replace("backend: simulated", "backend: openhaptics")
    if library is not None:
        text = text.replace("library: null", f"library: {library}")
    cfg = tmp_path / "slave_oh.yaml"
    cfg.write_text(text)
    return cfg


@pytest.mark.integration
def test_the_slave_daemon_drives_the_openhaptics_backend(tmp_path, libpath):
    import json
    import os
    import sys
    cfg = _openhaptics_config(tmp_path, libpath)
    r = subprocess.run([sys.executable, "-m", "slave", "--config", str(cfg), "--duration", "1.5",
                        "--listen", "127.0.0.1:47951", "--peer", "127.0.0.1:47952",
                        "--record", str(tmp_path / "s.csv"), "--summary-json", str(tmp_path / "s.json")],
                       capture_output=True, text=True, timeout=60, cwd=Path(__file__).parent.parent,
                       env=dict(os.environ, PYTHONPATH=str(Path(__file__).parent.parent)))
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["device"] == "openhaptics" and s["exit_reason"] == "duration" and s["ticks"] > 1000
    rows = (tmp_path / "s.csv").read_text().splitlines()
    header = rows[0].split(",")
    last = dict(zip(header, rows[-1].split(",")))
    assert float(last["q_s1"]) == pytest.approx(0.1) and float(last["q_s3"]) == pytest.approx(0.3)  # the fake's angles


@pytest.mark.integration
def test_a_daemon_without_the_library_exits_2_with_one_line(tmp_path, monkeypatch):
    import os
    import sys
    monkeypatch.delenv("TELEOP_LIBHD", raising=False)
    cfg = _openhaptics_config(tmp_path, "/nonexistent/libHD.so")
    r = subprocess.run([sys.executable, "-m", "slave", "--config", str(cfg), "--duration", "1"],
                       capture_output=True, text=True, timeout=60, cwd=Path(__file__).parent.parent,
                       env=dict(os.environ, PYTHONPATH=str(Path(__file__).parent.parent)))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "libHD" in lines[0] and "TELEOP_LIBHD" in lines[0] and "Traceback" not in r.stderr
