/*
 * omni_servo.c -- tools/omni_bridge.py's servo tick in C (``--servo c``, the default where a C
 * compiler is found). Why: OpenHaptics calls the servo from its own thread; a Python callback must
 * take the GIL at every tick, so it waits whenever another Python thread holds it (a main thread
 * descheduled by a busy host, a long C call, a switch interval), and its own ~100 us of bytecode
 * grow a long tail on a loaded host. This tick never touches Python: the scheduler calls
 * ``ob_servo`` directly. tools/omni_bridge.py builds this file at first use with the system cc,
 * loads it with ctypes, hands it libHD's functions (``ob_api_t``) and reads its counters and events
 * from the main thread (``CompiledServo.sync``), so the bridge's output is what the Python tick gives.
 *
 * It is ``Servo.tick`` + ``common.bridge.protocol.BridgeDevice`` + ``ForceLimiter`` line for line
 * (same order of HD calls, same checks in the same order, same arithmetic, same counters); the
 * tests run both against the same scripts and compare (tests/test_omni_bridge.py).
 *
 * Threads: the servo thread writes everything here; the main thread only reads counters (racy
 * but harmless: 64-bit aligned words), drains the two single-producer rings, and sets ``stopping``.
 */

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <stdint.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>

#define BRIDGE_VERSION 1
#define MSG_STATE 1
#define MSG_FORCE 2
#define STATE_B 72
#define FORCE_B 64
#define MAX_DATAGRAM_B 2048 /* the Python bridge's recvfrom(2048): longer datagrams are truncated */
#define STATUS_FORCE_ON 1u
#define STATUS_CLAMPED 2u
#define STATUS_WATCHDOG 4u
#define HD_CURRENT_BUTTONS 0x2000
#define HD_CURRENT_POSITION 0x2050
#define HD_CURRENT_VELOCITY 0x2051
#define HD_CURRENT_FORCE 0x2700
#define HD_FORCE_OUTPUT 0x4000
#define HD_CALIBRATION_OK 0x5000
#define HD_CALIBRATION_NEEDS_UPDATE 0x5001
#define HD_CALIBRATION_NEEDS_MANUAL_INPUT 0x5002
#define HD_WARM_MOTORS 0x0200
#define HD_CALLBACK_DONE 0
#define HD_CALLBACK_CONTINUE 1
#define MAX_ERRORS_PER_FRAME 8
#define RAMP_MAX_DT_NS 5000000LL /* ForceLimiter: a tick counts 5 ms at most */
#define N_HD_CODES 32
#define RTT_RING 16384 /* 16 s of round trips at 1 kHz: the main thread drains it every 50 ms */
#define NOTE_RING 256

#define LD(x) __atomic_load_n(&(x), __ATOMIC_ACQUIRE)
#define ST(x, v) __atomic_store_n(&(x), (v), __ATOMIC_RELEASE)

typedef struct { unsigned errorCode; int internalErrorCode; unsigned hHD; } hd_error_t;

/* libHD's functions, as pyOpenHaptics' handle has them (or a test's stand-ins). */
typedef struct {
    unsigned (*get_current_device)(void);
    void (*begin_frame)(unsigned);
    void (*end_frame)(unsigned);
    void (*get_doublev)(unsigned, double *);
    void (*get_integerv)(unsigned, int *);
    void (*set_doublev)(unsigned, const double *);
    hd_error_t (*get_error)(void);
    unsigned (*check_calibration)(void);
    void (*update_calibration)(unsigned);
    void (*enable)(unsigned);
    void (*disable)(unsigned);
    int64_t (*clock)(void); /* NULL: CLOCK_MONOTONIC, as time.monotonic_ns */
} ob_api_t;

