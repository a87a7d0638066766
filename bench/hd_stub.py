"""A stand-in OpenHaptics for the device bridges, without a device.

``HD_H``: the subset of ``HD/hd.h`` that tools/omni_bridge.c uses (the names and codes of
OpenHaptics' header, not its text). tests/test_omni_bridge.py compiles the bridge against it and
drives its servo callback tick by tick on a virtual clock.

``LIBHD_C``: a stub libHD with a real scheduler, for wall-clock soaks (bench/bench_bridge_soak.py):
``hdStartScheduler`` starts a thread that calls the scheduled callbacks every 1 ms on absolute
CLOCK_MONOTONIC deadlines (``clock_nanosleep(TIMER_ABSTIME)``; a late tick skips the deadlines it
missed, it never bursts), as OpenHaptics' servo thread does, under SCHED_FIFO when it may
(``HD_STUB_PRIORITY``, default 2; 0 for SCHED_OTHER). It records the interval between the starts
of consecutive servo ticks (a 1 us histogram to 20 ms, exact max, the count over 2 ms, the 16
worst with their wall-clock time, how late the wake-up was and how long the previous tick's
callbacks took), the time spent in the callbacks, the forces set and the HD calls, and writes them
as JSON to ``HD_STUB_STATS`` every 10 s (so a killed run leaves numbers) and at
``hdStopScheduler``. The device is calibrated, never errs, and moves the stylus like ``teleop
bridge-sim``: raised-cosine strokes along the bridge's x (OpenHaptics' -z), 50 mm, 2 s.

``write_fake_pyopenhaptics``: a ``pyOpenHaptics`` package whose ``hd._lib_hd`` is that stub
library (loaded with ctypes from ``HD_STUB_LIB``), exposing what tools/omni_bridge.py uses.
"""

from __future__ import annotations

from pathlib import Path

HD_H = r"""
#ifndef HD_STUB_H
#define HD_STUB_H
#include <stddef.h>
typedef unsigned int HHD, HDenum, HDerror, HDCallbackCode;
typedef double HDdouble;
typedef int HDint;
typedef unsigned long HDulong, HDSchedulerHandle;
typedef unsigned short HDushort;
typedef const char *HDstring;
typedef struct { HDerror errorCode; int internalErrorCode; HHD hHD; } HDErrorInfo;
#define HDCALLBACK
typedef HDCallbackCode (HDCALLBACK *HDSchedulerCallback)(void *pUserData);
#define HD_SUCCESS 0x0000
#define HD_DEVICE_ERROR(X) (((X).errorCode) != HD_SUCCESS)
#define HD_WARM_MOTORS 0x0200
#define HD_EXCEEDED_MAX_FORCE_IMPULSE 0x0202
#define HD_FORCE_ERROR 0x0204
#define HD_COMM_ERROR 0x0302
#define HD_ILLEGAL_BEGIN 0x0400
#define HD_FRAME_ERROR 0x0402
#define HD_CALLBACK_DONE 0
#define HD_CALLBACK_CONTINUE 1
#define HD_DEFAULT_DEVICE NULL
#define HD_MAX_SCHEDULER_PRIORITY 0xffff
#define HD_CURRENT_BUTTONS 0x2000
#define HD_CURRENT_POSITION 0x2050
#define HD_CURRENT_VELOCITY 0x2051
#define HD_CALIBRATION_STYLE 0x2555
#define HD_CURRENT_FORCE 0x2700
#define HD_FORCE_OUTPUT 0x4000
#define HD_CALIBRATION_OK 0x5000
#define HD_CALIBRATION_NEEDS_UPDATE 0x5001
#define HD_CALIBRATION_NEEDS_MANUAL_INPUT 0x5002
HHD hdInitDevice(const char *name);
HHD hdGetCurrentDevice(void);
void hdBeginFrame(HHD h);
void hdEndFrame(HHD h);
void hdGetDoublev(HDenum p, HDdouble *v);
void hdGetIntegerv(HDenum p, HDint *v);
void hdSetDoublev(HDenum p, const HDdouble *v);
HDErrorInfo hdGetError(void);
HDstring hdGetErrorString(HDerror code);
void hdEnable(HDenum cap);
void hdDisable(HDenum cap);
void hdSetSchedulerRate(HDulong hz);
HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback cb, void *data, HDushort prio);
void hdStartScheduler(void);
void hdStopScheduler(void);
void hdUnschedule(HDSchedulerHandle h);
void hdDisableDevice(HHD h);
HDenum hdCheckCalibration(void);
void hdUpdateCalibration(HDenum style);
#endif
"""

