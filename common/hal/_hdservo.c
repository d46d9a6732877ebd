/* The OpenHaptics servo callback in C (common.hal._hdservo), required by the openhaptics
 * backend (common/hal/openhaptics.py).
 *
 * Why C: libHD's scheduler thread calls the servo callback at 1 kHz.  A ctypes callback
 * must take the GIL on every tick, so the servo waited for whatever Python was doing
 * (callbacks measured up to 12-17 ms, 3 % of ticks lost, 125 Hz with a busy main
 * thread).  This callback never touches Python: it runs one balanced frame per tick
 * (hdBeginFrame, read HD_CURRENT_JOINT_ANGLES and HD_CURRENT_BUTTONS, write HD_CURRENT_JOINT_TORQUE,
 * hdEndFrame),
 * and exchanges with the control loop through two seqlocks (latest command, latest
 * reading), each with a CLOCK_MONOTONIC timestamp (the clock of Python's time.monotonic).
 *
 * The libHD functions are not linked: Python resolves them with ctypes from the library
 * it loaded and hands their addresses to bind(), so the same library is used by both.
 *
 * Local watchdog: when the control loop has not refreshed the command for timeout_s, the
 * callback ramps the torque to zero over ramp_s on its own, even if Python hangs.
 *
 * Errors (hdDefines.h; hduError.cpp's hduIsForceError / hduIsSchedulerError): after each
 * hdBeginFrame and hdEndFrame the process-wide error stack is drained (hdGetError, newest
 * first, until HD_SUCCESS).  Force errors (HD_WARM_MOTORS, HD_EXCEEDED_MAX_FORCE,
 * HD_EXCEEDED_MAX_FORCE_IMPULSE, HD_EXCEEDED_MAX_VELOCITY, HD_FORCE_ERROR) are the ones
 * libHD recovers from (the vendor's ErrorHandling example): counted, and the torque
 * restarts from zero over recover_s, as the example resets its contact after a kick.
 * Scheduler and communication errors (HD_COMM_ERROR, HD_COMM_CONFIG_ERROR, HD_TIMER_ERROR,
 * HD_INVALID_PRIORITY, HD_SCHEDULER_FULL) and HD_DEVICE_FAULT are fatal: zero torque from
 * then on, the code kept for the control loop, which puts its side in its safe state.
 * Anything else is an API usage error of ours: counted and kept as the last error.
 * A begin that reports an error still opened the frame: hdEndFrame is always called.
 *
 * Force output is switched by the callback itself (request_force_output): hdEnable /
 * hdDisable run on the servo thread between frames; calibration is checked by it too
 * (request_calibration_check), so no HD call of the Python thread races the servo thread
 * for the one error stack while the scheduler runs, and no hdScheduleSynchronous is needed.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <pthread.h>
#include <sched.h>
#include <stdatomic.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

typedef unsigned int HDuint;
typedef unsigned int HDenum;
typedef unsigned int HDerror;
typedef unsigned int HHD;
typedef unsigned int HDCallbackCode;
typedef struct { HDerror errorCode; int internalErrorCode; HHD hHD; } HDErrorInfo;

#define HD_SUCCESS 0x0000
#define HD_WARM_MOTORS 0x0200
#define HD_EXCEEDED_MAX_FORCE 0x0201
#define HD_EXCEEDED_MAX_FORCE_IMPULSE 0x0202
#define HD_EXCEEDED_MAX_VELOCITY 0x0203
#define HD_FORCE_ERROR 0x0204
#define HD_DEVICE_FAULT 0x0300
#define HD_COMM_ERROR 0x0302
#define HD_COMM_CONFIG_ERROR 0x0303
#define HD_TIMER_ERROR 0x0304
#define HD_INVALID_PRIORITY 0x0500
#define HD_SCHEDULER_FULL 0x0501
#define HD_CURRENT_BUTTONS 0x2000
#define HD_CURRENT_JOINT_ANGLES 0x2100
#define HD_CURRENT_JOINT_TORQUE 0x2703
#define HD_FORCE_OUTPUT 0x4000
#define HD_CALIBRATION_NEEDS_UPDATE 0x5001
#define HD_CALLBACK_DONE 0
#define HD_CALLBACK_CONTINUE 1
#define MAX_DRAIN 16           /* errors popped per drain: the stack is finite, never spin */
#define N_FORCE_CODES 5        /* 0x0200 .. 0x0204 */
#define SLOW_CALLBACK_NS 1000000LL