/* The counters, in this order (CompiledServo.COUNTERS). */
enum { C_SENT, C_ANSWERED, C_RECEIVED, C_STALE, C_OUT_OF_ORDER, C_FOREIGN, C_DOWNLINK_LOST, C_WATCHDOG_TRIPS,
       C_CLAMPED_TICKS, C_DERATED_TICKS, C_RAMPED_TICKS, C_SEND_ERRORS, C_UNCALIBRATED_TICKS,
       C_BAD_SHORT, C_BAD_OVERSIZED, C_BAD_MAGIC, C_BAD_VERSION, C_BAD_TYPE, C_BAD_NONFINITE, C_RTT_DROPPED,
       N_COUNTERS };
enum { K_SHORT, K_OVERSIZED, K_MAGIC, K_VERSION, K_TYPE, K_NONFINITE, N_KINDS, K_OK = -1 };
/* Notices, said in the order they happen (the Python servo's Notices calls). */
enum { N_CAL_OK = 1, N_INKWELL, N_BAD, N_FOREIGN, N_HD_RECOVERABLE, N_FATAL, N_NONFINITE_STATE };

typedef struct { uint32_t what, code; uint32_t addr, port; } note_t;           /* addr, port: network order */
typedef struct { int64_t rtt_ns; int64_t hold_us; } rtt_t;

typedef struct {
    /* set by Python before the scheduler starts */
    ob_api_t hd;
    int sock;
    struct sockaddr_in master;
    int64_t watchdog_ns, error_hold_ns, decimate;
    double peak_N, continuous_N, ramp_N_per_s, tau_s, knee;
    volatile int32_t stopping;    /* set by the main thread: zero force from now on */
    int32_t calib_style;          /* HD_CALIBRATION_STYLE, for hdUpdateCalibration */
    /* the servo's state */
    int32_t calibrated, reenable, tripped, clamped, have_cmd, have_echo, have_t, inkwell_said, foreign_said;
    int32_t downlink_touched;
    uint32_t seq, first_echo, last_echo;
    uint32_t cmd_seq, cmd_valid_us;
    int64_t cmd_echo_t_ns, cmd_rx_ns, suspended_until_ns, k, t_ns;
    double cmd_force[3], heat, last_f[3];
    double bad_pos[3], bad_vel[3]; /* a non-finite state read from the device: why the servo stopped */
    volatile uint32_t failed;     /* the first fatal HD code (0: running); failed_set says it is one */
    volatile int32_t failed_set;
    uint64_t counters[N_COUNTERS];
    uint32_t hd_codes[N_HD_CODES];
    uint64_t hd_counts[N_HD_CODES];
    int32_t n_hd_codes;
    uint32_t hd_said[N_HD_CODES];
    int32_t n_hd_said;
    uint32_t bad_said;            /* bit k: the first datagram of kind k is kept below */
    uint32_t bad_len[N_KINDS];
    uint32_t bad_addr[N_KINDS], bad_port[N_KINDS];
    uint8_t bad_data[N_KINDS][MAX_DATAGRAM_B];
    /* single-producer rings: the servo writes head, the main thread tail */
    uint64_t rtt_head, rtt_tail, note_head, note_tail;
    rtt_t rtt[RTT_RING];
    note_t notes[NOTE_RING];
} ob_t;

size_t ob_size(void) { return sizeof(ob_t); }

static int64_t mono_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void note(ob_t *s, uint32_t what, uint32_t code, const struct sockaddr_in *from) {
    uint64_t h = s->note_head;
    if (h - LD(s->note_tail) >= NOTE_RING) return;  /* the main thread is gone: nothing to say it to */
    note_t *n = &s->notes[h % NOTE_RING];
    n->what = what;
    n->code = code;
    n->addr = from ? from->sin_addr.s_addr : 0;
    n->port = from ? from->sin_port : 0;
    ST(s->note_head, h + 1);
}

