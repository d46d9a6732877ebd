"""The OpenHaptics backend, for real, against the fake libHD of tests/fake_hd (its own
behaviour is held to libHD's documented semantics in test_fake_hd.py)."""

import json
import math
import os
import subprocess
import sys
import time

import pytest

import fakehd
from daemons import ROOT, free_udp_port, read_csv
from fakehd import Fake
from common.hal import hdapi
from common.hal.backends import make_device
from common.hal.device import DeviceError, Lifecycle, Status
from common.hal.openhaptics import JointMap, OpenHapticsOmni


@pytest.fixture(scope="session")
def libpath():
    path = fakehd.build()
    if path is None:
        pytest.skip("needs a C compiler (gcc) to build the fake libHD")
    return path


@pytest.fixture
def fake(libpath):
    f = Fake(libpath)
    f.reset()
    yield f
    f.reset()


def device(libpath, **kw):
    kw.setdefault("calibration_timeout_s", 5.0)
    return OpenHapticsOmni(library=libpath, **kw)


def wait_until(pred, timeout=5.0, what="condition"):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.002)


def drive(dev, seconds, tau=(0.0, 0.0, 0.0)):
    """The control loop: read and write at about 1.6 kHz on this thread."""
    end = time.monotonic() + seconds
    statuses = set()
    while time.monotonic() < end:
        now = time.monotonic()
        statuses.add(dev.read(now).status)
        dev.write(tau, now)
        time.sleep(0.0006)
    return statuses


def test_missing_library_gives_one_clear_error(monkeypatch):
    monkeypatch.delenv("TELEOP_LIBHD", raising=False)
    with pytest.raises(DeviceError) as exc:
        make_device("openhaptics", library="/nonexistent/libHD.so")
    msg = str(exc.value)
    assert "OpenHaptics" in msg and "libHD" in msg and "\n" not in msg
    assert "device.openhaptics.library" in msg and "TELEOP_LIBHD" in msg


def test_library_found_through_the_environment_variable(monkeypatch, libpath, fake):
    monkeypatch.setenv("TELEOP_LIBHD", libpath)
    assert OpenHapticsOmni().hd.path == libpath


def test_without_the_compiled_servo_callback_the_backend_says_so(monkeypatch, libpath):
    monkeypatch.setitem(sys.modules, "common.hal._hdservo", None)  # import fails as if never built
    with pytest.raises(DeviceError, match="_hdservo.*C compiler"):
        OpenHapticsOmni(library=libpath)


def test_lifecycle_units_joint_map_and_clipping(libpath, fake):
    fake.hold_angles(0.1, 0.5, 0.4)
    dev = device(libpath, joint_map=JointMap(sign=(-1.0, 1.0, 1.0), offset=(0.0, 0.0, 0.1), elbow="relative"))
    dev.configure()
    assert dev.state is Lifecycle.INACTIVE and dev.calibration == hdapi.HD_CALIBRATION_OK
    fake.hold_angles(0.1, 0.5, 0.4)
    fake.wait_ticks(3)
    r = dev.read(time.monotonic())
    # waist negated, elbow relative -> absolute (0.4 + 0.5), plus its offset
    assert r.q[0] == pytest.approx(-0.1, abs=1e-3) and r.q[2] == pytest.approx(1.0, abs=5e-3)
    assert r.status is Status.NOT_ACTIVE
    assert dev.write((0.1, 0.1, 0.1), time.monotonic()) is Status.NOT_ACTIVE
    fake.wait_ticks(3)
    assert fake.torques()[1] == [0, 0, 0] and fake.counter("force_enabled") == 0
    dev.activate()
    assert dev.write((0.1, -0.2, 0.05), time.monotonic()) is Status.OK
    fake.wait_ticks(5)
    # mN*m at the device edge; tau_device = E^T (sign * tau): (-100, -200 + 50, 50)
    assert fake.torques()[1] == pytest.approx([-100.0, -150.0, 50.0])
    assert fake.counter("force_enabled") == 1
    assert dev.write((1.0, 0.0, 0.0), time.monotonic()) is Status.SATURATED
    assert dev.applied == (0.35, 0.0, 0.0)  # the trace records the torque after clipping
    fake.wait_ticks(5)
    assert fake.torques()[1][0] == pytest.approx(-350.0)
    assert dev.write((math.nan, 0.0, 0.0), time.monotonic()) is Status.REJECTED
    fake.wait_ticks(5)
    assert fake.torques()[1] == [0, 0, 0]
    dev.deactivate()
    fake.wait_ticks(5)
    assert fake.counter("force_enabled") == 0
    dev.shutdown()
    assert fake.released() and fake.counter("violations") == 0, fake.violations()
    assert fake.counter("torque_while_disabled") == 0