typedef void (*hd_handle_fn)(HHD);
typedef void (*hd_enum_fn)(HDenum);
typedef void (*hd_doublev_fn)(HDenum, double *);
typedef void (*hd_integerv_fn)(HDenum, int *);
typedef void (*hd_const_doublev_fn)(HDenum, const double *);
typedef HDErrorInfo (*hd_error_fn)(void);
typedef HDenum (*hd_check_fn)(void);

static struct {
    hd_handle_fn begin, end;
    hd_doublev_fn get_doublev;
    hd_integerv_fn get_integerv;     /* NULL where the library has no hdGetIntegerv: no buttons */
    hd_const_doublev_fn set_doublev;
    hd_error_fn get_error;
    hd_enum_fn enable, disable, update_calibration;
    hd_check_fn check_calibration;
    HHD handle;
    int bound;
} hd;

/* Parameters: written by Python only while the callback is not scheduled. */
static struct {
    int64_t timeout_ns, ramp_ns, recover_ns;
    double limit_mnm[3];
    HDenum calibration_style;
    int rt_priority;   /* SCHED_FIFO priority asked for the servo thread at its first tick; 0: leave it */
} par = {20000000LL, 20000000LL, 100000000LL, {350.0, 350.0, 350.0}, 1u << 2, 60};

/* Seqlocks: one writer each (command: the Python thread; reading: the servo thread). */
static struct {
    atomic_uint seq;
    double tau_mnm[3];
    int64_t t_ns;
} cmd;

static struct {
    atomic_uint seq;
    double angles[3];
    double applied_mnm[3];
    int64_t t_ns;
    uint64_t tick;
} rd;

/* Counters: written by the servo thread, read by Python (atomic loads, no tearing). */
static atomic_ullong n_ticks, n_torque_frames, n_slow, n_watchdog_ticks, n_usage_errors;
static atomic_ullong n_force_errors[N_FORCE_CODES];
static atomic_llong max_callback_ns, max_callback_cpu_ns;
static atomic_uint last_error_code, fatal_code;
static atomic_int last_error_internal, fatal_internal;
static atomic_int force_request;          /* -1 none, 0 disable, 1 enable: Python -> servo */
static atomic_int force_output;           /* what the servo thread last asked libHD for */
static atomic_int current_buttons;        /* HD_CURRENT_BUTTONS of the last frame (the clutch) */
static atomic_uint calibration_status;    /* written by the servo callback on request */
static atomic_int calibration_request;    /* Python -> servo: check (and update) at the next tick */
static int64_t last_force_error_ns = INT64_MIN / 2;
static atomic_int servo_policy = -1;      /* the servo thread's scheduling policy, seen at its first tick */
static int first_tick_done;

static int64_t thread_cpu_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static int is_fatal(HDerror c) {
    return c == HD_COMM_ERROR || c == HD_COMM_CONFIG_ERROR || c == HD_TIMER_ERROR ||
           c == HD_INVALID_PRIORITY || c == HD_SCHEDULER_FULL || c == HD_DEVICE_FAULT;
}

static void drain_errors(int64_t t) {
    for (int k = 0; k < MAX_DRAIN; k++) {
        HDErrorInfo e = hd.get_error();
        if (e.errorCode == HD_SUCCESS) return;
        atomic_store(&last_error_code, e.errorCode);
        atomic_store(&last_error_internal, e.internalErrorCode);
        if (e.errorCode >= HD_WARM_MOTORS && e.errorCode < HD_WARM_MOTORS + N_FORCE_CODES) {
            atomic_fetch_add(&n_force_errors[e.errorCode - HD_WARM_MOTORS], 1);
            last_force_error_ns = t;
        } else if (is_fatal(e.errorCode)) {
            if (atomic_load(&fatal_code) == HD_SUCCESS) {
                atomic_store(&fatal_internal, e.internalErrorCode);
                atomic_store(&fatal_code, e.errorCode);
            }
        } else {
            atomic_fetch_add(&n_usage_errors, 1);
        }
    }
}

static void read_command(double out[3], int64_t *t_ns) {
    for (int attempt = 0; attempt < 4; attempt++) {
        unsigned s0 = atomic_load_explicit(&cmd.seq, memory_order_acquire);
        if (s0 & 1u) continue;
        double a = cmd.tau_mnm[0], b = cmd.tau_mnm[1], c = cmd.tau_mnm[2];
        int64_t t = cmd.t_ns;
        atomic_thread_fence(memory_order_acquire);
        if (atomic_load_explicit(&cmd.seq, memory_order_relaxed) == s0) {
            out[0] = a; out[1] = b; out[2] = c; *t_ns = t;
            return;
        }
    }
    /* the writer kept the lock for four reads (it was preempted mid-write): no command
       this tick rather than a torn one */
    out[0] = out[1] = out[2] = 0.0;
    *t_ns = INT64_MIN / 2;
}

