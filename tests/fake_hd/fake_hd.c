/* A fake OpenHaptics HD library (libHD.so) for testing the binding without a device.
 *
 * Names, signatures, types and enum values are those of the OpenHaptics 3 headers
 * (usr/include/HD/hdDefines.h, hdDevice.h, hdScheduler.h; public copy:
 * github.com/danepowell/openhaptics).  The behaviour is the documented one, not the
 * binding's assumptions:
 *
 * - one process-wide error stack: hdGetError pops the most recent error first and returns
 *   HD_SUCCESS when it is empty; an error identical to the one on top is not pushed twice
 *   (hdDevice.h: "errors are pushed onto an error stack ... hdGetError returns the last");
 * - hdBeginFrame nests (a depth count; only the outermost begin and end act): the
 *   outermost begin samples the device, opens the frame and then pushes any device error,
 *   so a begin that reports an error still needs its hdEndFrame; the outermost end commits
 *   the torque; an end without a begin is HD_ILLEGAL_END;
 * - setting the current torque outside a frame is HD_FRAME_ERROR; reading outside a frame
 *   is allowed (it returns the last frame's values);
 * - hdEnable/hdDisable(HD_FORCE_OUTPUT) take effect at the next outermost frame;
 * - HD_CURRENT_BUTTONS (hdGetIntegerv, one HDint, bit i = HD_DEVICE_BUTTON_(i+1)) is sampled
 *   at the outermost begin with the joint angles (a frame sees one consistent state);
 * - device errors (HD_WARM_MOTORS, HD_EXCEEDED_MAX_*, HD_FORCE_ERROR) are reported and the
 *   servo loop keeps running (examples/HD/console/ErrorHandling); communication errors
 *   are fatal: from then on every frame reports HD_COMM_ERROR and no torque is applied;
 * - inkwell calibration (HD_CALIBRATION_STYLE = HD_CALIBRATION_INKWELL, the Omni's) is
 *   carried out by the running servo loop (examples/HD/console/Calibration): the status is
 *   NEEDS_MANUAL_INPUT or NEEDS_UPDATE until the servo loop has run a number of ticks,
 *   then NEEDS_UPDATE until hdUpdateCalibration, then OK;
 * - the scheduler is a thread running every scheduled callback once per 1 ms tick, the
 *   highest priority first (hdScheduler.h), synchronous ones included; a callback that
 *   returns HD_CALLBACK_DONE is unscheduled;
 * - the device's own watchdog: when force output is on and no frame has been committed
 *   for FAKEHD_WATCHDOG_MS (default 50), the amplifiers are cut (torque zero).
 *
 * The arm is a plant of its own: per joint J q'' = tau - b q' - g(q) with the Omni's
 * gravity of the paper's model, inside hard stops, integrated by the scheduler thread.
 *
 * Steering, from the environment at hdInitDevice (so a daemon under test can be steered):
 *   FAKEHD_INIT_ERROR=0x0302            hdInitDevice fails with that code
 *   FAKEHD_CALIBRATION=manual:N | update:N | ok   (default ok)
 *   FAKEHD_INJECT=CODE@TICK[xCOUNT],...  push CODE at the begin of COUNT ticks from TICK
 *   FAKEHD_Q0=a,b,c                     initial joint angles (rad)
 *   FAKEHD_BUTTONS=MASK@FROM:FOR        the stylus buttons (HD_CURRENT_BUTTONS; HD_DEVICE_BUTTON_1 = 1,
 *                                       _2 = 2) held from scheduler tick FROM (1 ms each) for FOR ticks
 *   FAKEHD_REPORT=path                  JSON counters written at hdDisableDevice and exit
 * and from tests through the fakehd_* functions at the end.
 */
#include <math.h>
#include <pthread.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

typedef unsigned int HDuint;
typedef unsigned char HDboolean;
typedef unsigned long HDulong;
typedef unsigned short HDushort;
typedef int HDint;
typedef double HDdouble;
typedef unsigned int HDerror;
typedef unsigned int HDenum;
typedef const char *HDstring;
typedef unsigned int HHD;
typedef struct { HDerror errorCode; int internalErrorCode; HHD hHD; } HDErrorInfo;
typedef unsigned int HDCallbackCode;
typedef unsigned long HDSchedulerHandle;
typedef HDCallbackCode (*HDSchedulerCallback)(void *);

