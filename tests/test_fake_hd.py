"""The fake libHD models libHD's documented behaviour (tests/fake_hd/fake_hd.c cites where
each comes from); each behaviour is checked here through the raw HD API, so the binding's
tests run against the library's semantics and not against the binding's assumptions."""

import ctypes
import threading
import time

import pytest

import fakehd
from fakehd import Fake

HD_CURRENT_JOINT_ANGLES = 0x2100
HD_CURRENT_JOINT_TORQUE = 0x2703
HD_FORCE_OUTPUT = 0x4000
HD_CALIBRATION_INKWELL = 1 << 2
HD_FRAME_ERROR = 0x0402
HD_ILLEGAL_END = 0x0401
CB = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_void_p)


class ErrorInfo(ctypes.Structure):
    _fields_ = [("errorCode", ctypes.c_uint), ("internalErrorCode", ctypes.c_int), ("hHD", ctypes.c_uint)]


@pytest.fixture
def hd():
    path = fakehd.build()
    if path is None:
        pytest.skip("needs a C compiler (gcc) to build the fake libHD")
    fake = Fake(path)
    fake.reset()
    lib = fake.lib
    lib.hdGetError.restype = ErrorInfo
    lib.hdInitDevice.restype = ctypes.c_uint
    lib.hdInitDevice.argtypes = [ctypes.c_char_p]
    lib.hdCheckCalibration.restype = ctypes.c_uint
    lib.hdScheduleAsynchronous.restype = ctypes.c_ulong
    lib.hdScheduleAsynchronous.argtypes = [CB, ctypes.c_void_p, ctypes.c_ushort]
    lib.hdScheduleSynchronous.argtypes = [CB, ctypes.c_void_p, ctypes.c_ushort]
    lib.hdUnschedule.argtypes = [ctypes.c_ulong]
    lib.hdSetDoublev.argtypes = [ctypes.c_uint, ctypes.POINTER(ctypes.c_double)]
    lib.hdGetDoublev.argtypes = [ctypes.c_uint, ctypes.POINTER(ctypes.c_double)]
    yield lib, fake
    fake.reset()


def errors(lib):
    out = []
    while True:
        e = lib.hdGetError()
        if e.errorCode == 0:
            return out
        out.append((e.errorCode, e.internalErrorCode))


def vec(*v):
    return (ctypes.c_double * 3)(*v)


def test_error_stack_is_newest_first_and_does_not_repeat_the_top(hd):
    lib, fake = hd
    for code, internal in ((0x0200, 1), (0x0203, 2), (0x0203, 2), (0x0203, 3), (0x0200, 1)):
        fake.push_error(code, internal)
    assert errors(lib) == [(0x0200, 1), (0x0203, 3), (0x0203, 2), (0x0200, 1)]
    assert lib.hdGetError().errorCode == 0  # empty: HD_SUCCESS


def test_frames_nest_and_commit_at_the_outermost_end(hd):
    lib, fake = hd
    h = lib.hdInitDevice(None)
    lib.hdEnable(HD_FORCE_OUTPUT)
    lib.hdBeginFrame(h)
    lib.hdBeginFrame(h)
    lib.hdSetDoublev(HD_CURRENT_JOINT_TORQUE, vec(1, 2, 3))
    lib.hdEndFrame(h)
    assert fake.torques()[1] == [0, 0, 0]  # inner end: nothing committed
    lib.hdEndFrame(h)
    assert fake.torques()[1] == [1, 2, 3]
    lib.hdEndFrame(h)
    assert errors(lib) == [(HD_ILLEGAL_END, 0)] and fake.counter("violations") == 1
    lib.hdDisableDevice(h)


def test_torque_outside_a_frame_is_a_frame_error_reading_is_allowed(hd):
    lib, fake = hd
    h = lib.hdInitDevice(None)
    lib.hdSetDoublev(HD_CURRENT_JOINT_TORQUE, vec(1, 1, 1))
    assert errors(lib) == [(HD_FRAME_ERROR, 0)]
    out = vec(9, 9, 9)
    lib.hdGetDoublev(HD_CURRENT_JOINT_ANGLES, out)
    assert errors(lib) == [] and list(out) == pytest.approx([0.0, 0.35, 0.75])
    lib.hdDisableDevice(h)


def test_force_output_takes_effect_at_the_next_outermost_frame(hd):
    lib, fake = hd
    h = lib.hdInitDevice(None)
    lib.hdBeginFrame(h)
    lib.hdEnable(HD_FORCE_OUTPUT)
    lib.hdSetDoublev(HD_CURRENT_JOINT_TORQUE, vec(5, 5, 5))
    lib.hdEndFrame(h)
    assert fake.torques()[1] == [0, 0, 0]  # enabled inside this frame: not yet
    lib.hdBeginFrame(h)
    lib.hdSetDoublev(HD_CURRENT_JOINT_TORQUE, vec(5, 5, 5))
    lib.hdEndFrame(h)
    assert fake.torques()[1] == [5, 5, 5]
    lib.hdDisableDevice(h)