static double clampd(double v, double lim) { return v > lim ? lim : (v < -lim ? -lim : v); }

/* The servo thread must not be preempted mid-frame (the device's watchdog cuts the forces
 * when frames stall, and a callback held by the scheduler shows as a slow callback): where
 * libHD left its thread at ordinary priority, ask for SCHED_FIFO above the control loop's
 * (the daemons use 50).  Refused without the privilege: then it stays as it was. */
static void first_tick(void) {
    first_tick_done = 1;
    int policy;
    struct sched_param sp;
    if (pthread_getschedparam(pthread_self(), &policy, &sp) != 0) return;
    if (policy == SCHED_OTHER && par.rt_priority > 0) {
        struct sched_param want = {.sched_priority = par.rt_priority};
        if (pthread_setschedparam(pthread_self(), SCHED_FIFO, &want) == 0) policy = SCHED_FIFO;
    }
    atomic_store(&servo_policy, policy);
}

static HDCallbackCode servo_callback(void *unused) {
    (void)unused;
    if (!first_tick_done) first_tick();
    int64_t t0 = now_ns();
    int64_t c0 = thread_cpu_ns();  /* wall minus CPU: time the thread was preempted, not holding */
    int req = atomic_exchange(&force_request, -1);
    if (req == 1) { hd.enable(HD_FORCE_OUTPUT); atomic_store(&force_output, 1); }
    else if (req == 0) { hd.disable(HD_FORCE_OUTPUT); atomic_store(&force_output, 0); }
    if (req != -1) drain_errors(t0);

    double ang[3] = {0.0, 0.0, 0.0}, tau[3];
    int64_t t_cmd;
    hd.begin(hd.handle);
    drain_errors(t0);   /* the frame is open even when begin reported an error */
    hd.get_doublev(HD_CURRENT_JOINT_ANGLES, ang);
    if (hd.get_integerv) {  /* the stylus buttons, in the same frame as the angles */
        int b = 0;
        hd.get_integerv(HD_CURRENT_BUTTONS, &b);
        atomic_store(&current_buttons, b);
    }
    /* calibration, as the vendor's Calibration example does it from the servo thread:
       checked inside a frame, updated after it when libHD says it needs an update */
    int calib = atomic_load(&calibration_request);
    HDenum calib_status = 0;
    if (calib) calib_status = hd.check_calibration();
    read_command(tau, &t_cmd);
    double scale = 1.0;
    int64_t age = t0 - t_cmd;
    if (age > par.timeout_ns) {
        scale = par.ramp_ns > 0 ? 1.0 - (double)(age - par.timeout_ns) / (double)par.ramp_ns : 0.0;
        if (scale < 0.0) scale = 0.0;
        atomic_fetch_add(&n_watchdog_ticks, 1);
    }
    int64_t since = t0 - last_force_error_ns;
    if (since < par.recover_ns) {
        double r = since <= 0 ? 0.0 : (double)since / (double)par.recover_ns;
        if (r < scale) scale = r;
    }
    if (atomic_load(&fatal_code) != HD_SUCCESS || !atomic_load(&force_output)) scale = 0.0;
    for (int j = 0; j < 3; j++) {
        double v = tau[j] * scale;
        tau[j] = (v == v) ? clampd(v, par.limit_mnm[j]) : 0.0;  /* NaN never reaches the motors */
    }
    hd.set_doublev(HD_CURRENT_JOINT_TORQUE, tau);
    hd.end(hd.handle);
    drain_errors(t0);
    if (calib) {
        if (calib_status == HD_CALIBRATION_NEEDS_UPDATE) {
            hd.update_calibration(par.calibration_style);
            drain_errors(t0);
        }
        atomic_store(&calibration_status, calib_status);
        atomic_store(&calibration_request, 0);
    }

    unsigned s = atomic_load_explicit(&rd.seq, memory_order_relaxed);
    atomic_store_explicit(&rd.seq, s + 1, memory_order_relaxed);
    atomic_thread_fence(memory_order_release);
    memcpy(rd.angles, ang, sizeof ang);
    memcpy(rd.applied_mnm, tau, sizeof tau);
    rd.t_ns = t0;
    rd.tick = atomic_load(&n_ticks) + 1;
    atomic_store_explicit(&rd.seq, s + 2, memory_order_release);

    atomic_fetch_add(&n_ticks, 1);
    atomic_fetch_add(&n_torque_frames, 1);
    int64_t dt = now_ns() - t0;
    int64_t dc = thread_cpu_ns() - c0;
    if (dt > atomic_load(&max_callback_ns)) atomic_store(&max_callback_ns, dt);
    if (dc > atomic_load(&max_callback_cpu_ns)) atomic_store(&max_callback_cpu_ns, dc);
    if (dt > SLOW_CALLBACK_NS) atomic_fetch_add(&n_slow, 1);
    return HD_CALLBACK_CONTINUE;
}