def test_the_servo_callback_needs_no_gil(libpath, fake):
    """The servo keeps its rate and its callback stays short while Python holds the GIL."""
    dev = device(libpath)
    dev.configure()
    dev.activate()
    dev.write((0.01, 0.01, 0.01), time.monotonic())
    t0, n0 = time.monotonic(), fake.counter("ticks")
    x = 0
    while time.monotonic() - t0 < 0.5:  # pure Python: the GIL is never released
        x += 1
    ticks = fake.counter("ticks") - n0
    dev.shutdown()
    # a ctypes callback waits for the GIL each tick (it got about one tick per 5 ms switch
    # interval); this one is not held by it
    assert ticks > 0.6 * 500, ticks
    assert fake.counter("max_callback_ns") < 1_000_000


def test_local_watchdog_ramps_the_torque_to_zero_when_python_stops(libpath, fake):
    dev = device(libpath, watchdog_ms=20.0, ramp_ms=80.0)
    dev.configure()
    dev.activate()
    t_cmd = time.monotonic()
    dev.write((0.2, 0.2, 0.2), t_cmd)
    wait_until(lambda: fake.torques()[1][0] != 0.0, what="force output on")  # at the next frame
    samples = []
    while time.monotonic() - t_cmd < 0.2:  # the control loop has stopped writing
        samples.append((time.monotonic() - t_cmd, fake.torques()[1][0]))
        time.sleep(0.001)
    dev.shutdown()
    early = [u for t, u in samples if t < 0.015]  # (none if this thread was held that long: a loaded machine)
    late = [u for t, u in samples if t > 0.11]
    assert all(u == pytest.approx(200.0) for u in early)
    assert late and all(u == 0.0 for u in late)
    values = [u for _, u in samples]
    assert all(b <= a + 1e-9 for a, b in zip(values, values[1:]))  # a ramp, never back up
    assert any(0 < u < 200 for u in values)  # ramped, not cut


@pytest.mark.parametrize("code,count", [(fakehd.HD_EXCEEDED_MAX_VELOCITY, 1), (fakehd.HD_WARM_MOTORS, 5)])
def test_device_errors_are_recovered_and_the_torque_restarts_from_zero(libpath, fake, code, count):
    dev = device(libpath, recover_ms=400.0)  # long enough to be seen from this thread on a loaded machine
    dev.configure()
    dev.activate()
    tick = fake.counter("ticks")
    fake.inject(code, tick + 300, count)
    statuses = drive(dev, 0.3, tau=(0.1, 0.1, 0.1))
    wait_until(lambda: dev.servo_stats()["force_errors"][code] >= 1, what="the error to reach the servo")
    after = fake.torques()[1][0]
    statuses |= drive(dev, 0.6, tau=(0.1, 0.1, 0.1))
    st = dev.servo_stats()
    final = fake.torques()[1][0]
    dev.shutdown()
    assert Status.FAULT not in statuses and dev.last_fault is None
    assert st["force_errors"][code] == count and st["fatal"] == 0
    assert after < 100.0 and final == pytest.approx(100.0)  # dipped to zero, then back
    assert fake.counter("torque_frames") >= 0.95 * fake.counter("ticks")
    assert fake.released() and fake.counter("violations") == 0, fake.violations()


def test_a_communication_error_is_fatal_zero_torque_and_a_clear_reason(libpath, fake):
    dev = device(libpath)
    dev.configure()
    dev.activate()
    fake.inject(fakehd.HD_COMM_ERROR, fake.counter("ticks") + 50, 1)
    end = time.monotonic() + 5
    while dev.read(time.monotonic()).status is not Status.FAULT:
        dev.write((0.1, 0.1, 0.1), time.monotonic())
        assert time.monotonic() < end, "the fatal error never surfaced"
        time.sleep(0.001)
    assert "HD_COMM_ERROR" in dev.fault_reason
    assert dev.write((0.1, 0.1, 0.1), time.monotonic()) is Status.FAULT
    fake.wait_ticks(5)
    assert fake.torques()[1] == [0, 0, 0]
    dev.deactivate()
    dev.shutdown()
    assert fake.released() and fake.counter("violations") == 0, fake.violations()