def test_begin_that_reports_a_device_error_still_opens_the_frame(hd):
    lib, fake = hd
    h = lib.hdInitDevice(None)
    fake.inject(0x0203, 0, 1)  # at tick 0, before the scheduler ran
    lib.hdBeginFrame(h)
    assert errors(lib)[0][0] == 0x0203
    lib.hdSetDoublev(HD_CURRENT_JOINT_TORQUE, vec(1, 1, 1))
    assert errors(lib) == []  # inside a frame: no frame error
    lib.hdEndFrame(h)
    assert errors(lib) == [] and fake.counter("violations") == 0
    lib.hdDisableDevice(h)


def test_scheduler_runs_callbacks_by_priority_at_1khz_and_synchronous_calls_wait(hd):
    lib, fake = hd
    h = lib.hdInitDevice(None)
    order = []
    low = CB(lambda _: order.append("low") or 1)
    high = CB(lambda _: order.append("high") or 1)
    once = CB(lambda _: order.append("once") or 0)
    hl = lib.hdScheduleAsynchronous(low, None, 10)
    hh = lib.hdScheduleAsynchronous(high, None, 60000)
    lib.hdScheduleAsynchronous(once, None, 30000)
    lib.hdStartScheduler()
    t0 = time.monotonic()
    fake.wait_ticks(200)
    rate = fake.counter("ticks") / (time.monotonic() - t0)
    ran = []
    sync = CB(lambda _: ran.append(threading.get_ident()) or 0)
    lib.hdScheduleSynchronous(sync, None, 30000)
    assert ran and ran[0] != threading.get_ident()  # ran on the scheduler thread, before returning
    lib.hdStopScheduler()
    lib.hdUnschedule(hl)
    lib.hdUnschedule(hh)
    lib.hdDisableDevice(h)
    assert order[:3] == ["high", "once", "low"] and order.count("once") == 1  # DONE unschedules
    assert order[3:5] == ["high", "low"]
    assert 300 < rate < 1100
    assert fake.counter("violations") == 0


def test_device_errors_leave_the_servo_running_a_comm_error_stops_the_torque(hd):
    lib, fake = hd
    h = lib.hdInitDevice(None)
    seen = []

    def servo(_):
        lib.hdBeginFrame(h)
        seen.extend(errors(lib))
        lib.hdSetDoublev(HD_CURRENT_JOINT_TORQUE, vec(7, 7, 7))
        lib.hdEndFrame(h)
        return 1
    cb = CB(servo)
    fake.inject(0x0203, 20, 1)
    fake.inject(0x0302, 200, 1)
    lib.hdEnable(HD_FORCE_OUTPUT)
    handle = lib.hdScheduleAsynchronous(cb, None, 30000)
    lib.hdStartScheduler()
    fake.wait_ticks(150)
    mid = fake.torques()[1]
    fake.wait_ticks(150)
    lib.hdStopScheduler()
    lib.hdUnschedule(handle)
    lib.hdDisableDevice(h)
    assert mid == [7, 7, 7]  # the servo went on after the velocity error
    codes = [c for c, _ in seen]
    assert codes[0] == 0x0203 and codes.count(0x0203) == 1
    assert codes.count(0x0302) > 50  # every frame after the link died reports it
    assert fake.counter("frames") > 250


def test_calibration_completes_only_once_the_servo_loop_runs(hd):
    lib, fake = hd
    fake.configure(0, fakehd.HD_CALIBRATION_NEEDS_MANUAL_INPUT, 100)
    h = lib.hdInitDevice(None)
    lib.hdUpdateCalibration(HD_CALIBRATION_INKWELL)
    assert lib.hdCheckCalibration() == fakehd.HD_CALIBRATION_NEEDS_MANUAL_INPUT  # before the scheduler
    lib.hdStartScheduler()
    fake.wait_ticks(120)
    assert lib.hdCheckCalibration() == fakehd.HD_CALIBRATION_NEEDS_UPDATE  # stylus in the inkwell
    lib.hdUpdateCalibration(HD_CALIBRATION_INKWELL)
    assert lib.hdCheckCalibration() == fakehd.HD_CALIBRATION_OK
    lib.hdStopScheduler()
    lib.hdDisableDevice(h)


def test_the_devices_watchdog_cuts_a_torque_nobody_refreshes(hd):
    lib, fake = hd
    fake.set_watchdog_ms(30)
    h = lib.hdInitDevice(None)
    lib.hdEnable(HD_FORCE_OUTPUT)
    for _ in range(2):
        lib.hdBeginFrame(h)
        lib.hdSetDoublev(HD_CURRENT_JOINT_TORQUE, vec(3, 3, 3))
        lib.hdEndFrame(h)
    assert fake.torques()[1] == [3, 3, 3]
    lib.hdStartScheduler()  # the scheduler runs, but no callback writes frames
    fake.wait_ticks(60)
    assert fake.torques()[1] == [0, 0, 0] and fake.counter("watchdog_cuts") == 1
    lib.hdStopScheduler()
    lib.hdDisableDevice(h)


def test_shutdown_order_violations_are_counted(hd):
    lib, fake = hd
    h = lib.hdInitDevice(None)
    cb = CB(lambda _: 1)
    lib.hdScheduleAsynchronous(cb, None, 1)
    lib.hdStartScheduler()
    lib.hdDisableDevice(h)  # scheduler running, callback scheduled: two violations
    assert fake.counter("violations") == 2
    lib.hdStopScheduler()