static void count_hd(ob_t *s, uint32_t code) {
    for (int i = 0; i < s->n_hd_codes; i++)
        if (s->hd_codes[i] == code) { s->hd_counts[i]++; return; }
    if (s->n_hd_codes < N_HD_CODES) {
        s->hd_codes[s->n_hd_codes] = code;
        s->hd_counts[s->n_hd_codes] = 1;
        ST(s->n_hd_codes, s->n_hd_codes + 1);
    }
}

/* ---- the protocol: common.bridge.protocol.decode + decode_force, the same checks in order ---- */
static uint32_t get_u32(const uint8_t *p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }
static uint64_t get_u64(const uint8_t *p) { return (uint64_t)get_u32(p) | (uint64_t)get_u32(p + 4) << 32; }
static double get_f64(const uint8_t *p) { uint64_t v = get_u64(p); double d; memcpy(&d, &v, 8); return d; }
static void put_u32(uint8_t *p, uint32_t v) { for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i)); }
static void put_u64(uint8_t *p, uint64_t v) { put_u32(p, (uint32_t)v); put_u32(p + 4, (uint32_t)(v >> 32)); }
static void put_f64(uint8_t *p, double d) { uint64_t v; memcpy(&v, &d, 8); put_u64(p, v); }

static int decode_force(const uint8_t *p, size_t n) {
    if (n < 4) return K_SHORT;
    if (p[0] != 'T' || p[1] != 'B') return K_MAGIC;
    if (p[2] != BRIDGE_VERSION) return K_VERSION;
    if (n > MAX_DATAGRAM_B) return K_OVERSIZED;
    size_t size = p[3] == MSG_STATE ? STATE_B : p[3] == MSG_FORCE ? FORCE_B : 0;
    if (!size) return K_TYPE;
    if (n != size) return n < size ? K_SHORT : K_OVERSIZED;
    int first = p[3] == MSG_STATE ? 16 : 32, count = p[3] == MSG_STATE ? 6 : 3;
    for (int i = 0; i < count; i++)
        if (!isfinite(get_f64(p + first + 8 * i))) return K_NONFINITE;
    return p[3] == MSG_STATE ? K_TYPE : K_OK;  /* a device state sent to the device */
}

static int seq_newer(uint32_t a, uint32_t b) { uint32_t d = a - b; return d != 0 && d < 0x80000000u; }

/* ---- ForceLimiter ---- */
static double limit_N(const ob_t *s) {
    double c = s->continuous_N;
    if (s->heat <= s->knee * c * c) return s->peak_N;
    double x = (s->heat - s->knee * c * c) / ((1.0 - s->knee) * c * c);
    if (x > 1.0) x = 1.0;
    return sqrt(s->peak_N * s->peak_N + (c * c - s->peak_N * s->peak_N) * x);
}

static void render(ob_t *s, const double f[3], int64_t now) {
    if (s->have_t) {
        int64_t dt = now - s->t_ns > 0 ? now - s->t_ns : 0;
        double a = -expm1(-(double)dt * 1e-9 / s->tau_s);
        s->heat += (f[0] * f[0] + f[1] * f[1] + f[2] * f[2] - s->heat) * a;
    }
    memcpy(s->last_f, f, sizeof s->last_f);
    s->t_ns = now;
    s->have_t = 1;
}

/* clamp_norm: 1 when cut */
static int clamp_norm(double f[3], double f_max) {
    double n = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    if (n <= f_max) return 0;
    double k = f_max / n;
    for (int i = 0; i < 3; i++) f[i] *= k;
    return 1;
}