@pytest.mark.parametrize("initial,ticks", [(fakehd.HD_CALIBRATION_NEEDS_UPDATE, 400),
                                           (fakehd.HD_CALIBRATION_NEEDS_MANUAL_INPUT, 400)])
def test_calibration_is_done_by_the_running_servo_loop(libpath, fake, initial, ticks, caplog):
    fake.configure(0, initial, ticks)
    dev = device(libpath)
    with caplog.at_level("INFO"):
        dev.configure()
    assert dev.calibration == hdapi.HD_CALIBRATION_OK and fake.counter("calibration") == hdapi.HD_CALIBRATION_OK
    assert fake.counter("ticks") >= ticks
    told = [r for r in caplog.records if "stylus in the inkwell" in r.getMessage()]
    assert len(told) == (1 if initial == fakehd.HD_CALIBRATION_NEEDS_MANUAL_INPUT else 0)
    dev.shutdown()
    assert fake.released() and fake.counter("violations") == 0, fake.violations()


def test_calibration_that_never_comes_is_one_clear_error_and_everything_is_released(libpath, fake):
    fake.configure(0, fakehd.HD_CALIBRATION_NEEDS_MANUAL_INPUT, 10 ** 9)
    dev = device(libpath, calibration_timeout_s=0.3)
    with pytest.raises(DeviceError, match="inkwell") as exc:
        dev.configure()
    assert "\n" not in str(exc.value)
    assert fake.released() and fake.counter("violations") == 0, fake.violations()


@pytest.mark.parametrize("function", ["hdMakeCurrentDevice", "hdGetIntegerv", "hdScheduleAsynchronous",
                                      "hdStartScheduler"])
def test_a_failure_at_any_step_of_configure_unwinds_everything(libpath, fake, function):
    fake.fail(function.encode(), fakehd.HD_DEVICE_FAULT)
    dev = device(libpath)
    with pytest.raises(DeviceError, match="HD_DEVICE_FAULT"):
        dev.configure()
    assert dev.state is Lifecycle.UNCONFIGURED
    assert fake.released() and fake.counter("violations") == 0, fake.violations()


def test_init_failure_names_the_hd_error(libpath, fake):
    fake.configure(fakehd.HD_COMM_ERROR, hdapi.HD_CALIBRATION_OK, 0)
    with pytest.raises(hdapi.HDError, match="hdInitDevice failed: HD_COMM_ERROR") as exc:
        device(libpath).configure()
    assert exc.value.code == fakehd.HD_COMM_ERROR and fake.released()


def test_activate_refused_after_a_fatal_error_and_shutdown_still_releases(libpath, fake):
    dev = device(libpath)
    dev.configure()
    fake.inject(fakehd.HD_COMM_ERROR, fake.counter("ticks") + 5, 1)
    wait_until(lambda: dev.servo.health()[0] != 0, what="the fatal error")
    with pytest.raises(DeviceError, match="HD_COMM_ERROR"):
        dev.activate()
    dev.shutdown()
    assert fake.released() and fake.counter("violations") == 0, fake.violations()


# -- the daemons -------------------------------------------------------------------------

def _openhaptics_config(tmp_path, library):
    text = (ROOT / "config" / "slave.yaml").read_text().replace("backend: simulated", "backend: openhaptics")
    text = text.replace("library: null", f"library: {library}")
    cfg = tmp_path / "slave_oh.yaml"
    cfg.write_text(text)
    return cfg


