#!/usr/bin/env python3
"""Reference bridge for a real PHANToM Omni / Geomagic Touch: OpenHaptics <-> the master, UDP.

    pip install -e '.[omni]'           # the project (common/bridge/) + pyOpenHaptics
    python tools/omni_bridge.py --master 127.0.0.1:47110
    teleop run omni                    # in another terminal: the testbed with operator.source=device

Needs OpenHaptics (libHD.so / HD.dll) and the device's driver installed; pyOpenHaptics (PyPI
``pyopenhaptics``) is imported only when the bridge starts, so this file can be read, imported and
tested anywhere. Everything the bridge does happens in the 1 kHz servo callback, in this order,
exactly like ``teleop bridge-sim`` and tools/omni_bridge.c:

  0. check the calibration (hdCheckCalibration; hdUpdateCalibration when it only needs an update):
     until it is OK the force is zero and no state is sent, since positions would be wrong;
  1. drain the socket: every FORCE_COMMAND waiting is checked (magic, version, type, length,
     finite, from the master, newer seq) by ``common.bridge.protocol.BridgeDevice``;
  2. render ``BridgeDevice.force(now)``: zero unless the newest command is still valid
     (``echo_t_dev_ns + valid_us``) and younger than ``--watchdog``; through ``ForceLimiter``:
     clamped to ``--force-max``, ramped at ``--ramp`` N/s (no step on a re-lock or a contact
     onset), within the continuous rating ``--force-continuous`` (RMS over ~20 s); mapped into the
     OpenHaptics frame (``bridge_to_hd``) and set with HD_CURRENT_FORCE;
  3. read HD_CURRENT_POSITION / HD_CURRENT_VELOCITY / HD_CURRENT_BUTTONS, convert mm -> m and the
     OpenHaptics frame -> REP-103 (``hd_to_bridge``), send a DEVICE_STATE (every ``--decimate``-th
     tick: 1 = at the servo rate);
  4. read every HD error of the frame (``hdGetError``), never through pyOpenHaptics' own check,
     which raises KeyError for the codes it does not map and so ended the servo silently. The
     device's own safety trips (warm motors, max force, impulse, velocity) and frame errors are
     reported, the force is zero for ``--error-hold`` s, force output is enabled again and the force
     ramps back (warm motors: at the continuous rating only until they cool); any other error is
     reported, force output is disabled and the servo stops; ``main`` then exits 1.

Where the tick runs (``--servo``): by default in C, tools/omni_servo.c, built with the system cc at
first use and loaded with ctypes (``CompiledServo``): OpenHaptics' thread calls it directly and
never takes the GIL, so nothing the main thread does (or a busy host does to the main thread while
it holds the GIL) delays the servo; it is this file's ``Servo.tick`` in C, tested to render, send,
count and say the same (tests/test_omni_bridge.py), and the main thread brings its counters, round
trips and notices into the same ``BridgeDevice`` every 50 ms. ``--servo python`` (or no compiler,
or a --master that is a host name) runs ``Servo.tick`` as a ctypes callback instead: measured with
the stub libHD, its callbacks wait for the GIL whenever the main thread holds it (docs/bridge.md).

Statistics are bounded running counts (``RunningPercentiles``): the status line each second costs
the same after an hour as after a second (sorting every round trip kept was 4.6 s after an hour,
under the GIL, with the servo waiting behind it).

Frames. OpenHaptics, facing the base: +x right, +y up, +z toward the user, millimetres.
The bridge (ROS REP-103, seen from the user): +x forward (away from the user), +y left, +z up, metres.
So x_b = -z_hd, y_b = -x_hd, z_b = +y_hd (a proper rotation, det +1); forces map the same way
back: f_hd = (-f_y, f_z, -f_x), newtons on both sides.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gc
import hashlib
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script from a checkout: find common/ beside tools/
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common.bridge.protocol import (  # noqa: E402
    OMNI_CONTINUOUS_N,
    OMNI_PEAK_N,
    RAMP_N_PER_S,
    STATUS_FORCE_ON,
    BridgeDevice,
    BridgeError,
    ForceLimiter,
    Vec3,
    decode_force,
)

MM = 1e-3  # OpenHaptics reports millimetres
ZERO: Vec3 = (0.0, 0.0, 0.0)

# OpenHaptics' codes (HD/hdDefines.h), so that every error is named, mapped or not.
HD_ERRORS = {
    0x0100: "HD_INVALID_ENUM", 0x0101: "HD_INVALID_VALUE", 0x0102: "HD_INVALID_OPERATION",
    0x0103: "HD_INVALID_INPUT_TYPE", 0x0104: "HD_BAD_HANDLE",
    0x0200: "HD_WARM_MOTORS", 0x0201: "HD_EXCEEDED_MAX_FORCE", 0x0202: "HD_EXCEEDED_MAX_FORCE_IMPULSE",
    0x0203: "HD_EXCEEDED_MAX_VELOCITY", 0x0204: "HD_FORCE_ERROR",
    0x0300: "HD_DEVICE_FAULT", 0x0301: "HD_DEVICE_ALREADY_INITIATED", 0x0302: "HD_COMM_ERROR",
    0x0303: "HD_COMM_CONFIG_ERROR", 0x0304: "HD_TIMER_ERROR",
    0x0400: "HD_ILLEGAL_BEGIN", 0x0401: "HD_ILLEGAL_END", 0x0402: "HD_FRAME_ERROR",
    0x0500: "HD_INVALID_PRIORITY", 0x0501: "HD_SCHEDULER_FULL", 0x0600: "HD_INVALID_LICENSE",
}
HD_WARM_MOTORS = 0x0200
# The device's own safety trips and frame mistakes: it is still there, so zero, wait, ramp back.
# Anything else (a fault, a lost connection, the scheduler, a licence, a code we do not know) stops.
RECOVERABLE = frozenset((0x0200, 0x0201, 0x0202, 0x0203, 0x0204, 0x0400, 0x0401, 0x0402))
HD_CALIBRATION_OK, HD_CALIBRATION_NEEDS_UPDATE, HD_CALIBRATION_NEEDS_MANUAL_INPUT = 0x5000, 0x5001, 0x5002
HD_CALIBRATION_STYLE = 0x2555
HD_FORCE_OUTPUT = 0x4000
HD_CALLBACK_DONE, HD_CALLBACK_CONTINUE = 0, 1
HD_MAX_SCHEDULER_PRIORITY = (1 << 16) - 1
HD_INVALID_HANDLE = 0xFFFFFFFF
MAX_ERRORS_PER_FRAME = 8  # hdGetError pops one error at a time; a frame rarely has more


def hd_error_name(code: int) -> str:
    return HD_ERRORS.get(code, f"unknown HD error {code:#06x}")


def hd_to_bridge(v_hd: Vec3, unit: float = MM) -> Vec3:
    """An OpenHaptics vector (position mm or velocity mm/s) as a REP-103 vector in SI units."""
    x, y, z = v_hd
    return (-z * unit, -x * unit, y * unit)


def bridge_to_hd(f: Vec3) -> Vec3:
    """A REP-103 force (N) in the OpenHaptics frame (N): the inverse rotation of ``hd_to_bridge``."""
    fx, fy, fz = f
    return (-fy, fz, -fx)


def parse_addr(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise SystemExit(f"omni_bridge: --master {text!r}: expected HOST:PORT")
    return host, int(port)


class Servo:
    """What the servo callback does, with the HD calls handed in (``hd``: begin, end, set_force,
    read, errors, calibration, update_calibration, enable_force, disable_force), so it runs
    without a device. ``tick`` returns False when the servo must stop (``failed`` says why)."""

    def __init__(self, sock: socket.socket, master: tuple[str, int], dev: BridgeDevice, hd_io: Any,
                 decimate: int = 1, error_hold_s: float = 0.5,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.sock = sock
        self.master = master
        self.dev = dev
        self.hd = hd_io
        self.decimate = max(1, decimate)
        self.error_hold_ns = int(error_hold_s * 1e9)
        self.clock = clock
        self.k = 0
        self.stopping = False  # set before closing: render zero for the last ticks
        self.failed: str | None = None
        self.calibrated = False
        self._reenable = False  # force output to enable again once the error hold is over

    def tick(self) -> bool:
        now = self.clock()
        if not self._calibration(now):
            return True
        if self._reenable and now >= self.dev.suspended_until_ns:
            self.hd.enable_force()
            self._reenable = False
        hd = self.hd
        hd.begin()
        self._drain(now)  # 1.
        f = ZERO if self.stopping else self.dev.force(now)
        if self.stopping:
            self.dev.limiter.zero(now)
        hd.set_force(bridge_to_hd(f))  # 2. render (zero when not valid)
        p_mm, v_mm, buttons = hd.read()
        hd.end()
        codes = hd.errors()  # 4.
        if codes and not self._on_errors(codes, now):
            return False
        if self.k % self.decimate == 0:  # 3. report
            on = 0 if now < self.dev.suspended_until_ns else STATUS_FORCE_ON
            data = self.dev.state(now, hd_to_bridge(p_mm), hd_to_bridge(v_mm), buttons, on)
            try:
                self.sock.sendto(data, self.master)
            except OSError:
                self.dev.count("send_errors")
        self.k += 1
        return True

    def _drain(self, now: int) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable while the master is down: not fatal
                return
            self.dev.on_datagram(data, addr, now)

    def _calibration(self, now: int) -> bool:
        """0. True when calibrated; otherwise render zero in a frame of its own and send nothing."""
        hd, dev = self.hd, self.dev
        status = hd.calibration()
        if status == HD_CALIBRATION_OK:
            if not self.calibrated:
                self.calibrated = True
                dev.notices.say("calibration OK: force and states on")
            return True
        self.calibrated = False
        dev.count("uncalibrated_ticks")
        if status == HD_CALIBRATION_NEEDS_UPDATE:
            hd.update_calibration()
        elif status == HD_CALIBRATION_NEEDS_MANUAL_INPUT:
            dev.notices.once("inkwell", "calibration needs manual input: put the stylus in its inkwell "
                                        "(force off, no states sent until then)")
        hd.begin()
        hd.set_force(ZERO)
        hd.end()
        dev.limiter.zero(now)
        return False

    def _on_errors(self, codes: list[int], now: int) -> bool:
        dev = self.dev
        fatal = None
        for code in codes:
            name = hd_error_name(code)
            dev.count(f"hd_error_{code:#06x}")
            if code not in RECOVERABLE:
                fatal = fatal or f"HD error {name} ({code:#06x}): force output disabled, servo stopped"
                continue
            if code == HD_WARM_MOTORS:
                dev.limiter.warm()
            dev.suspend(now + self.error_hold_ns)
            self._reenable = True
            dev.notices.once(name, f"HD error {name} ({code:#06x}): force zero for {self.error_hold_ns / 1e9:g} s, "
                                   "then ramped back (logged once per kind; counted)")
        if fatal is not None:
            self.fail(fatal)
            return False
        return True

    def fail(self, why: str) -> None:
        """Stop safely: no force, whatever state the HD library is in; say why."""
        self.failed = why
        self.dev.notices.say(why)
        with contextlib.suppress(Exception):
            self.hd.disable_force()


def servo_callback(servo: Servo) -> Any:
    """The C callback OpenHaptics calls once per servo tick. Not pyOpenHaptics' ``hd_callback``: it
    checks the errors itself, and an exception escaping a ctypes callback would be printed and the
    callback would return 0, HD_CALLBACK_DONE: the servo ended for good while main() went on."""

    pinned = False

    @ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_void_p)
    def callback(_user_data: Any) -> int:
        nonlocal pinned
        if not pinned:
            pin_thread_state()
            pinned = True
        try:
            return HD_CALLBACK_CONTINUE if servo.tick() else HD_CALLBACK_DONE
        except BaseException as e:  # noqa: BLE001 -- anything: report it and leave the device safe
            servo.fail(f"the servo callback raised {type(e).__name__}: {e}; force output disabled")
            return HD_CALLBACK_DONE

    return callback


def pin_thread_state() -> None:
    """Keep the calling C thread's Python thread state for good (called once, from the servo thread).

    ctypes takes the GIL for a callback with ``PyGILState_Ensure`` and gives it back with
    ``PyGILState_Release``; for a thread Python did not start, the release *deletes* the thread
    state it created, so every servo tick built and freed one (and its frame stack) anew. Measured
    with a C thread calling a ctypes callback at 1 kHz on this VM: 27-33 us a call at p50, up to
    3-6 ms, against 4-5 us and 0.3-0.6 ms with the state kept. One extra ``Ensure`` that is never
    released keeps it: ctypes' own Ensure/Release pair then only counts. The thread state outlives
    the scheduler thread by the rest of the process (a few hundred bytes), which is harmless."""
    ctypes.pythonapi.PyGILState_Ensure.restype = ctypes.c_int
    ctypes.pythonapi.PyGILState_Ensure()


# --- the servo tick in C (tools/omni_servo.c): no Python, so no GIL, in OpenHaptics' thread ---------
SERVO_C = Path(__file__).resolve().with_name("omni_servo.c")
N_KINDS = 6
RTT_RING, NOTE_RING, N_HD_CODES, MAX_DATAGRAM_B = 16384, 256, 32, 2048
N_CAL_OK, N_INKWELL, N_BAD, N_FOREIGN, N_HD_RECOVERABLE, N_FATAL, N_NONFINITE_STATE = range(1, 8)
KINDS = ("short", "oversized", "magic", "version", "type", "nonfinite")


class _Sockaddr(ctypes.Structure):
    _fields_ = [("family", ctypes.c_uint16), ("port", ctypes.c_uint16), ("addr", ctypes.c_uint32),
                ("zero", ctypes.c_uint8 * 8)]


class _Rtt(ctypes.Structure):
    _fields_ = [("rtt_ns", ctypes.c_int64), ("hold_us", ctypes.c_int64)]


class _Note(ctypes.Structure):
    _fields_ = [("what", ctypes.c_uint32), ("code", ctypes.c_uint32), ("addr", ctypes.c_uint32),
                ("port", ctypes.c_uint32)]


# ob_api_t's members, in order; each a C function pointer (libHD's, or a test's stand-in).
API = ("get_current_device", "begin_frame", "end_frame", "get_doublev", "get_integerv", "set_doublev",
       "get_error", "check_calibration", "update_calibration", "enable", "disable", "clock")
# omni_servo.c's counters, in its enum's order: BridgeDevice's names.
COUNTERS = ("sent", "answered", "received", "stale", "out_of_order", "foreign", "downlink_lost", "watchdog_trips",
            "clamped_ticks", "derated_ticks", "ramped_ticks", "send_errors", "uncalibrated_ticks",
            *(f"bad_{k}" for k in KINDS), "rtt_dropped")


class _State(ctypes.Structure):
    """omni_servo.c's ``ob_t``, field for field (``ob_size`` checks the two agree)."""
    _fields_ = [
        ("hd", ctypes.c_void_p * len(API)), ("sock", ctypes.c_int), ("master", _Sockaddr),
        ("watchdog_ns", ctypes.c_int64), ("error_hold_ns", ctypes.c_int64), ("decimate", ctypes.c_int64),
        ("peak_N", ctypes.c_double), ("continuous_N", ctypes.c_double), ("ramp_N_per_s", ctypes.c_double),
        ("tau_s", ctypes.c_double), ("knee", ctypes.c_double),
        ("stopping", ctypes.c_int32), ("calib_style", ctypes.c_int32),
        *((name, ctypes.c_int32) for name in ("calibrated", "reenable", "tripped", "clamped", "have_cmd", "have_echo",
                                               "have_t", "inkwell_said", "foreign_said", "downlink_touched")),
        *((name, ctypes.c_uint32) for name in ("seq", "first_echo", "last_echo", "cmd_seq", "cmd_valid_us")),
        *((name, ctypes.c_int64) for name in ("cmd_echo_t_ns", "cmd_rx_ns", "suspended_until_ns", "k", "t_ns")),
        ("cmd_force", ctypes.c_double * 3), ("heat", ctypes.c_double), ("last_f", ctypes.c_double * 3),
        ("bad_pos", ctypes.c_double * 3), ("bad_vel", ctypes.c_double * 3),
        ("failed", ctypes.c_uint32), ("failed_set", ctypes.c_int32),
        ("counters", ctypes.c_uint64 * len(COUNTERS)),
        ("hd_codes", ctypes.c_uint32 * N_HD_CODES), ("hd_counts", ctypes.c_uint64 * N_HD_CODES),
        ("n_hd_codes", ctypes.c_int32), ("hd_said", ctypes.c_uint32 * N_HD_CODES), ("n_hd_said", ctypes.c_int32),
        ("bad_said", ctypes.c_uint32), ("bad_len", ctypes.c_uint32 * N_KINDS),
        ("bad_addr", ctypes.c_uint32 * N_KINDS), ("bad_port", ctypes.c_uint32 * N_KINDS),
        ("bad_data", (ctypes.c_uint8 * MAX_DATAGRAM_B) * N_KINDS),
        ("rtt_head", ctypes.c_uint64), ("rtt_tail", ctypes.c_uint64),
        ("note_head", ctypes.c_uint64), ("note_tail", ctypes.c_uint64),
        ("rtt", _Rtt * RTT_RING), ("notes", _Note * NOTE_RING),
    ]