LIBHD_C = r"""
/* A stub libHD with a real 1 kHz scheduler thread (bench/hd_stub.py says what it records). */
#define _GNU_SOURCE
#include <HD/hd.h>
#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define LD(x) __atomic_load_n(&(x), __ATOMIC_RELAXED)
#define ST(x, v) __atomic_store_n(&(x), (v), __ATOMIC_RELAXED)
#define ADD(x, v) __atomic_fetch_add(&(x), (v), __ATOMIC_RELAXED)
#define NBINS 20000     /* 1 us bins to 20 ms; the last one holds everything above */
#define NWORST 16
#define NSLOTS 8

typedef struct { int64_t t_ns, wall_ns, interval_ns, late_ns, prev_cb_ns; int cpu, prev_cpu; } gap_t;

static uint64_t h_interval[NBINS], h_cb[NBINS];
static uint64_t n_intervals, n_over_2ms, n_over_1500us, n_ticks, n_callbacks, n_missed;
/* Whose gap: an interval over 2 ms after a tick whose callbacks took over 1 ms was (at least
   partly) the callback's own time; any other, the wake-up arriving late (the host). */
static uint64_t n_over_2ms_after_long_cb, n_cb_over_1ms, n_cb_over_2ms;
static int64_t int_max_ns, int_min_ns = INT64_MAX, cb_max_ns, late_max_ns, int_sum_ns;
static gap_t worst[NWORST];
static int n_worst;
static pthread_mutex_t worst_mu = PTHREAD_MUTEX_INITIALIZER;  /* taken only for a gap > 1.5 ms */

static uint64_t n_force_sets, n_force_nonzero, n_errors_read, n_enable, n_disable, n_frames;
static double force_max_N, force_last[3];
static HDulong rate_hz = 1000;
static int64_t t0_ns;
static volatile int stop_flag, running;
static pthread_t servo_th, report_th;
static pthread_mutex_t report_mu = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t report_cv = PTHREAD_COND_INITIALIZER;
static int policy_got = SCHED_OTHER, prio_got, prio_err;

static struct { HDSchedulerCallback cb; void *data; } slots[NSLOTS];

static int64_t mono_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}
static int64_t wall_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}
static void bin(uint64_t *h, int64_t ns) {
    int64_t us = ns / 1000;
    ADD(h[us < 0 ? 0 : us >= NBINS ? NBINS - 1 : us], 1);
}

/* The histograms are touched page by page up front: otherwise each new longest gap faults in a
   page of them, and the bridge's resident memory grows with the stub's record, not the bridge. */
static void prefault(void) {
    for (size_t i = 0; i < NBINS; i += 512) { ST(h_interval[i], LD(h_interval[i])); ST(h_cb[i], LD(h_cb[i])); }
}

/* ---- the device: calibrated, no errors, a stroke along the bridge's x every 2 s ---- */
HHD hdInitDevice(const char *name) { (void)name; t0_ns = mono_ns(); prefault(); return 1; }
HHD hdGetCurrentDevice(void) { return 1; }
void hdBeginFrame(HHD h) { (void)h; ADD(n_frames, 1); }
void hdEndFrame(HHD h) { (void)h; }
void hdGetDoublev(HDenum p, HDdouble *v) {
    double t = (double)(mono_ns() - t0_ns) * 1e-9, w = 2.0 * M_PI / 2.0;
    v[0] = v[1] = v[2] = 0.0;
    if (p == HD_CURRENT_POSITION) v[2] = -25.0 * (1.0 - cos(w * t));   /* mm: bridge x 0..50 mm */
    else if (p == HD_CURRENT_VELOCITY) v[2] = -25.0 * w * sin(w * t);  /* mm/s */
}
void hdGetIntegerv(HDenum p, HDint *v) { *v = p == HD_CALIBRATION_STYLE ? 4 : 0; }
void hdSetDoublev(HDenum p, const HDdouble *v) {
    if (p != HD_CURRENT_FORCE) return;
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    ADD(n_force_sets, 1);
    if (n > 0.0) ADD(n_force_nonzero, 1);
    if (n > force_max_N) force_max_N = n;
    memcpy(force_last, v, sizeof force_last);
}
HDErrorInfo hdGetError(void) { HDErrorInfo e = {HD_SUCCESS, 0, 1}; ADD(n_errors_read, 1); return e; }
HDstring hdGetErrorString(HDerror code) { return code == HD_SUCCESS ? "HD_SUCCESS" : "HD_STUB_ERROR"; }
void hdEnable(HDenum cap) { if (cap == HD_FORCE_OUTPUT) ADD(n_enable, 1); }
void hdDisable(HDenum cap) { if (cap == HD_FORCE_OUTPUT) ADD(n_disable, 1); }
void hdSetSchedulerRate(HDulong hz) { if (hz > 0) rate_hz = hz; }
void hdDisableDevice(HHD h) { (void)h; }
HDenum hdCheckCalibration(void) { return HD_CALIBRATION_OK; }
void hdUpdateCalibration(HDenum style) { (void)style; }

HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback cb, void *data, HDushort prio) {
    (void)prio;
    for (int i = 0; i < NSLOTS; i++)
        if (!__atomic_load_n(&slots[i].cb, __ATOMIC_ACQUIRE)) {
            slots[i].data = data;
            __atomic_store_n(&slots[i].cb, cb, __ATOMIC_RELEASE);
            return (HDSchedulerHandle)(i + 1);
        }
    return 0;
}
void hdUnschedule(HDSchedulerHandle h) {
    if (h >= 1 && h <= NSLOTS) __atomic_store_n(&slots[h - 1].cb, (HDSchedulerCallback)0, __ATOMIC_RELEASE);
}

/* ---- the servo thread ---- */
static void note_gap(int64_t t, int64_t interval, int64_t late, int64_t prev_cb, int cpu, int prev_cpu) {
    pthread_mutex_lock(&worst_mu);
    int k = n_worst < NWORST ? n_worst++ : -1;
    if (k < 0) {  /* replace the smallest kept */
        k = 0;
        for (int i = 1; i < NWORST; i++) if (worst[i].interval_ns < worst[k].interval_ns) k = i;
        if (worst[k].interval_ns >= interval) k = -1;
    }
    if (k >= 0) worst[k] = (gap_t){t - t0_ns, wall_ns(), interval, late, prev_cb, cpu, prev_cpu};
    pthread_mutex_unlock(&worst_mu);
}

static void *servo_main(void *arg) {
    (void)arg;
    int64_t period = 1000000000LL / (int64_t)rate_hz, prev_start = -1, prev_cb = 0;
    int prev_cpu = -1;
    int64_t next = mono_ns() + period;
    while (!stop_flag) {
        struct timespec ts = {(time_t)(next / 1000000000LL), (long)(next % 1000000000LL)};
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {}
        if (stop_flag) break;
        int64_t start = mono_ns(), late = start - next;
        int cpu = sched_getcpu();
        if (late > LD(late_max_ns)) ST(late_max_ns, late);
        next += period;
        if (late >= period) {  /* missed deadlines are skipped, never run in a burst */
            ADD(n_missed, (uint64_t)(late / period));
            next += (late / period) * period;
        }
        ADD(n_ticks, 1);
        int ran = 0;
        for (int i = 0; i < NSLOTS; i++) {
            HDSchedulerCallback cb = __atomic_load_n(&slots[i].cb, __ATOMIC_ACQUIRE);
            if (!cb) continue;
            ran++;
            if (cb(slots[i].data) == HD_CALLBACK_DONE)
                __atomic_compare_exchange_n(&slots[i].cb, &cb, (HDSchedulerCallback)0, 0, __ATOMIC_RELEASE,
                                            __ATOMIC_RELAXED);
        }
        if (!ran) { prev_start = -1; continue; }  /* nothing scheduled: no servo interval */
        int64_t dur = mono_ns() - start;
        ADD(n_callbacks, (uint64_t)ran);
        bin(h_cb, dur);
        if (dur > LD(cb_max_ns)) ST(cb_max_ns, dur);
        if (dur > 1000000) ADD(n_cb_over_1ms, 1);
        if (dur > 2000000) ADD(n_cb_over_2ms, 1);
        if (prev_start >= 0) {
            int64_t iv = start - prev_start;
            bin(h_interval, iv);
            ADD(n_intervals, 1);
            ADD(int_sum_ns, iv);
            if (iv > LD(int_max_ns)) ST(int_max_ns, iv);
            if (iv < LD(int_min_ns)) ST(int_min_ns, iv);
            if (iv > 2000000) { ADD(n_over_2ms, 1); if (prev_cb > 1000000) ADD(n_over_2ms_after_long_cb, 1); }
            if (iv > 1500000) { ADD(n_over_1500us, 1); note_gap(start, iv, late, prev_cb, cpu, prev_cpu); }
        }
        prev_start = start;
        prev_cb = dur;
        prev_cpu = cpu;
    }
    return NULL;
}

/* ---- the record ---- */
static double pct(const uint64_t *h, double q) {  /* the bin centre (us) of rank round(q (n - 1)) */
    uint64_t n = 0;
    for (int i = 0; i < NBINS; i++) n += LD(h[i]);
    if (!n) return -1.0;
    uint64_t rank = (uint64_t)llround(q * (double)(n - 1)), c = 0;
    for (int i = 0; i < NBINS; i++) { c += LD(h[i]); if (c > rank) return i + 0.5; }
    return NBINS - 0.5;
}

static void write_stats(const char *why) {
    const char *path = getenv("HD_STUB_STATS");
    if (!path || !*path) return;
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    FILE *f = fopen(tmp, "w");
    if (!f) return;
    uint64_t ni = LD(n_intervals);
    fprintf(f, "{\"why\": \"%s\", \"t_s\": %.3f, \"rate_hz\": %lu, \"policy\": \"%s\", \"priority\": %d, "
            "\"priority_error\": %d,\n", why, (double)(mono_ns() - t0_ns) * 1e-9, (unsigned long)rate_hz,
            policy_got == SCHED_FIFO ? "fifo" : "other", prio_got, prio_err);
    fprintf(f, " \"ticks\": %llu, \"missed_ticks\": %llu, \"callbacks\": %llu, \"intervals\": %llu,\n",
            (unsigned long long)LD(n_ticks), (unsigned long long)LD(n_missed), (unsigned long long)LD(n_callbacks),
            (unsigned long long)ni);
    fprintf(f, " \"interval_us\": {\"min\": %.1f, \"mean\": %.2f, \"p50\": %.1f, \"p90\": %.1f, \"p99\": %.1f, "
            "\"p999\": %.1f, \"p9999\": %.1f, \"max\": %.1f},\n", ni ? LD(int_min_ns) / 1e3 : -1.0,
            ni ? (double)LD(int_sum_ns) / (double)ni / 1e3 : -1.0, pct(h_interval, 0.5), pct(h_interval, 0.9),
            pct(h_interval, 0.99), pct(h_interval, 0.999), pct(h_interval, 0.9999), LD(int_max_ns) / 1e3);
    fprintf(f, " \"over_2ms\": %llu, \"over_1500us\": %llu, \"late_max_us\": %.1f,\n",
            (unsigned long long)LD(n_over_2ms), (unsigned long long)LD(n_over_1500us), LD(late_max_ns) / 1e3);
    fprintf(f, " \"callback_us\": {\"p50\": %.1f, \"p99\": %.1f, \"p999\": %.1f, \"max\": %.1f},\n",
            pct(h_cb, 0.5), pct(h_cb, 0.99), pct(h_cb, 0.999), LD(cb_max_ns) / 1e3);
    fprintf(f, " \"callback_over_1ms\": %llu, \"callback_over_2ms\": %llu, \"over_2ms_after_long_callback\": %llu,\n",
            (unsigned long long)LD(n_cb_over_1ms), (unsigned long long)LD(n_cb_over_2ms),
            (unsigned long long)LD(n_over_2ms_after_long_cb));
    fprintf(f, " \"frames\": %llu, \"force_sets\": %llu, \"force_nonzero\": %llu, \"force_max_N\": %.6g, "
            "\"force_last_hd_N\": [%.6g, %.6g, %.6g], \"errors_read\": %llu, \"errors_returned\": 0, "
            "\"force_enables\": %llu, \"force_disables\": %llu,\n",
            (unsigned long long)LD(n_frames), (unsigned long long)LD(n_force_sets),
            (unsigned long long)LD(n_force_nonzero), force_max_N, force_last[0], force_last[1], force_last[2],
            (unsigned long long)LD(n_errors_read), (unsigned long long)LD(n_enable),
            (unsigned long long)LD(n_disable));
    fprintf(f, " \"worst_gaps\": [");
    pthread_mutex_lock(&worst_mu);
    for (int i = 0; i < n_worst; i++)
        fprintf(f, "%s{\"t_s\": %.3f, \"unix_s\": %.3f, \"interval_us\": %.1f, \"wake_late_us\": %.1f, "
                "\"prev_callback_us\": %.1f, \"cpu\": %d, \"prev_cpu\": %d}", i ? ", " : "", worst[i].t_ns * 1e-9,
                worst[i].wall_ns * 1e-9, worst[i].interval_ns / 1e3, worst[i].late_ns / 1e3,
                worst[i].prev_cb_ns / 1e3, worst[i].cpu, worst[i].prev_cpu);
    pthread_mutex_unlock(&worst_mu);
    fprintf(f, "],\n \"interval_hist_us\": {");  /* sparse: bin (us) -> count */
    int first = 1;
    for (int i = 0; i < NBINS; i++) {
        uint64_t c = LD(h_interval[i]);
        if (c) { fprintf(f, "%s\"%d\": %llu", first ? "" : ", ", i, (unsigned long long)c); first = 0; }
    }
    fprintf(f, "}}\n");
    fclose(f);
    rename(tmp, path);
}

static void *report_main(void *arg) {
    (void)arg;
    pthread_mutex_lock(&report_mu);
    while (!stop_flag) {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        ts.tv_sec += 10;
        pthread_cond_timedwait(&report_cv, &report_mu, &ts);
        if (!stop_flag) write_stats("periodic");
    }
    pthread_mutex_unlock(&report_mu);
    return NULL;
}

void hdStartScheduler(void) {
    if (running) return;
    if (!t0_ns) t0_ns = mono_ns();
    stop_flag = 0;
    pthread_attr_t a;
    pthread_attr_init(&a);
    const char *p = getenv("HD_STUB_PRIORITY");
    int prio = p && *p ? atoi(p) : 2;
    if (prio > 0) {
        struct sched_param sp = {.sched_priority = prio};
        pthread_attr_setinheritsched(&a, PTHREAD_EXPLICIT_SCHED);
        pthread_attr_setschedpolicy(&a, SCHED_FIFO);
        pthread_attr_setschedparam(&a, &sp);
    }
    int rc = pthread_create(&servo_th, &a, servo_main, NULL);
    if (rc != 0 && prio > 0) {  /* not permitted: an ordinary thread, and say so in the record */
        prio_err = rc;
        rc = pthread_create(&servo_th, NULL, servo_main, NULL);
    }
    pthread_attr_destroy(&a);
    if (rc != 0) { fprintf(stderr, "libHD stub: cannot start the scheduler: %s\n", strerror(rc)); return; }
    struct sched_param got;
    pthread_getschedparam(servo_th, &policy_got, &got);
    prio_got = got.sched_priority;
    running = 1;
    pthread_create(&report_th, NULL, report_main, NULL);
}

void hdStopScheduler(void) {
    if (!running) return;
    pthread_mutex_lock(&report_mu);
    stop_flag = 1;
    pthread_cond_signal(&report_cv);
    pthread_mutex_unlock(&report_mu);
    pthread_join(servo_th, NULL);
    pthread_join(report_th, NULL);
    running = 0;
    write_stats("stopped");
}
"""