/* ForceLimiter.apply; returns the counter of why it cut, or -1 */
static int apply(ob_t *s, double f[3], int64_t now) {
    int why = -1;
    double lim = limit_N(s);
    if (clamp_norm(f, lim)) why = lim >= s->peak_N ? C_CLAMPED_TICKS : C_DERATED_TICKS;
    int64_t dt_ns = 0;
    if (s->have_t) {
        dt_ns = now - s->t_ns > 0 ? now - s->t_ns : 0;
        if (dt_ns > RAMP_MAX_DT_NS) dt_ns = RAMP_MAX_DT_NS;
    }
    double d[3] = {f[0] - s->last_f[0], f[1] - s->last_f[1], f[2] - s->last_f[2]};
    if (clamp_norm(d, s->ramp_N_per_s * ((double)dt_ns * 1e-9))) {
        for (int i = 0; i < 3; i++) f[i] = s->last_f[i] + d[i];
        why = C_RAMPED_TICKS;
    }
    render(s, f, now);
    return why;
}

/* ---- BridgeDevice ---- */
static void on_datagram(ob_t *s, const uint8_t *p, size_t n, const struct sockaddr_in *from, int64_t now) {
    int kind = decode_force(p, n);
    if (kind != K_OK) {
        s->counters[C_BAD_SHORT + kind]++;
        if (!(s->bad_said & (1u << kind))) {  /* notices.once(kind): the main thread re-decodes it */
            memcpy(s->bad_data[kind], p, n);
            s->bad_len[kind] = (uint32_t)n;
            s->bad_said |= 1u << kind;
            note(s, N_BAD, (uint32_t)kind, from);
        }
        return;
    }
    if (from->sin_addr.s_addr != s->master.sin_addr.s_addr || from->sin_port != s->master.sin_port) {
        s->counters[C_FOREIGN]++;
        if (!s->foreign_said) { s->foreign_said = 1; note(s, N_FOREIGN, 0, from); }
        return;
    }
    uint32_t seq = get_u32(p + 4), echo = get_u32(p + 8), valid_us = get_u32(p + 12), hold_us = get_u32(p + 60);
    int64_t echo_t = (int64_t)get_u64(p + 16);
    if (s->have_cmd && !seq_newer(seq, s->cmd_seq)) { s->counters[C_OUT_OF_ORDER]++; return; }
    if (!s->have_echo || seq_newer(echo, s->last_echo)) {  /* the first answer to that state: a round trip */
        uint64_t h = s->rtt_head;
        if (h - LD(s->rtt_tail) < RTT_RING) {
            s->rtt[h % RTT_RING] = (rtt_t){now - echo_t, (int64_t)hold_us};
            ST(s->rtt_head, h + 1);
        } else {
            s->counters[C_RTT_DROPPED]++;
        }
        s->counters[C_ANSWERED]++;
        if (!s->have_echo) s->first_echo = echo;
        s->last_echo = echo;
        s->have_echo = 1;
    }
    if (s->have_cmd) {
        s->counters[C_DOWNLINK_LOST] += (uint32_t)(seq - s->cmd_seq) - 1u;
        s->downlink_touched = 1;
    }
    s->cmd_seq = seq;
    s->cmd_valid_us = valid_us;
    s->cmd_echo_t_ns = echo_t;
    for (int i = 0; i < 3; i++) s->cmd_force[i] = get_f64(p + 32 + 8 * i);
    s->have_cmd = 1;
    s->cmd_rx_ns = now;
    if (now > echo_t + (int64_t)valid_us * 1000) s->counters[C_STALE]++;
    else s->counters[C_RECEIVED]++;
}

static void force(ob_t *s, int64_t now, double f[3]) {
    int ok = s->have_cmd && now <= s->cmd_echo_t_ns + (int64_t)s->cmd_valid_us * 1000 &&
             now - s->cmd_rx_ns <= s->watchdog_ns;
    f[0] = f[1] = f[2] = 0.0;
    if (!ok && !s->tripped) { s->tripped = 1; s->counters[C_WATCHDOG_TRIPS]++; }
    if (!ok || now < s->suspended_until_ns) {
        s->clamped = 0;
        render(s, f, now);
        return;
    }
    s->tripped = 0;
    memcpy(f, s->cmd_force, 3 * sizeof f[0]);
    int why = apply(s, f, now);
    s->clamped = why >= 0;
    if (why >= 0) s->counters[why]++;
}