def load_servo_lib(cache_dir: Path | None = None) -> ctypes.CDLL:
    """tools/omni_servo.c built with the system cc at first use (cached by the source's hash, so
    an edit rebuilds it) and loaded. OSError when there is no compiler or it does not build."""
    src = SERVO_C.read_bytes()
    if cache_dir is None:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        cache_dir = Path(base) / "teleop-emulator"
    so = cache_dir / f"omni_servo-{hashlib.sha256(src).hexdigest()[:16]}.so"
    if not so.exists():
        cc = shutil.which("cc") or shutil.which("gcc")
        if cc is None:
            raise OSError("no C compiler (cc) for the compiled servo")
        try:
            cache_dir.mkdir(parents=True, exist_ok=True)
        except OSError:  # an unwritable home: a private temporary directory
            cache_dir = Path(tempfile.mkdtemp(prefix="omni_servo_"))
            so = cache_dir / so.name
        tmp = so.with_name(f"{so.name}.{os.getpid()}.tmp")
        r = subprocess.run([cc, "-O2", "-shared", "-fPIC", str(SERVO_C), "-o", str(tmp), "-lm"],
                           capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            raise OSError(f"cannot build {SERVO_C.name}: {r.stderr.strip()[:500]}")
        os.replace(tmp, so)  # atomic: two bridges starting at once never load half a file
    lib = ctypes.CDLL(str(so))
    lib.ob_size.restype = ctypes.c_size_t
    if lib.ob_size() != ctypes.sizeof(_State):
        raise OSError(f"{so}: ob_t is {lib.ob_size()} B, the Python mirror {ctypes.sizeof(_State)} B")
    lib.ob_servo.restype = ctypes.c_uint
    lib.ob_servo.argtypes = [ctypes.c_void_p]
    lib.ob_take_rtt.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    lib.ob_take_notes.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    return lib


def hd_api(lib: Any) -> dict[str, int]:
    """libHD's functions (a ctypes CDLL, pyOpenHaptics' ``_lib_hd``) as addresses for ``ob_api_t``."""
    names = {"get_current_device": "hdGetCurrentDevice", "begin_frame": "hdBeginFrame", "end_frame": "hdEndFrame",
             "get_doublev": "hdGetDoublev", "get_integerv": "hdGetIntegerv", "set_doublev": "hdSetDoublev",
             "get_error": "hdGetError", "check_calibration": "hdCheckCalibration",
             "update_calibration": "hdUpdateCalibration", "enable": "hdEnable", "disable": "hdDisable"}
    return {k: int(ctypes.cast(getattr(lib, v), ctypes.c_void_p).value or 0) for k, v in names.items()}


class CompiledServo:
    """``Servo`` with its tick in C (tools/omni_servo.c), behind the same attributes (``dev``,
    ``failed``, ``calibrated``, ``stopping``, ``tick``). The scheduler calls ``ob_servo`` with no
    Python on the way; the main thread's ``sync`` (every 50 ms in ``_follow``) brings the servo's
    counters, round trips and notices into ``dev``, a ``BridgeDevice``, so ``status_line``,
    ``dev.stats()`` and the notices read as with the Python tick. ``api``: addresses of libHD's
    functions (``hd_api``) and optionally ``clock`` (a function returning ns; default
    CLOCK_MONOTONIC, as ``time.monotonic_ns``)."""

    def __init__(self, lib: ctypes.CDLL, sock: socket.socket, master: tuple[str, int], dev: BridgeDevice,
                 api: dict[str, int], decimate: int = 1, error_hold_s: float = 0.5, calib_style: int = 0) -> None:
        lim = dev.limiter
        if lim.continuous_N is None or lim.ramp_N_per_s is None:
            raise ValueError("the compiled servo needs a limiter with a continuous rating and a ramp")
        self.lib, self.sock, self.master, self.dev = lib, sock, master, dev
        self.error_hold_ns = int(error_hold_s * 1e9)
        s = self.state = _State()
        for i, name in enumerate(API):
            s.hd[i] = api.get(name) or None
        missing = [n for n in API[:-1] if not api.get(n)]
        if missing:
            raise ValueError(f"the compiled servo needs libHD's {', '.join(missing)}")
        s.sock = sock.fileno()
        s.master.family = socket.AF_INET
        s.master.port = socket.htons(master[1])
        s.master.addr = int.from_bytes(socket.inet_aton(master[0]), "little")  # network order in memory
        s.watchdog_ns, s.error_hold_ns, s.decimate = dev.watchdog_ns, self.error_hold_ns, max(1, decimate)
        s.peak_N, s.continuous_N, s.ramp_N_per_s = lim.peak_N, lim.continuous_N, lim.ramp_N_per_s
        s.tau_s, s.knee = lim.tau_s, lim.knee
        s.calib_style = calib_style
        s.tripped = int(dev.tripped)
        self.failed: str | None = None
        self._rtt_buf = (_Rtt * 4096)()
        self._note_buf = (_Note * NOTE_RING)()

    @property
    def calibrated(self) -> bool:
        return bool(self.state.calibrated)

    @property
    def stopping(self) -> bool:
        return bool(self.state.stopping)

    @stopping.setter
    def stopping(self, value: bool) -> None:
        self.state.stopping = int(value)

    def callback(self) -> tuple[ctypes.c_void_p, ctypes.c_void_p]:
        """What hdScheduleAsynchronous takes: the C function and its user data."""
        return ctypes.cast(self.lib.ob_servo, ctypes.c_void_p), ctypes.c_void_p(ctypes.addressof(self.state))

    def tick(self) -> bool:
        """One servo tick called from here (tests; the scheduler calls ``ob_servo`` itself)."""
        ok = bool(self.lib.ob_servo(ctypes.addressof(self.state)))
        self.sync()
        return ok

    def fail(self, why: str) -> None:
        self.failed = why
        self.dev.notices.say(why)

    def sync(self) -> None:
        """The servo's counters, round trips and notices into ``dev`` (the main thread, off the servo's path)."""
        s, dev, lib = self.state, self.dev, self.lib
        addr = ctypes.addressof(s)
        while True:
            n = lib.ob_take_rtt(addr, self._rtt_buf, len(self._rtt_buf))
            for r in self._rtt_buf[:n]:
                dev.rtt.add(r.rtt_ns)
                dev.hold.add(r.hold_us * 1000)
                dev.network.add(r.rtt_ns - r.hold_us * 1000)
            if n < len(self._rtt_buf):
                break
        n = lib.ob_take_notes(addr, self._note_buf, len(self._note_buf))
        for note in self._note_buf[:n]:
            self._say(note)
        counters = {name: int(v) for name, v in zip(COUNTERS, s.counters, strict=True)
                    if v or (name == "downlink_lost" and s.downlink_touched)}
        for i in range(s.n_hd_codes):
            counters[f"hd_error_{s.hd_codes[i]:#06x}"] = int(s.hd_counts[i])
        dev.counters = counters
        dev.tripped, dev.clamped = bool(s.tripped), bool(s.clamped)
        dev.suspended_until_ns = s.suspended_until_ns
        dev.limiter.heat = s.heat
        dev.limiter.last = (s.last_f[0], s.last_f[1], s.last_f[2])
        dev._seq = s.seq
        if s.have_echo:
            dev._first_echo, dev._last_echo = s.first_echo, s.last_echo

    def _say(self, note: Any) -> None:
        dev = self.dev
        ip = socket.inet_ntoa(int(note.addr).to_bytes(4, "little"))
        port = socket.ntohs(note.port)
        if note.what == N_CAL_OK:
            dev.notices.say("calibration OK: force and states on")
        elif note.what == N_INKWELL:
            dev.notices.once("inkwell", "calibration needs manual input: put the stylus in its inkwell "
                                        "(force off, no states sent until then)")
        elif note.what == N_BAD:  # the first datagram of its kind, decoded again for the same words
            k = note.code
            data = bytes(self.state.bad_data[k][:self.state.bad_len[k]])
            try:
                decode_force(data)
            except BridgeError as e:
                dev.notices.once(e.kind, f"refused a datagram from {ip}:{port} ({e.kind}): {e.detail} "
                                         "(logged once; counted)")
        elif note.what == N_FOREIGN:
            peer = f"{self.master[0]}:{self.master[1]}"
            dev.notices.once("foreign", f"ignored a force command from {ip}:{port}: the master is "
                                        f"{peer} (logged once; counted)")
        elif note.what == N_HD_RECOVERABLE:
            name = hd_error_name(note.code)
            dev.notices.once(name, f"HD error {name} ({note.code:#06x}): force zero for "
                                   f"{self.error_hold_ns / 1e9:g} s, then ramped back (logged once per kind; counted)")
        elif note.what == N_FATAL:
            self.fail(f"HD error {hd_error_name(note.code)} ({note.code:#06x}): force output disabled, servo stopped")
        elif note.what == N_NONFINITE_STATE:
            pos, vel = tuple(self.state.bad_pos), tuple(self.state.bad_vel)
            what, v = ("position", pos) if not all(map(math.isfinite, pos)) else ("velocity", vel)
            self.fail(f"the servo callback raised ValueError: {what} {v} is not finite: refusing to encode it; "
                      "force output disabled")



class OpenHapticsIO:
    """The HD calls the bridge needs, through pyOpenHaptics' library handle and types (raw HD
    units: mm, mm/s, N). Only what pyOpenHaptics wraps without side effects is called through its
    functions; the rest (errors, calibration, enable, scheduling) goes straight to libHD."""

    def __init__(self) -> None:
        import pyOpenHaptics.hd as hd  # optional dependency: only here
        from pyOpenHaptics import hd_define as d
        from pyOpenHaptics.hdu_matrix import hduVector3Dd

        self.hd = hd
        self.lib = hd._lib_hd
        self._vec = hduVector3Dd
        self._pos, self._vel = d.HD_CURRENT_POSITION, d.HD_CURRENT_VELOCITY
        self.handle = HD_INVALID_HANDLE
        self._scheduled: Any = None
        self.style = 0

    def open(self, name: str) -> None:
        self.lib.hdInitDevice.restype = ctypes.c_uint
        self.handle = self.lib.hdInitDevice(name.encode() if name else None)
        codes = self.errors()
        if codes or self.handle == HD_INVALID_HANDLE:
            raise OSError(f"cannot initialise {name!r}: {', '.join(map(hd_error_name, codes)) or 'no handle'}")
        self.style = int(self.hd._get_integerv(HD_CALIBRATION_STYLE, ctypes.c_int).value)

    def start(self, callback: Any, data: Any = None) -> None:
        self._callback = callback  # a ctypes callback must outlive the scheduler's use of it
        self.enable_force()
        self.lib.hdStartScheduler()
        self._scheduled = self.lib.hdScheduleAsynchronous(callback, data, HD_MAX_SCHEDULER_PRIORITY)
        codes = self.errors()
        if codes:
            raise OSError(f"cannot start the scheduler: {', '.join(map(hd_error_name, codes))}")

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.disable_force()
        self.lib.hdStopScheduler()
        if self._scheduled is not None:
            self.lib.hdUnschedule(self._scheduled)
        if self.handle != HD_INVALID_HANDLE:
            self.lib.hdDisableDevice(self.handle)

    def begin(self) -> None:
        self.hd.begin_frame(self.hd.get_current_device())

    def end(self) -> None:
        self.hd.end_frame(self.hd.get_current_device())

    def set_force(self, f: Vec3) -> None:
        self.hd.set_force([f[0], f[1], f[2]])

    def read(self) -> tuple[Vec3, Vec3, int]:
        p = self.hd._get_doublev(self._pos, self._vec)
        v = self.hd._get_doublev(self._vel, self._vec)
        return (p[0], p[1], p[2]), (v[0], v[1], v[2]), int(self.hd.get_buttons())

    def errors(self) -> list[int]:
        out = []
        for _ in range(MAX_ERRORS_PER_FRAME):
            code = int(self.hd._get_error().errorCode)
            if code == 0:
                break
            out.append(code)
        return out

    def calibration(self) -> int:
        return int(self.lib.hdCheckCalibration())

    def update_calibration(self) -> None:
        self.lib.hdUpdateCalibration(self.style)

    def enable_force(self) -> None:
        self.lib.hdEnable(HD_FORCE_OUTPUT)

    def disable_force(self) -> None:
        self.lib.hdDisable(HD_FORCE_OUTPUT)


def status_line(servo: Servo | CompiledServo) -> str:
    """The line main() prints each second: O(1) whatever the run's length."""
    dev = servo.dev
    s = dev.stats()
    p50 = "-" if s["rtt_us"]["p50"] is None else f"{s['rtt_us']['p50']:.0f} us"
    state = ("UNCALIBRATED" if not servo.calibrated else "TRIPPED" if dev.tripped else "ok")
    return (f"sent {s['sent']} answered {s['answered']} rtt p50 {p50} watchdog {state} "
            f"force limit {dev.limiter.limit_N():.2f} N")


def _args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="omni_bridge", description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--master", default="127.0.0.1:47110", help="the master's bridge address (HOST:PORT)")
    ap.add_argument("--bind", default="0.0.0.0", help="own address (default all interfaces, any port)")
    ap.add_argument("--force-max", type=float, default=OMNI_PEAK_N, help="device-side clamp, N (Omni peak 3.3 N)")
    ap.add_argument("--force-continuous", type=float, default=None,
                    help="continuous-force limit, N, RMS over ~20 s (default Omni 0.88 N, or --force-max if lower)")
    ap.add_argument("--ramp", type=float, default=RAMP_N_PER_S, help="largest force change per second, N/s")
    ap.add_argument("--watchdog", type=float, default=0.05, help="zero force after S s without a valid command")
    ap.add_argument("--error-hold", type=float, default=0.5, help="zero force for S s after a device safety error")
    ap.add_argument("--decimate", type=int, default=1, help="send every N-th servo tick (1 = 1 kHz)")
    ap.add_argument("--device", default="Default Device", help="OpenHaptics device name")
    ap.add_argument("--duration", type=float, default=None, help="stop after S s (default: Ctrl-C)")
    ap.add_argument("--servo", choices=("auto", "c", "python"), default="auto",
                    help="the servo tick in C (tools/omni_servo.c, built at first use: no GIL in OpenHaptics' "
                         "thread) or in Python; auto: C when it builds and --master is an IPv4 address")
    args = ap.parse_args(argv)
    if args.force_continuous is None:
        args.force_continuous = min(OMNI_CONTINUOUS_N, args.force_max)
    if not 0 < args.force_continuous <= args.force_max:
        ap.error(f"--force-continuous {args.force_continuous} must be in (0, --force-max {args.force_max}]")
    return args


def main(argv: list[str] | None = None) -> int:
    args = _args(argv)
    master = parse_addr(args.master)
    try:
        io = OpenHapticsIO()
        io.open(args.device)
    except (ImportError, OSError) as e:
        print(f"omni_bridge: needs OpenHaptics, pyOpenHaptics (pip install pyopenhaptics) and a device: {e}",
              file=sys.stderr)
        return 2
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((args.bind, 0))
    sock.setblocking(False)
    limiter = ForceLimiter(args.force_max, args.force_continuous, args.ramp)
    dev = BridgeDevice(args.force_max, args.watchdog, peer=master, limiter=limiter)
    servo: Servo | CompiledServo = Servo(sock, master, dev, io, args.decimate, args.error_hold)
    if args.servo != "python":
        try:
            socket.inet_aton(master[0])  # the C tick compares the sender with this address, as bytes
            servo = CompiledServo(load_servo_lib(), sock, master, dev, hd_api(io.lib), args.decimate,
                                  args.error_hold, io.style)
        except (OSError, ValueError, TypeError, AttributeError, ctypes.ArgumentError) as e:
            if args.servo == "c":
                print(f"omni_bridge: --servo c: {e}", file=sys.stderr)
                io.close()
                return 2
            print(f"omni_bridge: the servo tick runs in Python (the compiled one: {e})", file=sys.stderr)
    # The main thread holds the GIL for at most this long at a time, so the servo callback (which
    # needs it) never waits longer behind Python code here than this: 5 ms by default.
    sys.setswitchinterval(0.0005)
    # A full collection runs on whichever thread allocates when it is due, most often the servo's:
    # out of its sight, what start-up built (the imports, numpy) cannot make one take milliseconds.
    gc.collect()
    gc.freeze()
    try:
        if isinstance(servo, CompiledServo):
            io.start(*servo.callback())
        else:
            io.start(servo_callback(servo))
    except OSError as e:
        print(f"omni_bridge: {e}", file=sys.stderr)
        io.close()
        return 1
    print(f"omni_bridge: {sock.getsockname()} -> master {master[0]}:{master[1]}, clamp {args.force_max} N, "
          f"continuous {args.force_continuous} N, ramp {args.ramp:g} N/s, watchdog {args.watchdog * 1e3:g} ms, "
          f"servo tick in {'C' if isinstance(servo, CompiledServo) else 'Python'}", file=sys.stderr)
    try:
        _follow(servo, args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        servo.stopping = True  # HD calls belong in the servo frame: let it render zero, then stop
        time.sleep(0.05)
        io.close()
        if isinstance(servo, CompiledServo):
            servo.sync()  # the last ticks' counters and notices
        sock.close()
    for text in dev.notices.take():
        print(f"omni_bridge: {text}", file=sys.stderr)
    if servo.failed:
        print(f"omni_bridge: stopped: {servo.failed}", file=sys.stderr)
        return 1
    return 0


def _follow(servo: Servo | CompiledServo, duration_s: float | None) -> None:
    """Print the notices as they come and a status line each second until the duration ends or
    the servo stops (checked every 50 ms: a failed servo is reported at once)."""
    t_end = None if duration_s is None else time.monotonic() + duration_s
    next_line = time.monotonic() + 1.0
    sync = servo.sync if isinstance(servo, CompiledServo) else None
    while (t_end is None or time.monotonic() < t_end) and servo.failed is None:
        time.sleep(0.05)
        if sync is not None:
            sync()
        for text in servo.dev.notices.take():
            print(f"omni_bridge: {text}", file=sys.stderr)
        if time.monotonic() >= next_line:
            next_line += 1.0
            print(f"omni_bridge: {status_line(servo)}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