#define HD_SUCCESS 0x0000
#define HD_INVALID_ENUM 0x0100
#define HD_INVALID_VALUE 0x0101
#define HD_INVALID_OPERATION 0x0102
#define HD_BAD_HANDLE 0x0104
#define HD_WARM_MOTORS 0x0200
#define HD_DEVICE_FAULT 0x0300
#define HD_DEVICE_ALREADY_INITIATED 0x0301
#define HD_COMM_ERROR 0x0302
#define HD_COMM_CONFIG_ERROR 0x0303
#define HD_TIMER_ERROR 0x0304
#define HD_ILLEGAL_BEGIN 0x0400
#define HD_ILLEGAL_END 0x0401
#define HD_FRAME_ERROR 0x0402
#define HD_SCHEDULER_FULL 0x0501
#define HD_CURRENT_BUTTONS 0x2000
#define HD_CURRENT_JOINT_ANGLES 0x2100
#define HD_DEVICE_MODEL_TYPE 0x2501
#define HD_DEVICE_DRIVER_VERSION 0x2502
#define HD_DEVICE_VENDOR 0x2503
#define HD_DEVICE_SERIAL_NUMBER 0x2504
#define HD_CALIBRATION_STYLE 0x2555
#define HD_UPDATE_RATE 0x2600
#define HD_INSTANTANEOUS_UPDATE_RATE 0x2601
#define HD_CURRENT_JOINT_TORQUE 0x2703
#define HD_FORCE_OUTPUT 0x4000
#define HD_CALIBRATION_OK 0x5000
#define HD_CALIBRATION_NEEDS_UPDATE 0x5001
#define HD_CALIBRATION_NEEDS_MANUAL_INPUT 0x5002
#define HD_CALIBRATION_INKWELL (1 << 2)
#define HD_INVALID_HANDLE 0xFFFFFFFF
#define HD_CALLBACK_DONE 0
#define HD_CALLBACK_CONTINUE 1

#define STACK 32
#define MAX_CB 16
#define MAX_INJ 16

static pthread_mutex_t mu = PTHREAD_MUTEX_INITIALIZER;   /* guards everything below */
static pthread_cond_t sync_done = PTHREAD_COND_INITIALIZER;
static pthread_t sched_thread;
static pthread_t sched_id;       /* to know whether a call comes from the servo thread */

static HDErrorInfo stack[STACK];
static int n_stack;
static int initialized, ever_initialized, scheduler_running, stop_thread, thread_started;
static int frame_depth, force_enabled, force_pending, comm_lost;
static int torque_set_in_frame;
static unsigned init_error, calibration, calib_initial;
static long calib_ticks;
static long ticks, frames, torque_frames, violations, torque_while_disabled, watchdog_cuts, late_calls;
static long max_cb_ns, slow_cbs;
static long frames_with_error;
static double q[3] = {0.0, 0.35, 0.75}, qd[3], q_frame[3];
static HDint buttons, buttons_frame;   /* HD_CURRENT_BUTTONS: now, and as the frame sampled it */
static HDint env_buttons;              /* FAKEHD_BUTTONS: this mask ... */
static long env_buttons_from, env_buttons_to = -1;   /* ... held over these scheduler ticks (ms) */
static double torque_set[3], torque_applied[3];
static int64_t last_commit_ns;
static long watchdog_ms = 50;
static char violation_log[2048];
static char report_path[512];

static struct { HDSchedulerCallback cb; void *data; HDushort prio; HDSchedulerHandle h;
                int sync, done; } cbs[MAX_CB];
static int n_cbs;
static HDSchedulerHandle next_handle = 1;
static struct { unsigned code; long at, count; } inj[MAX_INJ];
static int n_inj;
static char fail_fn[64];        /* fakehd_fail: the next call of this function fails */
static unsigned fail_code;
static void push_error(HDerror code, int internal);

/* under mu: does this call of fn fail by request?  (pushes the error) */
static int failing(const char *fn) {
    if (fail_fn[0] && !strcmp(fail_fn, fn)) {
        fail_fn[0] = 0;
        push_error(fail_code, 99);
        return 1;
    }
    return 0;
}

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void violation(const char *what) {
    violations++;
    if (strlen(violation_log) + strlen(what) + 2 < sizeof violation_log) {
        strcat(violation_log, what);
        strcat(violation_log, ";");
    }
}