/* ---- Python side ---------------------------------------------------------------- */

static int addr(PyObject *o, void **out) {
    unsigned long long v = PyLong_AsUnsignedLongLong(o);
    if (PyErr_Occurred()) return 0;
    if (v == 0) { PyErr_SetString(PyExc_ValueError, "null function address"); return 0; }
    *out = (void *)(uintptr_t)v;
    return 1;
}

static void reset_state(void) {
    atomic_store(&n_ticks, 0); atomic_store(&n_torque_frames, 0); atomic_store(&n_slow, 0);
    atomic_store(&n_watchdog_ticks, 0); atomic_store(&n_usage_errors, 0);
    for (int j = 0; j < N_FORCE_CODES; j++) atomic_store(&n_force_errors[j], 0);
    atomic_store(&max_callback_ns, 0);
    atomic_store(&max_callback_cpu_ns, 0);
    atomic_store(&last_error_code, 0); atomic_store(&fatal_code, 0);
    atomic_store(&last_error_internal, 0); atomic_store(&fatal_internal, 0);
    atomic_store(&force_request, -1); atomic_store(&force_output, 0);
    atomic_store(&current_buttons, 0);
    atomic_store(&calibration_status, 0);
    atomic_store(&calibration_request, 0);
    last_force_error_ns = INT64_MIN / 2;
    first_tick_done = 0;
    atomic_store(&servo_policy, -1);
    memset(cmd.tau_mnm, 0, sizeof cmd.tau_mnm);
    cmd.t_ns = INT64_MIN / 2;
    memset(rd.angles, 0, sizeof rd.angles);
    memset(rd.applied_mnm, 0, sizeof rd.applied_mnm);
    rd.t_ns = 0;
    rd.tick = 0;
}

static PyObject *py_bind(PyObject *self, PyObject *args, PyObject *kw) {
    static char *names[] = {"begin", "end", "get_doublev", "set_doublev", "get_error", "enable",
                            "disable", "check_calibration", "update_calibration", "handle", "get_integerv", NULL};
    PyObject *o[9], *integerv = Py_None;
    unsigned int handle;
    (void)self;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "OOOOOOOOOI|O", names, &o[0], &o[1], &o[2], &o[3],
                                     &o[4], &o[5], &o[6], &o[7], &o[8], &handle, &integerv))
        return NULL;
    void *geti = NULL;
    if (integerv != Py_None && !addr(integerv, &geti)) return NULL;
    void *p[9];
    for (int j = 0; j < 9; j++)
        if (!addr(o[j], &p[j])) return NULL;
    hd.begin = (hd_handle_fn)p[0]; hd.end = (hd_handle_fn)p[1];
    hd.get_doublev = (hd_doublev_fn)p[2]; hd.set_doublev = (hd_const_doublev_fn)p[3];
    hd.get_error = (hd_error_fn)p[4]; hd.enable = (hd_enum_fn)p[5]; hd.disable = (hd_enum_fn)p[6];
    hd.check_calibration = (hd_check_fn)p[7]; hd.update_calibration = (hd_enum_fn)p[8];
    hd.get_integerv = (hd_integerv_fn)geti;
    hd.handle = handle;
    hd.bound = 1;
    reset_state();
    Py_RETURN_NONE;
}