/* ---- Servo ---- */
static int calibration(ob_t *s, int64_t now) {
    unsigned status = s->hd.check_calibration();
    if (status == HD_CALIBRATION_OK) {
        if (!s->calibrated) { s->calibrated = 1; note(s, N_CAL_OK, 0, NULL); }
        return 1;
    }
    s->calibrated = 0;
    s->counters[C_UNCALIBRATED_TICKS]++;
    if (status == HD_CALIBRATION_NEEDS_UPDATE) s->hd.update_calibration((unsigned)s->calib_style);
    else if (status == HD_CALIBRATION_NEEDS_MANUAL_INPUT && !s->inkwell_said) {
        s->inkwell_said = 1;
        note(s, N_INKWELL, 0, NULL);
    }
    double zero[3] = {0.0, 0.0, 0.0};
    s->hd.begin_frame(s->hd.get_current_device());
    s->hd.set_doublev(HD_CURRENT_FORCE, zero);
    s->hd.end_frame(s->hd.get_current_device());
    render(s, zero, now);
    return 0;
}

/* 1: carry on; 0: stop (a fatal code) */
static int on_errors(ob_t *s, const unsigned *codes, int n, int64_t now) {
    uint32_t fatal = 0;
    int have_fatal = 0;
    for (int i = 0; i < n; i++) {
        unsigned code = codes[i];
        count_hd(s, code);
        int recoverable = (code >= 0x0200 && code <= 0x0204) || (code >= 0x0400 && code <= 0x0402);
        if (!recoverable) {
            if (!have_fatal) { fatal = code; have_fatal = 1; }
            continue;
        }
        if (code == HD_WARM_MOTORS) {  /* ForceLimiter.warm */
            double h = 2.0 * s->continuous_N * s->continuous_N;
            if (s->heat < h) s->heat = h;
        }
        if (now + s->error_hold_ns > s->suspended_until_ns) s->suspended_until_ns = now + s->error_hold_ns;
        s->reenable = 1;
        int said = 0;
        for (int j = 0; j < s->n_hd_said; j++) said |= s->hd_said[j] == code;
        if (!said && s->n_hd_said < N_HD_CODES) {
            s->hd_said[s->n_hd_said++] = code;
            note(s, N_HD_RECOVERABLE, code, NULL);
        }
    }
    if (have_fatal) {  /* Servo.fail: say why, then no force whatever state the library is in */
        s->failed = fatal;
        ST(s->failed_set, 1);
        note(s, N_FATAL, fatal, NULL);
        s->hd.disable(HD_FORCE_OUTPUT);
        return 0;
    }
    return 1;
}

static int64_t now_of(const ob_t *s) { return s->hd.clock ? s->hd.clock() : mono_ns(); }