static void push_error(HDerror code, int internal) {
    HHD h = initialized ? 1 : HD_INVALID_HANDLE;
    if (n_stack > 0) {
        HDErrorInfo *top = &stack[n_stack - 1];
        if (top->errorCode == code && top->internalErrorCode == internal && top->hHD == h) return;
    }
    if (n_stack == STACK) {  /* full: the oldest goes */
        memmove(stack, stack + 1, sizeof stack[0] * (STACK - 1));
        n_stack--;
    }
    stack[n_stack].errorCode = code;
    stack[n_stack].internalErrorCode = internal;
    stack[n_stack].hHD = h;
    n_stack++;
}

static void write_report_locked(void) {
    if (!report_path[0]) return;
    char tmp[600];
    snprintf(tmp, sizeof tmp, "%s.tmp", report_path);
    FILE *f = fopen(tmp, "w");
    if (!f) return;
    fprintf(f, "{\"ticks\": %ld, \"frames\": %ld, \"torque_frames\": %ld, \"violations\": %ld, "
               "\"violation_log\": \"%s\", \"torque_while_disabled\": %ld, \"watchdog_cuts\": %ld, "
               "\"max_callback_ns\": %ld, \"slow_callbacks\": %ld, \"frames_with_error\": %ld, "
               "\"initialized\": %d, \"ever_initialized\": %d, \"scheduler_running\": %d, "
               "\"force_enabled\": %d, \"callbacks_scheduled\": %d, \"late_calls\": %ld, "
               "\"calibration\": %u}\n",
            ticks, frames, torque_frames, violations, violation_log, torque_while_disabled, watchdog_cuts,
            max_cb_ns, slow_cbs, frames_with_error, initialized, ever_initialized, scheduler_running,
            force_enabled, n_cbs, late_calls, calibration);
    fclose(f);
    rename(tmp, report_path);
}

__attribute__((destructor)) static void at_unload(void) {
    pthread_mutex_lock(&mu);
    write_report_locked();
    pthread_mutex_unlock(&mu);
}

/* ---- the plant (under mu) ---- */
static const double LO[3] = {-0.98, 0.0, -0.81}, HI[3] = {0.98, 1.55, 2.50};
static const double J[3] = {2.7e-3, 3.2e-3, 1.3e-3}, B[3] = {2e-3, 2e-3, 1e-3};

static void plant_step(double dt) {
    double g[3] = {0.0, 0.164158 * cos(q[1]) + 0.117294 * (q[1] - 1.5707963267948966),
                   0.094050 * sin(q[2])};
    for (int j = 0; j < 3; j++) {
        double acc = (torque_applied[j] * 1e-3 - B[j] * qd[j] - g[j]) / J[j];
        qd[j] += acc * dt;
        q[j] += qd[j] * dt;
        if (q[j] < LO[j]) { q[j] = LO[j]; if (qd[j] < 0) qd[j] = 0; }
        if (q[j] > HI[j]) { q[j] = HI[j]; if (qd[j] > 0) qd[j] = 0; }
    }
    double d = q[2] - q[1];  /* the elbow's stop is relative to the shoulder */
    if (d < -0.81) { q[2] = q[1] - 0.81; if (qd[2] < qd[1]) qd[2] = qd[1]; }
    if (d > 0.95) { q[2] = q[1] + 0.95; if (qd[2] > qd[1]) qd[2] = qd[1]; }
}