static PyObject *py_configure(PyObject *self, PyObject *args, PyObject *kw) {
    static char *names[] = {"timeout_s", "ramp_s", "recover_s", "limit_mnm", "calibration_style", "rt_priority",
                            NULL};
    double timeout, ramp, recover, l0, l1, l2;
    unsigned int style;
    int rt = 60;
    (void)self;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "ddd(ddd)I|i", names, &timeout, &ramp, &recover,
                                     &l0, &l1, &l2, &style, &rt))
        return NULL;
    par.rt_priority = rt < 0 ? 0 : (rt > 99 ? 99 : rt);
    if (!(timeout > 0 && ramp >= 0 && recover >= 0 && l0 >= 0 && l1 >= 0 && l2 >= 0)) {
        PyErr_SetString(PyExc_ValueError, "timeout_s > 0, ramp_s, recover_s and limits >= 0");
        return NULL;
    }
    par.timeout_ns = (int64_t)(timeout * 1e9);
    par.ramp_ns = (int64_t)(ramp * 1e9);
    par.recover_ns = (int64_t)(recover * 1e9);
    par.limit_mnm[0] = l0; par.limit_mnm[1] = l1; par.limit_mnm[2] = l2;
    par.calibration_style = style;
    Py_RETURN_NONE;
}

static PyObject *need_bound(void) {
    PyErr_SetString(PyExc_RuntimeError, "_hdservo.bind() first");
    return NULL;
}

static PyObject *py_callback_address(PyObject *self, PyObject *unused) {
    (void)self; (void)unused;
    if (!hd.bound) return need_bound();
    return PyLong_FromVoidPtr((void *)servo_callback);
}

/* request_calibration_check(): the servo callback checks (and updates) at its next tick and
 * clears the request; poll calibration_pending() and read stats()["calibration"]. */
static PyObject *py_request_calibration_check(PyObject *self, PyObject *unused) {
    (void)self; (void)unused;
    if (!hd.bound) return need_bound();
    atomic_store(&calibration_request, 1);
    Py_RETURN_NONE;
}

static PyObject *py_calibration_pending(PyObject *self, PyObject *unused) {
    (void)self; (void)unused;
    return PyBool_FromLong(atomic_load(&calibration_request));
}

static PyObject *py_set_command(PyObject *self, PyObject *args) {
    double a, b, c;
    (void)self;
    if (!PyArg_ParseTuple(args, "ddd", &a, &b, &c)) return NULL;
    unsigned s = atomic_load_explicit(&cmd.seq, memory_order_relaxed);
    atomic_store_explicit(&cmd.seq, s + 1, memory_order_relaxed);
    atomic_thread_fence(memory_order_release);
    cmd.tau_mnm[0] = a; cmd.tau_mnm[1] = b; cmd.tau_mnm[2] = c;
    cmd.t_ns = now_ns();
    atomic_store_explicit(&cmd.seq, s + 2, memory_order_release);
    Py_RETURN_NONE;
}

/* latest() -> None before the first tick, else (t, a0, a1, a2, applied0..2 in mN*m, tick) */
static PyObject *py_latest(PyObject *self, PyObject *unused) {
    (void)self; (void)unused;
    for (int attempt = 0; attempt < 100; attempt++) {
        unsigned s0 = atomic_load_explicit(&rd.seq, memory_order_acquire);
        if (s0 & 1u) continue;
        double a[3], u[3];
        memcpy(a, rd.angles, sizeof a);
        memcpy(u, rd.applied_mnm, sizeof u);
        int64_t t = rd.t_ns;
        uint64_t tick = rd.tick;
        atomic_thread_fence(memory_order_acquire);
        if (atomic_load_explicit(&rd.seq, memory_order_relaxed) != s0) continue;
        if (tick == 0) Py_RETURN_NONE;
        return Py_BuildValue("(dddddddK)", (double)t * 1e-9, a[0], a[1], a[2], u[0], u[1], u[2],
                             (unsigned long long)tick);
    }
    Py_RETURN_NONE;  /* the servo thread is mid-write a hundred times in a row: next tick */
}

static PyObject *py_request_force_output(PyObject *self, PyObject *arg) {
    (void)self;
    int on = PyObject_IsTrue(arg);
    if (on < 0) return NULL;
    atomic_store(&force_request, on);
    Py_RETURN_NONE;
}