/* Servo.tick: 1 to continue, 0 to stop. */
static int tick(ob_t *s) {
    int64_t now = now_of(s);
    if (!calibration(s, now)) return 1;
    if (s->reenable && now >= s->suspended_until_ns) {
        s->hd.enable(HD_FORCE_OUTPUT);
        s->reenable = 0;
    }
    unsigned h = s->hd.get_current_device();
    s->hd.begin_frame(h);
    uint8_t buf[MAX_DATAGRAM_B];
    for (;;) {  /* 1. drain: the socket is non-blocking; an error (ICMP while the master is down) ends it */
        struct sockaddr_in from;
        socklen_t len = sizeof from;
        ssize_t n = recvfrom(s->sock, buf, sizeof buf, 0, (struct sockaddr *)&from, &len);
        if (n < 0) break;
        on_datagram(s, buf, (size_t)n, &from, now);
    }
    double f[3] = {0.0, 0.0, 0.0};
    int stopping = s->stopping;
    if (stopping) render(s, f, now);
    else force(s, now, f);
    double f_hd[3] = {-f[1], f[2], -f[0]};  /* bridge_to_hd */
    s->hd.set_doublev(HD_CURRENT_FORCE, f_hd);
    double p[3] = {0, 0, 0}, v[3] = {0, 0, 0};
    int buttons = 0;
    s->hd.get_doublev(HD_CURRENT_POSITION, p);
    s->hd.get_doublev(HD_CURRENT_VELOCITY, v);
    s->hd.get_integerv(HD_CURRENT_BUTTONS, &buttons);
    s->hd.end_frame(s->hd.get_current_device());
    unsigned codes[MAX_ERRORS_PER_FRAME];
    int n_codes = 0;
    for (; n_codes < MAX_ERRORS_PER_FRAME; n_codes++) {  /* 4. */
        hd_error_t e = s->hd.get_error();
        if (e.errorCode == 0) break;
        codes[n_codes] = e.errorCode;
    }
    if (n_codes && !on_errors(s, codes, n_codes, now)) return 0;
    if (s->k % s->decimate == 0) {  /* 3. report: BridgeDevice.state */
        uint32_t status = now < s->suspended_until_ns ? 0u : STATUS_FORCE_ON;
        if (s->tripped) status |= STATUS_WATCHDOG;
        if (s->clamped) status |= STATUS_CLAMPED;
        uint8_t out[STATE_B];
        out[0] = 'T'; out[1] = 'B'; out[2] = BRIDGE_VERSION; out[3] = MSG_STATE;
        put_u32(out + 4, s->seq);
        put_u64(out + 8, (uint64_t)now);
        double pos[3] = {-p[2] * 1e-3, -p[0] * 1e-3, p[1] * 1e-3}, vel[3] = {-v[2] * 1e-3, -v[0] * 1e-3, v[1] * 1e-3};
        int bad = 0;
        for (int i = 0; i < 3; i++) bad |= !isfinite(pos[i]) | !isfinite(vel[i]);
        if (bad) {  /* encode_state refuses it and the Python servo stops: the same here, said the same way */
            memcpy(s->bad_pos, pos, sizeof pos);
            memcpy(s->bad_vel, vel, sizeof vel);
            s->failed = 0;
            ST(s->failed_set, 1);
            note(s, N_NONFINITE_STATE, 0, NULL);
            s->hd.disable(HD_FORCE_OUTPUT);
            return 0;
        }
        for (int i = 0; i < 3; i++) put_f64(out + 16 + 8 * i, pos[i]);
        for (int i = 0; i < 3; i++) put_f64(out + 40 + 8 * i, vel[i]);
        put_u32(out + 64, (uint32_t)buttons);
        put_u32(out + 68, status);
        s->seq++;
        s->counters[C_SENT]++;
        if (sendto(s->sock, out, STATE_B, 0, (const struct sockaddr *)&s->master, sizeof s->master) < 0)
            s->counters[C_SEND_ERRORS]++;
    }
    s->k++;
    return 1;
}

/* The HD scheduler's callback: ``hdScheduleAsynchronous(ob_servo, state, priority)``. */
unsigned ob_servo(void *data) { return tick((ob_t *)data) ? HD_CALLBACK_CONTINUE : HD_CALLBACK_DONE; }

/* The main thread's side of the rings: copies up to ``max`` entries out, returns how many. */
int ob_take_rtt(ob_t *s, rtt_t *out, int max) {
    uint64_t t = s->rtt_tail, h = LD(s->rtt_head);
    int n = 0;
    for (; t < h && n < max; t++, n++) out[n] = s->rtt[t % RTT_RING];
    ST(s->rtt_tail, t);
    return n;
}

int ob_take_notes(ob_t *s, note_t *out, int max) {
    uint64_t t = s->note_tail, h = LD(s->note_head);
    int n = 0;
    for (; t < h && n < max; t++, n++) out[n] = s->notes[t % NOTE_RING];
    ST(s->note_tail, t);
    return n;
}