/* ---- scheduler thread ---- */
static void *scheduler_main(void *arg) {
    (void)arg;
    struct timespec next;
    clock_gettime(CLOCK_MONOTONIC, &next);
    for (;;) {
        next.tv_nsec += 1000000;
        if (next.tv_nsec >= 1000000000) { next.tv_nsec -= 1000000000; next.tv_sec++; }
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
        pthread_mutex_lock(&mu);
        if (stop_thread) { pthread_mutex_unlock(&mu); break; }
        ticks++;
        if (calibration != HD_CALIBRATION_OK && calib_ticks > 0 && ticks >= calib_ticks &&
            calibration == HD_CALIBRATION_NEEDS_MANUAL_INPUT)
            calibration = HD_CALIBRATION_NEEDS_UPDATE;  /* the stylus went into the inkwell */
        int64_t t = now_ns();
        if (force_enabled && last_commit_ns && t - last_commit_ns > watchdog_ms * 1000000LL &&
            (torque_applied[0] != 0 || torque_applied[1] != 0 || torque_applied[2] != 0)) {
            memset(torque_applied, 0, sizeof torque_applied);
            watchdog_cuts++;
        }
        plant_step(1e-3);
        /* run in priority order: highest first; a snapshot, since callbacks may schedule */
        int order[MAX_CB], n = n_cbs;
        for (int i = 0; i < n; i++) order[i] = i;
        for (int i = 1; i < n; i++)
            for (int k = i; k > 0 && cbs[order[k]].prio > cbs[order[k - 1]].prio; k--) {
                int tmp = order[k]; order[k] = order[k - 1]; order[k - 1] = tmp;
            }
        HDSchedulerHandle handles[MAX_CB];
        for (int i = 0; i < n; i++) handles[i] = cbs[order[i]].h;
        for (int i = 0; i < n; i++) {
            int idx = -1;
            for (int k = 0; k < n_cbs; k++) if (cbs[k].h == handles[i]) idx = k;
            if (idx < 0) continue;  /* unscheduled meanwhile */
            HDSchedulerCallback cb = cbs[idx].cb;
            void *data = cbs[idx].data;
            pthread_mutex_unlock(&mu);
            int64_t t0 = now_ns();
            HDCallbackCode rc = cb(data);
            int64_t dt = now_ns() - t0;
            pthread_mutex_lock(&mu);
            if (dt > max_cb_ns) max_cb_ns = (long)dt;
            if (dt > 1000000) slow_cbs++;
            for (int k = 0; k < n_cbs; k++)
                if (cbs[k].h == handles[i] && rc == HD_CALLBACK_DONE) {
                    if (cbs[k].sync) { cbs[k].done = 1; pthread_cond_broadcast(&sync_done); }
                    cbs[k] = cbs[n_cbs - 1];
                    n_cbs--;
                    break;
                }
        }
        if (frame_depth != 0) {  /* a callback left a frame open: the tick ends unbalanced */
            violation("frame_left_open_at_end_of_tick");
            frame_depth = 0;
        }
        pthread_mutex_unlock(&mu);
    }
    return NULL;
}

/* ---- hdDevice.h ---- */
static void parse_env(void) {
    const char *s;
    init_error = 0;
    if ((s = getenv("FAKEHD_INIT_ERROR"))) init_error = (unsigned)strtoul(s, NULL, 0);
    calibration = calib_initial = HD_CALIBRATION_OK;
    calib_ticks = 0;
    if ((s = getenv("FAKEHD_CALIBRATION"))) {
        if (!strncmp(s, "manual:", 7)) { calibration = HD_CALIBRATION_NEEDS_MANUAL_INPUT; calib_ticks = atol(s + 7); }
        else if (!strncmp(s, "update:", 7)) { calibration = HD_CALIBRATION_NEEDS_UPDATE; calib_ticks = atol(s + 7); }
        calib_initial = calibration;
    }
    n_inj = 0;
    if ((s = getenv("FAKEHD_INJECT"))) {
        char buf[512];
        snprintf(buf, sizeof buf, "%s", s);
        for (char *tok = strtok(buf, ","); tok && n_inj < MAX_INJ; tok = strtok(NULL, ",")) {
            char *at = strchr(tok, '@');
            if (!at) continue;
            inj[n_inj].code = (unsigned)strtoul(tok, NULL, 0);
            inj[n_inj].at = strtol(at + 1, NULL, 10);
            char *x = strchr(at, 'x');
            inj[n_inj].count = x ? strtol(x + 1, NULL, 10) : 1;
            n_inj++;
        }
    }
    if ((s = getenv("FAKEHD_Q0"))) sscanf(s, "%lf,%lf,%lf", &q[0], &q[1], &q[2]);
    if ((s = getenv("FAKEHD_BUTTONS"))) {
        long from = 0, dur = 0;
        if (sscanf(s, "%i@%ld:%ld", &env_buttons, &from, &dur) == 3) {
            env_buttons_from = from;
            env_buttons_to = from + dur;
        }
    }
    if ((s = getenv("FAKEHD_WATCHDOG_MS"))) watchdog_ms = atol(s);
    if ((s = getenv("FAKEHD_REPORT"))) snprintf(report_path, sizeof report_path, "%s", s);
}