static PyObject *py_stats(PyObject *self, PyObject *unused) {
    (void)self; (void)unused;
    PyObject *force = PyDict_New();
    if (force == NULL) return NULL;
    for (int j = 0; j < N_FORCE_CODES; j++) {
        PyObject *v = PyLong_FromUnsignedLongLong(atomic_load(&n_force_errors[j]));
        PyObject *k = PyLong_FromLong(HD_WARM_MOTORS + j);
        if (v == NULL || k == NULL || PyDict_SetItem(force, k, v) < 0) {
            Py_XDECREF(v); Py_XDECREF(k); Py_DECREF(force);
            return NULL;
        }
        Py_DECREF(v); Py_DECREF(k);
    }
    return Py_BuildValue(
        "{s:K,s:K,s:K,s:K,s:K,s:N,s:d,s:d,s:I,s:i,s:I,s:i,s:i,s:I,s:s}",
        "ticks", (unsigned long long)atomic_load(&n_ticks),
        "torque_frames", (unsigned long long)atomic_load(&n_torque_frames),
        "slow_callbacks", (unsigned long long)atomic_load(&n_slow),
        "watchdog_ticks", (unsigned long long)atomic_load(&n_watchdog_ticks),
        "usage_errors", (unsigned long long)atomic_load(&n_usage_errors),
        "force_errors", force,
        "max_callback_s", (double)atomic_load(&max_callback_ns) * 1e-9,
        "max_callback_cpu_s", (double)atomic_load(&max_callback_cpu_ns) * 1e-9,
        "last_error", atomic_load(&last_error_code),
        "last_error_internal", atomic_load(&last_error_internal),
        "fatal", atomic_load(&fatal_code),
        "fatal_internal", atomic_load(&fatal_internal),
        "force_output", atomic_load(&force_output),
        "calibration", atomic_load(&calibration_status),
        "servo_policy", atomic_load(&servo_policy) == SCHED_FIFO ? "SCHED_FIFO" :
                        (atomic_load(&servo_policy) == SCHED_RR ? "SCHED_RR" :
                         (atomic_load(&servo_policy) < 0 ? "not yet run" : "SCHED_OTHER")));
}

/* health() -> (fatal code, force errors so far): the cheap per-tick check of read() */
static PyObject *py_health(PyObject *self, PyObject *unused) {
    (void)self; (void)unused;
    unsigned long long n = 0;
    for (int j = 0; j < N_FORCE_CODES; j++) n += atomic_load(&n_force_errors[j]);
    return Py_BuildValue("(IK)", atomic_load(&fatal_code), n);
}

static PyObject *py_buttons(PyObject *self, PyObject *unused) {
    (void)self; (void)unused;
    return PyLong_FromLong(atomic_load(&current_buttons));
}

static PyObject *py_now(PyObject *self, PyObject *unused) {
    (void)self; (void)unused;
    return PyFloat_FromDouble((double)now_ns() * 1e-9);
}

static PyMethodDef methods[] = {
    {"bind", (PyCFunction)(void (*)(void))py_bind, METH_VARARGS | METH_KEYWORDS,
     "bind(begin, end, get_doublev, set_doublev, get_error, enable, disable, check_calibration, "
     "update_calibration, handle): the libHD function addresses and the device handle; resets state"},
    {"configure", (PyCFunction)(void (*)(void))py_configure, METH_VARARGS | METH_KEYWORDS,
     "configure(timeout_s, ramp_s, recover_s, limit_mnm, calibration_style)"},
    {"callback_address", py_callback_address, METH_NOARGS, "address of the servo callback"},
    {"request_calibration_check", py_request_calibration_check, METH_NOARGS,
     "ask the servo callback to check the calibration (and update it if libHD asks) at its next tick"},
    {"calibration_pending", py_calibration_pending, METH_NOARGS, "True until the servo has done the check"},
    {"set_command", py_set_command, METH_VARARGS, "set_command(t0, t1, t2): joint torque, mN*m, HD's joints"},
    {"latest", py_latest, METH_NOARGS, "the latest reading: (t, a0, a1, a2, u0, u1, u2, tick) or None"},
    {"request_force_output", py_request_force_output, METH_O,
     "ask the servo thread to hdEnable/hdDisable(HD_FORCE_OUTPUT) before its next frame"},
    {"stats", py_stats, METH_NOARGS, "counters of the servo thread"},
    {"health", py_health, METH_NOARGS, "(fatal code, force errors so far)"},
    {"buttons", py_buttons, METH_NOARGS, "HD_CURRENT_BUTTONS of the last servo frame (0 without hdGetIntegerv)"},
    {"now", py_now, METH_NOARGS, "CLOCK_MONOTONIC, s (the clock of the timestamps)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_hdservo",
                                     "The OpenHaptics servo callback in C (see _hdservo.c).", -1, methods};

PyMODINIT_FUNC PyInit__hdservo(void) { return PyModule_Create(&module); }