FAKE_HD_PY = '''"""A stand-in pyOpenHaptics.hd (bench/hd_stub.py): the stub libHD at $HD_STUB_LIB, through ctypes."""
import ctypes
import os

from .hd_define import HD_CURRENT_BUTTONS, HD_CURRENT_FORCE
from .hdu_matrix import hduVector3Dd


class HDErrorInfo(ctypes.Structure):
    _fields_ = [("errorCode", ctypes.c_uint), ("internalErrorCode", ctypes.c_int), ("hHD", ctypes.c_uint)]


_lib_hd = ctypes.CDLL(os.environ["HD_STUB_LIB"])
_lib_hd.hdGetError.restype = HDErrorInfo
_lib_hd.hdGetCurrentDevice.restype = ctypes.c_uint
_lib_hd.hdBeginFrame.argtypes = _lib_hd.hdEndFrame.argtypes = [ctypes.c_uint]
_lib_hd.hdGetDoublev.argtypes = [ctypes.c_uint, ctypes.POINTER(ctypes.c_double)]
_lib_hd.hdSetDoublev.argtypes = [ctypes.c_uint, ctypes.POINTER(ctypes.c_double)]
_lib_hd.hdGetIntegerv.argtypes = [ctypes.c_uint, ctypes.POINTER(ctypes.c_int)]


def get_current_device():
    return _lib_hd.hdGetCurrentDevice()


def begin_frame(h):
    _lib_hd.hdBeginFrame(h)


def end_frame(h):
    _lib_hd.hdEndFrame(h)


def _get_doublev(code, dtype):
    v = dtype()
    _lib_hd.hdGetDoublev(code, ctypes.cast(v, ctypes.POINTER(ctypes.c_double)))
    return v


def _get_integerv(code, dtype):
    v = dtype()
    _lib_hd.hdGetIntegerv(code, ctypes.byref(v))
    return v


def _get_error():
    return _lib_hd.hdGetError()


def get_buttons():
    return _get_integerv(HD_CURRENT_BUTTONS, ctypes.c_int).value


def set_force(f):
    _lib_hd.hdSetDoublev(HD_CURRENT_FORCE, hduVector3Dd(*f))
'''