def _run_slave_on_fake(tmp_path, libpath, env_extra, seconds=8.0):
    cfg = _openhaptics_config(tmp_path, libpath)
    mport, sport = free_udp_port(), free_udp_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT), FAKEHD_REPORT=str(tmp_path / "fake.json"), **env_extra)
    slave = subprocess.Popen([sys.executable, "-m", "slave", "--config", str(cfg), "--duration", str(seconds),
                              "--listen", f"127.0.0.1:{sport}", "--peer", f"127.0.0.1:{mport}",
                              "--record", str(tmp_path / "s.csv"), "--summary-json", str(tmp_path / "s.json")],
                             cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    master = subprocess.Popen([sys.executable, "-m", "master", "--duration", str(seconds),
                               "--scenario", "config/scenarios/paper.yaml",
                               "--listen", f"127.0.0.1:{mport}", "--peer", f"127.0.0.1:{sport}"],
                              cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out, _ = slave.communicate(timeout=seconds + 60)
    master.wait(timeout=30)
    return slave.returncode, out


@pytest.mark.integration
@pytest.mark.parametrize("case,env", [
    ("calibration once the servo runs", {"FAKEHD_CALIBRATION": "update:500"}),
    ("one HD_EXCEEDED_MAX_VELOCITY", {"FAKEHD_INJECT": "0x0203@3000"}),
    ("five HD_WARM_MOTORS in a row", {"FAKEHD_INJECT": "0x0200@3000x5"}),
])
def test_the_slave_daemon_rides_through_recoverable_device_events(tmp_path, libpath, case, env):
    rc, out = _run_slave_on_fake(tmp_path, libpath, env)
    assert rc == 0, out[-3000:]
    rep = json.loads((tmp_path / "fake.json").read_text())
    assert rep["violations"] == 0, rep["violation_log"]
    assert rep["torque_frames"] >= 0.75 * rep["ticks"] and rep["ticks"] > 7000
    assert (rep["initialized"], rep["scheduler_running"], rep["callbacks_scheduled"]) == (0, 0, 0)
    s = json.loads((tmp_path / "s.json").read_text())
    # no servo callback holds the servo for 1 ms: the callback's own CPU time stays below it at
    # every tick (25-50 us as a rule; 201 us once in CI, the first tick's sched_setscheduler
    # or a calibration check); the fake's wall clock around it says the same, except where this VM's
    # hypervisor took the CPU in the middle of one (measured here: 1.0-1.2 ms, once in a few
    # runs, even under SCHED_FIFO): then wall time without CPU time, at most once a run
    cpu = s["device_diagnostics"]["max_callback_cpu_s"]
    assert cpu < 1e-3, cpu
    assert rep["slow_callbacks"] <= 1 and (rep["max_callback_ns"] < 1_000_000 or rep["slow_callbacks"] == 1), rep
    assert s["device"] == "openhaptics" and s["exit_reason"] == "duration"
    assert s["device_diagnostics"]["fatal"] == "0x0000" and s["device_diagnostics"]["fault"] is None
    assert s["device_diagnostics"]["servo_policy"] == ("SCHED_FIFO" if os.geteuid() == 0 else "SCHED_OTHER")
    header, rows = read_csv(tmp_path / "s.csv")
    tau = [max(abs(r[header.index(f"tau_s{j}")]) for r in rows) for j in (1, 2, 3)]
    assert all(0 < t <= 0.35 for t in tau)  # torque was commanded, after clipping
    if "FAKEHD_INJECT" in env:
        assert "HD_" in out and "libHD recovers" in out  # logged, not silent


@pytest.mark.integration
def test_an_init_failure_exits_2_with_one_line_naming_it(tmp_path, libpath):
    cfg = _openhaptics_config(tmp_path, libpath)
    r = subprocess.run([sys.executable, "-m", "slave", "--config", str(cfg), "--duration", "1"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT,
                       env=dict(os.environ, PYTHONPATH=str(ROOT), FAKEHD_INIT_ERROR="0x0302",
                                FAKEHD_REPORT=str(tmp_path / "fake.json")))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "HD_COMM_ERROR" in lines[0] and "hdInitDevice" in lines[0], r.stderr


@pytest.mark.integration
def test_a_daemon_without_the_library_exits_2_with_one_line(tmp_path, monkeypatch):
    monkeypatch.delenv("TELEOP_LIBHD", raising=False)
    cfg = _openhaptics_config(tmp_path, "/nonexistent/libHD.so")
    r = subprocess.run([sys.executable, "-m", "slave", "--config", str(cfg), "--duration", "1"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "libHD" in lines[0] and "TELEOP_LIBHD" in lines[0] and "Traceback" not in r.stderr