HHD hdInitDevice(HDstring name) {
    pthread_mutex_lock(&mu);
    if (!ever_initialized) parse_env();
    HHD h = 1;
    int known = name == NULL || !strcmp(name, "Default Device") || !strcmp(name, "Default PHANToM");
    if (init_error) { push_error(init_error, 7); h = HD_INVALID_HANDLE; }
    else if (!known) { push_error(HD_DEVICE_FAULT, 1); h = HD_INVALID_HANDLE; }
    else if (initialized) { push_error(HD_DEVICE_ALREADY_INITIATED, 0); h = HD_INVALID_HANDLE; }
    else { initialized = ever_initialized = 1; }
    pthread_mutex_unlock(&mu);
    return h;
}

static int check_device(HHD h, const char *fn) {
    if (!initialized) { push_error(HD_INVALID_OPERATION, 0); violation(fn); late_calls++; return 0; }
    if (h != 1) { push_error(HD_BAD_HANDLE, 0); violation(fn); return 0; }
    return 1;
}

HHD hdGetCurrentDevice(void) { return initialized ? 1 : HD_INVALID_HANDLE; }

void hdMakeCurrentDevice(HHD h) { pthread_mutex_lock(&mu); if (!failing("hdMakeCurrentDevice")) check_device(h, "hdMakeCurrentDevice"); pthread_mutex_unlock(&mu); }

void hdDisableDevice(HHD h) {
    pthread_mutex_lock(&mu);
    if (check_device(h, "hdDisableDevice")) {
        if (scheduler_running) violation("hdDisableDevice_while_scheduler_runs");
        if (n_cbs) violation("hdDisableDevice_with_callbacks_scheduled");
        initialized = 0;
        force_enabled = force_pending = 0;
        memset(torque_applied, 0, sizeof torque_applied);
    }
    write_report_locked();
    pthread_mutex_unlock(&mu);
}

void hdBeginFrame(HHD h) {
    pthread_mutex_lock(&mu);
    if (check_device(h, "hdBeginFrame")) {
        if (frame_depth++ == 0) {
            memcpy(q_frame, q, sizeof q);
            buttons_frame = buttons | (ticks >= env_buttons_from && ticks < env_buttons_to ? env_buttons : 0);
            force_enabled = force_pending;
            torque_set_in_frame = 0;
            int err = 0;
            if (comm_lost) { push_error(HD_COMM_ERROR, 11); err = 1; }
            for (int i = 0; i < n_inj; i++)
                if (ticks >= inj[i].at && ticks < inj[i].at + inj[i].count) {
                    push_error(inj[i].code, 100 + i);
                    err = 1;
                    if (inj[i].code == HD_COMM_ERROR || inj[i].code == HD_COMM_CONFIG_ERROR) comm_lost = 1;
                }
            frames_with_error += err;
        }
    }
    pthread_mutex_unlock(&mu);
}

void hdEndFrame(HHD h) {
    pthread_mutex_lock(&mu);
    if (check_device(h, "hdEndFrame")) {
        if (frame_depth == 0) { push_error(HD_ILLEGAL_END, 0); violation("hdEndFrame_without_begin"); }
        else if (--frame_depth == 0) {
            frames++;
            if (torque_set_in_frame) torque_frames++;
            if (force_enabled && !comm_lost) memcpy(torque_applied, torque_set, sizeof torque_set);
            else memset(torque_applied, 0, sizeof torque_applied);
            last_commit_ns = now_ns();
        }
    }
    pthread_mutex_unlock(&mu);
}

HDErrorInfo hdGetError(void) {
    HDErrorInfo e = {HD_SUCCESS, 0, HD_INVALID_HANDLE};
    pthread_mutex_lock(&mu);
    if (n_stack > 0) e = stack[--n_stack];
    pthread_mutex_unlock(&mu);
    return e;
}

HDstring hdGetErrorString(HDerror code) {
    switch (code) {
        case HD_SUCCESS: return "No error";
        case HD_WARM_MOTORS: return "Motors are overheating";
        case 0x0201: return "Exceeded max force";
        case 0x0203: return "Exceeded max velocity";
        case HD_DEVICE_FAULT: return "Device fault";
        case HD_COMM_ERROR: return "Communication error";
        case HD_FRAME_ERROR: return "Frame error";
        default: return "Unknown error";
    }
}