FAKE_FILES = {
    "__init__.py": '"""A stand-in pyOpenHaptics over the stub libHD (bench/hd_stub.py)."""\n'
                   "from . import hd, hd_define, hdu_matrix  # noqa: F401\n",
    "hd_define.py": "HD_CURRENT_BUTTONS = 0x2000\nHD_CURRENT_POSITION = 0x2050\nHD_CURRENT_VELOCITY = 0x2051\n"
                    "HD_CURRENT_FORCE = 0x2700\n",
    "hdu_matrix.py": "import ctypes\n\nhduVector3Dd = ctypes.c_double * 3\n",
    "hd.py": FAKE_HD_PY,
}


def write_header(root: Path) -> Path:
    """``root/HD/hd.h``; returns ``root`` (the directory to ``-I``)."""
    (root / "HD").mkdir(parents=True, exist_ok=True)
    (root / "HD" / "hd.h").write_text(HD_H)
    return root


def write_fake_pyopenhaptics(root: Path) -> Path:
    """``root/pyOpenHaptics/``; returns ``root`` (the directory to put on PYTHONPATH)."""
    pkg = root / "pyOpenHaptics"
    pkg.mkdir(parents=True, exist_ok=True)
    for name, text in FAKE_FILES.items():
        (pkg / name).write_text(text)
    return root