void hdEnable(HDenum cap) {
    pthread_mutex_lock(&mu);
    if (check_device(1, "hdEnable")) {
        if (cap == HD_FORCE_OUTPUT) force_pending = 1;
        else push_error(HD_INVALID_ENUM, 0);
    }
    pthread_mutex_unlock(&mu);
}

void hdDisable(HDenum cap) {
    pthread_mutex_lock(&mu);
    if (check_device(1, "hdDisable")) {
        if (cap == HD_FORCE_OUTPUT) force_pending = 0;
        else push_error(HD_INVALID_ENUM, 0);
    }
    pthread_mutex_unlock(&mu);
}

HDboolean hdIsEnabled(HDenum cap) {
    pthread_mutex_lock(&mu);
    HDboolean r = cap == HD_FORCE_OUTPUT && force_enabled;
    pthread_mutex_unlock(&mu);
    return r;
}

void hdGetDoublev(HDenum what, HDdouble *out) {
    pthread_mutex_lock(&mu);
    if (check_device(1, "hdGetDoublev")) {
        if (what == HD_CURRENT_JOINT_ANGLES) memcpy(out, frame_depth ? q_frame : q, sizeof q);
        else if (what == HD_CURRENT_JOINT_TORQUE) memcpy(out, torque_set, sizeof torque_set);
        else if (what == HD_UPDATE_RATE || what == HD_INSTANTANEOUS_UPDATE_RATE) out[0] = 1000.0;
        else push_error(HD_INVALID_ENUM, 0);
    }
    pthread_mutex_unlock(&mu);
}

void hdSetDoublev(HDenum what, const HDdouble *in) {
    pthread_mutex_lock(&mu);
    if (check_device(1, "hdSetDoublev")) {
        if (what != HD_CURRENT_JOINT_TORQUE) push_error(HD_INVALID_ENUM, 0);
        else if (frame_depth == 0) { push_error(HD_FRAME_ERROR, 0); violation("torque_set_outside_frame"); }
        else if (!(isfinite(in[0]) && isfinite(in[1]) && isfinite(in[2]))) {
            push_error(HD_INVALID_VALUE, 0); violation("non_finite_torque");
        } else {
            memcpy(torque_set, in, sizeof torque_set);
            torque_set_in_frame = 1;
            if (!force_enabled && (in[0] != 0 || in[1] != 0 || in[2] != 0)) torque_while_disabled++;
        }
    }
    pthread_mutex_unlock(&mu);
}

void hdGetIntegerv(HDenum what, HDint *out) {
    pthread_mutex_lock(&mu);
    if (failing("hdGetIntegerv")) {
    } else if (check_device(1, "hdGetIntegerv")) {
        if (what == HD_CALIBRATION_STYLE) out[0] = HD_CALIBRATION_INKWELL;
        else if (what == HD_CURRENT_BUTTONS) out[0] = buttons_frame;  /* outside a frame: the last frame's */
        else push_error(HD_INVALID_ENUM, 0);
    }
    pthread_mutex_unlock(&mu);
}

HDstring hdGetString(HDenum what) {
    switch (what) {
        case HD_DEVICE_MODEL_TYPE: return "PHANTOM Omni (fake)";
        case HD_DEVICE_VENDOR: return "fake_hd";
        case HD_DEVICE_DRIVER_VERSION: return "3.0.66-fake";
        case HD_DEVICE_SERIAL_NUMBER: return "00000";
        default: return NULL;
    }
}

HDenum hdCheckCalibration(void) {
    pthread_mutex_lock(&mu);
    unsigned c = calibration;
    if (!initialized) { push_error(HD_INVALID_OPERATION, 0); violation("hdCheckCalibration"); }
    pthread_mutex_unlock(&mu);
    return c;
}

void hdUpdateCalibration(HDenum style) {
    pthread_mutex_lock(&mu);
    if (!initialized) { push_error(HD_INVALID_OPERATION, 0); violation("hdUpdateCalibration"); }
    else if (style != HD_CALIBRATION_INKWELL) push_error(HD_INVALID_VALUE, 0);
    else if (calibration == HD_CALIBRATION_NEEDS_UPDATE && scheduler_running && ticks >= calib_ticks)
        calibration = HD_CALIBRATION_OK;  /* the servo loop has read the inkwell's switch */
    pthread_mutex_unlock(&mu);
}

/* ---- hdScheduler.h ---- */
static HDSchedulerHandle add_callback(HDSchedulerCallback cb, void *data, HDushort prio, int sync) {
    if (n_cbs == MAX_CB) { push_error(HD_SCHEDULER_FULL, 0); return 0; }
    HDSchedulerHandle h = next_handle++;
    cbs[n_cbs].cb = cb; cbs[n_cbs].data = data; cbs[n_cbs].prio = prio;
    cbs[n_cbs].h = h; cbs[n_cbs].sync = sync; cbs[n_cbs].done = 0;
    n_cbs++;
    return h;
}

HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback cb, void *data, HDushort prio) {
    pthread_mutex_lock(&mu);
    HDSchedulerHandle h = failing("hdScheduleAsynchronous") ? 0 : add_callback(cb, data, prio, 0);
    pthread_mutex_unlock(&mu);
    return h;
}

void hdScheduleSynchronous(HDSchedulerCallback cb, void *data, HDushort prio) {
    pthread_mutex_lock(&mu);
    if (!scheduler_running) {  /* nothing would ever run it: the real call would block */
        push_error(HD_INVALID_OPERATION, 0);
        violation("hdScheduleSynchronous_without_scheduler");
        pthread_mutex_unlock(&mu);
        return;
    }
    if (pthread_equal(pthread_self(), sched_id)) {
        push_error(HD_INVALID_OPERATION, 0);
        violation("hdScheduleSynchronous_from_servo_thread");
        pthread_mutex_unlock(&mu);
        return;
    }
    HDSchedulerHandle h = add_callback(cb, data, prio, 1);
    for (;;) {
        int present = 0;
        for (int k = 0; k < n_cbs; k++) if (cbs[k].h == h) present = 1;
        if (!present || !scheduler_running) break;
        pthread_cond_wait(&sync_done, &mu);
    }
    pthread_mutex_unlock(&mu);
}

void hdUnschedule(HDSchedulerHandle h) {
    pthread_mutex_lock(&mu);
    int found = 0;
    for (int k = 0; k < n_cbs; k++)
        if (cbs[k].h == h) { cbs[k] = cbs[n_cbs - 1]; n_cbs--; found = 1; break; }
    if (!found) push_error(HD_INVALID_OPERATION, 0);  /* done already or never scheduled */
    pthread_mutex_unlock(&mu);
}

void hdStartScheduler(void) {
    pthread_mutex_lock(&mu);
    if (failing("hdStartScheduler")) { pthread_mutex_unlock(&mu); return; }
    if (!initialized) { push_error(HD_INVALID_OPERATION, 0); violation("hdStartScheduler_without_device"); pthread_mutex_unlock(&mu); return; }
    if (scheduler_running) { pthread_mutex_unlock(&mu); return; }
    scheduler_running = 1;
    stop_thread = 0;
    thread_started = 1;
    pthread_create(&sched_thread, NULL, scheduler_main, NULL);
    sched_id = sched_thread;
    pthread_mutex_unlock(&mu);
}

void hdStopScheduler(void) {
    pthread_mutex_lock(&mu);
    int join = thread_started;
    if (pthread_equal(pthread_self(), sched_id) && join) {
        violation("hdStopScheduler_from_servo_thread");
        pthread_mutex_unlock(&mu);
        return;
    }
    stop_thread = 1;
    scheduler_running = 0;
    thread_started = 0;
    pthread_cond_broadcast(&sync_done);
    pthread_mutex_unlock(&mu);
    if (join) pthread_join(sched_thread, NULL);
    pthread_mutex_lock(&mu);
    memset(&sched_id, 0, sizeof sched_id);
    memset(torque_applied, 0, sizeof torque_applied);
    pthread_mutex_unlock(&mu);
}

double hdGetSchedulerTimeStamp(void) { return 0.0; }

/* ---- test controls (not part of the HD API) ---- */
void fakehd_reset(void) {
    hdStopScheduler();
    pthread_mutex_lock(&mu);
    initialized = ever_initialized = frame_depth = force_enabled = force_pending = comm_lost = 0;
    ticks = frames = torque_frames = violations = torque_while_disabled = watchdog_cuts = late_calls = 0;
    max_cb_ns = slow_cbs = frames_with_error = 0;
    n_stack = n_cbs = n_inj = 0;
    init_error = 0; calibration = calib_initial = HD_CALIBRATION_OK; calib_ticks = 0;
    q[0] = 0.0; q[1] = 0.35; q[2] = 0.75; qd[0] = qd[1] = qd[2] = 0;
    buttons = buttons_frame = env_buttons = 0;
    env_buttons_from = 0; env_buttons_to = -1;
    memset(torque_set, 0, sizeof torque_set);
    memset(torque_applied, 0, sizeof torque_applied);
    last_commit_ns = 0;
    watchdog_ms = 50;
    violation_log[0] = 0;
    report_path[0] = 0;
    fail_fn[0] = 0;
    pthread_mutex_unlock(&mu);
}
/* call after fakehd_reset and before hdInitDevice: the environment is read at the first init */
void fakehd_configure(unsigned init_error_, unsigned calibration_, long calib_ticks_) {
    pthread_mutex_lock(&mu);
    ever_initialized = 1;   /* the environment is not read */
    init_error = init_error_;
    calibration = calib_initial = calibration_;
    calib_ticks = calib_ticks_;
    pthread_mutex_unlock(&mu);
}
void fakehd_inject(unsigned code, long at_tick, long count) {
    pthread_mutex_lock(&mu);
    if (n_inj < MAX_INJ) { inj[n_inj].code = code; inj[n_inj].at = at_tick; inj[n_inj].count = count; n_inj++; }
    pthread_mutex_unlock(&mu);
}
void fakehd_fail(const char *fn, unsigned code) {
    pthread_mutex_lock(&mu); snprintf(fail_fn, sizeof fail_fn, "%s", fn); fail_code = code; pthread_mutex_unlock(&mu);
}
void fakehd_push_error(unsigned code, int internal) {
    pthread_mutex_lock(&mu); push_error(code, internal); pthread_mutex_unlock(&mu);
}
void fakehd_hold_angles(double a, double b, double c) {  /* pins the arm (a person holding it) */
    pthread_mutex_lock(&mu); q[0] = a; q[1] = b; q[2] = c; qd[0] = qd[1] = qd[2] = 0; pthread_mutex_unlock(&mu);
}
void fakehd_set_buttons(int mask) {  /* a person pressing (mask) or releasing (0) the stylus buttons */
    pthread_mutex_lock(&mu); buttons = mask; pthread_mutex_unlock(&mu);
}
void fakehd_set_watchdog_ms(long ms) { pthread_mutex_lock(&mu); watchdog_ms = ms; pthread_mutex_unlock(&mu); }
void fakehd_torque(double *set, double *applied) {
    pthread_mutex_lock(&mu);
    memcpy(set, torque_set, sizeof torque_set);
    memcpy(applied, torque_applied, sizeof torque_applied);
    pthread_mutex_unlock(&mu);
}
long fakehd_counter(const char *name) {
    long v = -1;
    pthread_mutex_lock(&mu);
    if (!strcmp(name, "ticks")) v = ticks;
    else if (!strcmp(name, "frames")) v = frames;
    else if (!strcmp(name, "torque_frames")) v = torque_frames;
    else if (!strcmp(name, "violations")) v = violations;
    else if (!strcmp(name, "torque_while_disabled")) v = torque_while_disabled;
    else if (!strcmp(name, "watchdog_cuts")) v = watchdog_cuts;
    else if (!strcmp(name, "max_callback_ns")) v = max_cb_ns;
    else if (!strcmp(name, "slow_callbacks")) v = slow_cbs;
    else if (!strcmp(name, "initialized")) v = initialized;
    else if (!strcmp(name, "scheduler_running")) v = scheduler_running;
    else if (!strcmp(name, "force_enabled")) v = force_enabled;
    else if (!strcmp(name, "callbacks")) v = n_cbs;
    else if (!strcmp(name, "frame_depth")) v = frame_depth;
    else if (!strcmp(name, "stack")) v = n_stack;
    else if (!strcmp(name, "calibration")) v = calibration;
    pthread_mutex_unlock(&mu);
    return v;
}
const char *fakehd_violations(void) { return violation_log; }
