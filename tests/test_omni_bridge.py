"""tools/omni_bridge.py against a stand-in pyOpenHaptics (fake modules in sys.modules, a fake libHD):
the servo callback as OpenHaptics would call it, in virtual time (one call = one 1 ms tick), with a
fake master answering every state. No device, no thread, no sleep (except the one test of main())."""

from __future__ import annotations

import collections
import importlib.util
import shutil
import sys
import threading
import time
import tracemalloc
import types
from pathlib import Path

import pytest

from bench.hd_stub import HD_H
from common.bridge.protocol import (
    OMNI_CONTINUOUS_N,
    DeviceState,
    ForceCommand,
    decode_state,
    encode_force,
    encode_state,
    percentiles_us,
)

MASTER = ("127.0.0.1", 47110)
MS = 1_000_000
HD_OK, HD_NEEDS_UPDATE, HD_NEEDS_INPUT = 0x5000, 0x5001, 0x5002


class FakeHD:
    """libHD and pyOpenHaptics' hd module in one: records forces, enables, calibration calls;
    ``errors`` are popped by hdGetError one per call, ``calib`` by hdCheckCalibration."""

    def __init__(self) -> None:
        self.forces: list[tuple[float, float, float]] = []
        self.calls: list[tuple] = []
        self.errors: list[int] = []
        self.calib: list[int] = []
        self.callback = None
        self.fail_read: BaseException | None = None
        self.pos_mm = [0.0, 0.0, -20.0]

    def lib(self) -> types.SimpleNamespace:
        def call(name, ret=None):
            def f(*a):
                self.calls.append((name, *a))
                return ret() if callable(ret) else ret
            return f

        def schedule(cb, data, prio):
            self.callback = cb
            self.calls.append(("hdScheduleAsynchronous", prio))
            return 7

        return types.SimpleNamespace(
            hdInitDevice=call("hdInitDevice", 1), hdStartScheduler=call("hdStartScheduler"),
            hdStopScheduler=call("hdStopScheduler"), hdUnschedule=call("hdUnschedule"),
            hdDisableDevice=call("hdDisableDevice"), hdEnable=call("hdEnable"), hdDisable=call("hdDisable"),
            hdUpdateCalibration=call("hdUpdateCalibration"),
            hdCheckCalibration=lambda: self.calib.pop(0) if self.calib else HD_OK,
            hdScheduleAsynchronous=schedule)

    def module(self) -> types.ModuleType:
        m = types.ModuleType("pyOpenHaptics.hd")
        m._lib_hd = self.lib()
        m.begin_frame = lambda h: None
        m.end_frame = lambda h: None
        m.get_current_device = lambda: 1
        m.set_force = lambda f: self.forces.append(tuple(f))
        m.get_buttons = lambda: 1
        m._get_integerv = lambda code, t: types.SimpleNamespace(value=4)  # HD_CALIBRATION_INKWELL

        def get_doublev(code, vec):
            if self.fail_read is not None:
                raise self.fail_read
            return list(self.pos_mm) if code == 0x2050 else [0.0, 0.0, -100.0]

        m._get_doublev = get_doublev
        m._get_error = lambda: types.SimpleNamespace(errorCode=self.errors.pop(0) if self.errors else 0)
        return m


@pytest.fixture
def fake_hd(monkeypatch) -> FakeHD:
    hd = FakeHD()
    pkg = types.ModuleType("pyOpenHaptics")
    define = types.ModuleType("pyOpenHaptics.hd_define")
    define.HD_CURRENT_POSITION, define.HD_CURRENT_VELOCITY = 0x2050, 0x2051
    matrix = types.ModuleType("pyOpenHaptics.hdu_matrix")
    matrix.hduVector3Dd = list
    mod = hd.module()
    pkg.hd, pkg.hd_define, pkg.hdu_matrix = mod, define, matrix
    for name, m in (("pyOpenHaptics", pkg), ("pyOpenHaptics.hd", mod), ("pyOpenHaptics.hd_define", define),
                    ("pyOpenHaptics.hdu_matrix", matrix)):
        monkeypatch.setitem(sys.modules, name, m)
    return hd


def _omni():
    path = Path(__file__).resolve().parent.parent / "tools" / "omni_bridge.py"
    spec = importlib.util.spec_from_file_location("omni_bridge", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class FakeMaster:
    """The socket: every state sent is answered at the next drain with ``force`` (bridge frame)."""

    def __init__(self, force=(-3.3, 0.0, 0.0)) -> None:
        self.force = force
        self.inbox: list[bytes] = []
        self.sent = 0
        self.seq = 0

    mute = False  # True: states are not answered (the master stopped)
    states: list | None = None

    def recvfrom(self, n):
        if not self.inbox:
            raise BlockingIOError
        item = self.inbox.pop(0)
        return item if isinstance(item, tuple) else (item, MASTER)

    def sendto(self, data, addr):
        self.last = s = decode_state(data)
        self.sent += 1
        if self.states is not None:
            self.states.append(s)
        if not self.mute:
            self.inbox.append(encode_force(ForceCommand(self.seq, s.seq, 20_000, s.t_dev_ns, 0, self.force, 0, 100)))
            self.seq += 1

    def inject(self, data: bytes, foreign: bool = False) -> None:
        self.inbox.append((data, ("10.0.0.9", 5)) if foreign else data)


class UdpMaster:
    """FakeMaster over a real UDP socket, for the C tick (it reads a file descriptor). FakeMaster
    answers a state as it is sent; this one when it is next looked at (``pump``, before each tick
    and before any of its attributes is read or set), which is the same for the bridge."""

    def __init__(self, force=(-3.3, 0.0, 0.0)) -> None:
        import socket

        self.force = force
        self.rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rx.bind(("127.0.0.1", 0))
        self.rx.setblocking(False)
        self.addr = self.rx.getsockname()
        self._sent = 0
        self._seq = 0
        self._last = None
        self._mute = False
        self.states: list | None = None
        self.peer = None
        self.other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a foreign sender
        self.other.bind(("127.0.0.1", 0))

    @property
    def sent(self) -> int:
        self.pump()
        return self._sent

    @property
    def last(self):
        self.pump()
        return self._last

    @property
    def seq(self) -> int:
        self.pump()
        return self._seq

    @seq.setter
    def seq(self, v: int) -> None:
        self.pump()
        self._seq = v

    @property
    def mute(self) -> bool:
        return self._mute

    @mute.setter
    def mute(self, v: bool) -> None:
        self.pump()
        self._mute = v

    def pump(self) -> None:
        while True:
            try:
                data, addr = self.rx.recvfrom(2048)
            except BlockingIOError:
                return
            self._last = s = decode_state(data)
            self._sent += 1
            self.peer = addr
            if self.states is not None:
                self.states.append(s)
            if not self._mute:
                self.rx.sendto(encode_force(ForceCommand(self._seq, s.seq, 20_000, s.t_dev_ns, 0, self.force, 0,
                                                         100)), addr)
                self._seq += 1

    def inject(self, data: bytes, foreign: bool = False) -> None:
        self.pump()
        (self.other if foreign else self.rx).sendto(data, self.peer)


def c_api(ob, io, clock):
    """ob_api_t from Python stand-ins: the C tick calls back into ``io`` (an OpenHapticsIO over
    FakeHD) for each HD call, on the test's virtual clock. The callbacks live as long as ``keep``."""
    import ctypes

    F = ctypes.CFUNCTYPE
    dp, ip = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int)
    frame: dict = {}
    errs: list[int] = []

    def get_doublev(code, v):
        if code == 0x2050:
            frame["read"] = io.read()
        x = frame["read"][0 if code == 0x2050 else 1]
        v[0], v[1], v[2] = x

    def get_integerv(code, v):
        v[0] = frame["read"][2]

    def get_error():
        if not errs:
            errs.extend(io.errors())
            errs.append(0)
        # HDErrorInfo by value: 12 bytes, returned in two registers (x86-64 SysV, AArch64), the
        # code in the low half of the first; ctypes callbacks cannot return structures.
        return errs.pop(0)

    fns = {
        "get_current_device": F(ctypes.c_uint)(lambda: 1),
        "begin_frame": F(None, ctypes.c_uint)(lambda h: io.begin()),
        "end_frame": F(None, ctypes.c_uint)(lambda h: io.end()),
        "get_doublev": F(None, ctypes.c_uint, dp)(get_doublev),
        "get_integerv": F(None, ctypes.c_uint, ip)(get_integerv),
        "set_doublev": F(None, ctypes.c_uint, dp)(lambda code, f: io.set_force((f[0], f[1], f[2]))),
        "get_error": F(ctypes.c_uint64)(get_error),
        "check_calibration": F(ctypes.c_uint)(io.calibration),
        "update_calibration": F(None, ctypes.c_uint)(lambda style: io.update_calibration()),
        "enable": F(None, ctypes.c_uint)(lambda cap: io.enable_force()),
        "disable": F(None, ctypes.c_uint)(lambda cap: io.disable_force()),
        "clock": F(ctypes.c_int64)(lambda: clock[0]),
    }
    return {k: ctypes.cast(f, ctypes.c_void_p).value for k, f in fns.items()}, fns


SERVOS = ["python", "c"]
_OPEN: list = []  # the C tick's sockets, closed after each test


@pytest.fixture(autouse=True)
def _close_sockets():
    yield
    while _OPEN:
        _OPEN.pop().close()


def _bridge(ob, fake_hd, force=(-3.3, 0.0, 0.0), servo="python"):
    from common.bridge.protocol import BridgeDevice, ForceLimiter

    io = ob.OpenHapticsIO()
    io.open("Default Device")
    clock = [0]
    dev = BridgeDevice(3.3, 0.05, peer=MASTER, limiter=ForceLimiter(3.3, OMNI_CONTINUOUS_N, 100.0))
    if servo == "c":
        import socket

        if shutil.which("cc") is None and shutil.which("gcc") is None:
            pytest.skip("no C compiler")
        master = UdpMaster(force)
        dev.peer = master.addr
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        api, keep = c_api(ob, io, clock)
        s = ob.CompiledServo(ob.load_servo_lib(), sock, master.addr, dev, api, error_hold_s=0.5, calib_style=io.style)
        s._keep = (keep, master, sock)
        _OPEN.extend((sock, master.rx, master.other))
        io.start(*s.callback())

        def run(n: int) -> list[int]:
            out = []
            for _ in range(n):
                master.pump()
                clock[0] += MS
                out.append(int(s.tick()))
            return out

        run.master = master
        return s, run
    servo_ = ob.Servo(FakeMaster(force), MASTER, dev, io, error_hold_s=0.5, clock=lambda: clock[0])
    io.start(ob.servo_callback(servo_))
    assert fake_hd.callback is not None

    def run_py(n: int) -> list[int]:
        out = []
        for _ in range(n):
            clock[0] += MS
            out.append(fake_hd.callback(None))
        return out

    run_py.master = servo_.sock
    return servo_, run_py


def _fz(fake_hd) -> list[float]:
    return [f[2] for f in fake_hd.forces]  # the bridge's -x is the OpenHaptics +z


@pytest.mark.parametrize("servo", SERVOS)
def test_servo_tick_drains_renders_and_reports(fake_hd, servo):
    ob = _omni()
    servo, run = _bridge(ob, fake_hd, force=(-1.0, 0.0, 0.0), servo=servo)
    assert run(50) == [1] * 50
    assert _fz(fake_hd)[-1] == pytest.approx(1.0)  # pushed back toward the user: +z_hd
    st = run.master.last  # 20 mm away from the user, moving away
    assert st.pos == pytest.approx((0.02, 0.0, 0.0)) and st.vel == pytest.approx((0.1, 0.0, 0.0)) and st.buttons == 1
    s = servo.dev.stats()
    assert s["answered"] == 49 and s["rtt_us"]["p50"] == pytest.approx(1000.0)


@pytest.mark.parametrize("servo", SERVOS)
def test_force_ramps_up_at_start_and_after_a_device_error(fake_hd, servo):
    ob = _omni()
    servo, run = _bridge(ob, fake_hd, servo=servo)
    run(100)
    fz = _fz(fake_hd)
    steps = [b - a for a, b in zip(fz, fz[1:], strict=False)]
    assert max(steps) <= 0.1 + 1e-9  # 100 N/s at 1 kHz: no 0 -> 3.3 N step
    assert fz[-1] == pytest.approx(3.3) and 30 <= fz.index(max(fz)) <= 40
    # The device trips its impulse limit: reported, zero for the hold, force re-enabled, ramp again.
    fake_hd.errors = [0x0202]
    n0 = len(fake_hd.forces)
    assert run(700) == [1] * 700  # the servo goes on
    fz = _fz(fake_hd)[n0:]
    assert all(f == 0.0 for f in fz[1:500]) and fz[520] > 0
    steps = [b - a for a, b in zip(fz, fz[1:], strict=False)]
    assert max(steps) <= 0.1 + 1e-9
    assert fake_hd.calls.count(("hdEnable", 0x4000)) == 2  # at the start, and after the hold
    notes = servo.dev.notices.take()
    assert sum("HD_EXCEEDED_MAX_FORCE_IMPULSE" in n for n in notes) == 1
    assert servo.dev.counters["hd_error_0x0202"] == 1 and servo.failed is None


@pytest.mark.parametrize("servo", SERVOS)
def test_warm_motors_leave_only_the_continuous_rating(fake_hd, servo):
    ob = _omni()
    servo, run = _bridge(ob, fake_hd, servo=servo)
    run(100)
    fake_hd.errors = [0x0200]  # HD_WARM_MOTORS: pyOpenHaptics raised KeyError for it
    assert run(1000) == [1] * 1000
    assert _fz(fake_hd)[-1] == pytest.approx(OMNI_CONTINUOUS_N, rel=0.01)
    assert servo.failed is None


@pytest.mark.parametrize(("code", "name"), [(0x0302, "HD_COMM_ERROR"), (0x0999, "unknown HD error 0x0999")])
@pytest.mark.parametrize("servo", SERVOS)
def test_other_hd_errors_stop_the_device_safely_and_say_so(fake_hd, code, name, servo):
    ob = _omni()
    servo, run = _bridge(ob, fake_hd, servo=servo)
    run(50)
    fake_hd.errors = [code]
    assert run(1) == [0]  # HD_CALLBACK_DONE
    assert ("hdDisable", 0x4000) in fake_hd.calls
    assert servo.failed is not None and name in servo.failed
    assert any(name in n for n in servo.dev.notices.take())


def test_an_exception_in_the_servo_is_reported_and_stops_the_device(fake_hd):
    ob = _omni()
    servo, run = _bridge(ob, fake_hd)
    run(10)
    fake_hd.fail_read = KeyError(0x0201)  # what pyOpenHaptics raises for codes it does not map
    assert run(1) == [0]
    assert ("hdDisable", 0x4000) in fake_hd.calls and "KeyError" in (servo.failed or "")


@pytest.mark.parametrize("servo", SERVOS)
def test_calibration_is_checked_before_any_force_or_state(fake_hd, servo):
    ob = _omni()
    fake_hd.calib = [HD_NEEDS_INPUT] * 5 + [HD_NEEDS_UPDATE]
    servo, run = _bridge(ob, fake_hd, servo=servo)
    run(6)
    assert run.master.sent == 0 and set(fake_hd.forces) == {(0.0, 0.0, 0.0)} and not servo.calibrated
    assert ("hdUpdateCalibration", 4) in fake_hd.calls
    run(10)
    assert servo.calibrated and run.master.sent == 10
    notes = servo.dev.notices.take()
    assert sum("inkwell" in n for n in notes) == 1 and servo.dev.counters["uncalibrated_ticks"] == 6


def _script(ob, fake_hd, servo):
    """One run through everything the tick does, the same for either tick: the ramp, refusals of
    every kind, a foreign sender, a repeated and a stale command, the master going quiet (watchdog)
    and back, a recoverable HD error, warm motors, then a fatal one. What it rendered, sent, counted
    and said."""
    import re
    import struct

    servo_, run = _bridge(ob, fake_hd, force=(-2.0, 0.5, 0.0), servo=servo)
    m = run.master
    m.states = []
    good = encode_force(ForceCommand(10_000, 0, 20_000, 0, 0, (-1.0, 0.0, 0.0), 0, 0))
    rets = run(60)
    for bad in (b"TB", b"XX" + good[2:], good[:2] + b"\x02" + good[3:], good[:3] + b"\x07" + good[4:],
                good[:-1], good + b"\0", good[:32] + struct.pack("<d", float("nan")) + good[40:],
                encode_state(DeviceState(1, 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))), b"TB\x01\x02" + bytes(3000)):
        m.inject(bad)
    rets += run(5)
    m.inject(good, foreign=True)
    m.inject(encode_force(ForceCommand(m.seq - 1, 0, 20_000, 0, 0, (1.0, 0.0, 0.0), 0, 0)))  # not newer
    rets += run(5)
    m.inject(encode_force(ForceCommand(m.seq + 5, 3, 20_000, 0, 0, (1.0, 0.0, 0.0), 0, 0)))  # stale, a gap
    m.seq += 6
    rets += run(5)
    m.mute = True
    rets += run(80)
    m.mute = False
    rets += run(100)
    fake_hd.errors = [0x0202]
    rets += run(700)
    fake_hd.errors = [0x0200, 0x0402]
    rets += run(800)
    fake_hd.errors = [0x0201, 0x0302, 0x0202]
    rets += run(1)
    norm = lambda text: re.sub(r"\d+\.\d+\.\d+\.\d+:\d+", "ADDR", text)  # noqa: E731
    st = servo_.dev.stats()
    st.pop("notices")
    return {"rets": rets, "forces": list(fake_hd.forces), "calls": list(fake_hd.calls),
            "states": [(x.seq, x.t_dev_ns, x.pos, x.vel, x.buttons, x.status) for x in m.states],
            "stats": st, "notices": [norm(t) for t in servo_.dev.notices.take()], "failed": servo_.failed,
            "tripped": servo_.dev.tripped, "limit": servo_.dev.limiter.limit_N()}


def test_the_c_tick_does_what_the_python_tick_does(fake_hd):
    """tools/omni_servo.c against tools/omni_bridge.py's Servo: the same script, the same HD calls,
    forces (to the bit), states, counters, round trips and notices."""
    ob = _omni()
    py = _script(ob, fake_hd, "python")
    fake_hd.__init__()
    c = _script(ob, fake_hd, "c")
    assert c["rets"] == py["rets"] and py["rets"][-1] == 0
    assert c["forces"] == py["forces"] and max(f[2] for f in py["forces"]) > 1.5
    assert c["calls"] == py["calls"]
    assert c["states"] == py["states"]
    assert c["stats"] == py["stats"]
    assert c["notices"] == py["notices"] and len(py["notices"]) >= 12
    assert c["failed"] == py["failed"] and "HD_COMM_ERROR" in py["failed"]
    assert c["tripped"] == py["tripped"] and c["limit"] == py["limit"]
    counters = py["stats"]["counters"]
    for k in ("bad_short", "bad_magic", "bad_version", "bad_type", "bad_oversized", "bad_nonfinite", "foreign",
              "out_of_order", "stale", "watchdog_trips", "ramped_ticks", "derated_ticks", "hd_error_0x0202"):
        assert counters.get(k, 0) >= 1, k


def test_stats_cost_is_constant_and_servo_memory_flat(fake_hd):
    """The status line main() prints each second, after 5e3 and after 3e5 more round trips: the
    same cost (bounded bins, not a sort of everything kept: ~40 ms at 3e5, 4.6 s after an hour),
    well under the 2 ms the servo may wait; and the servo's memory does not grow with its ticks."""
    ob = _omni()
    servo, run = _bridge(ob, fake_hd)
    run(2000)
    fake_hd.forces = collections.deque(maxlen=10)  # the stand-in's own record must not be what grows
    tracemalloc.start()
    try:
        m0 = tracemalloc.get_traced_memory()[0]
        run(3000)
        grown = tracemalloc.get_traced_memory()[0] - m0
    finally:
        tracemalloc.stop()
    print(f"\nservo memory grown {grown} B over 3000 ticks")
    assert grown < 16_000, grown  # lists of every round trip: ~0.3 MB for these 3000 ticks

    def cost() -> float:
        best = 1.0
        for _ in range(20):
            t = time.perf_counter()
            ob.status_line(servo)
            best = min(best, time.perf_counter() - t)
        return best

    dev = servo.dev
    c_small = cost()
    for k in range(300_000):
        dev.rtt.add(900_000 + k % 200_000)
    assert percentiles_us(dev.rtt)["n"] == 300_000 + 4999
    c_big = cost()
    print(f"\nstatus line: {c_small * 1e6:.0f} us after 5e3 round trips, {c_big * 1e6:.0f} us after 3.1e5")
    assert c_big < 2e-3 and c_big < 3 * c_small + 2e-4


def test_main_reports_an_hd_error_and_exits_1(fake_hd, capsys):
    """main() with a scheduler thread calling the callback at ~1 kHz: a lost connection ends the
    servo, force output is disabled, and main says so and exits 1 (it used to print counters on)."""
    ob = _omni()
    stop = threading.Event()

    def scheduler() -> None:
        k = 0
        while not stop.is_set() and fake_hd.callback is None:
            time.sleep(0.001)
        while not stop.is_set():
            k += 1
            if k == 50:
                fake_hd.errors = [0x0302]
            if fake_hd.callback(None) == 0:
                return
            time.sleep(0.001)

    th = threading.Thread(target=scheduler, daemon=True)
    th.start()
    try:
        rc = ob.main(["--master", "127.0.0.1:9", "--bind", "127.0.0.1", "--duration", "20"])
    finally:
        stop.set()
        th.join(5)
        sys.setswitchinterval(0.005)
    err = capsys.readouterr().err
    assert rc == 1 and "stopped: HD error HD_COMM_ERROR (0x0302)" in err
    assert ("hdDisable", 0x4000) in fake_hd.calls and ("hdStopScheduler",) in fake_hd.calls


# --- tools/omni_bridge.c: compiled against a stand-in HD/hd.h (bench/hd_stub.py), its servo driven by a stub libHD
HARNESS = r"""
#include <HD/hd.h>
#include <stdint.h>
static int64_t vclock;
static int64_t stub_now(void) { return vclock; }
#define BRIDGE_NOW_NS stub_now
#define main omni_bridge_main
#include BRIDGE_SRC
#undef main

static HDerror err_q[8];
static int err_n, enables, disables, updates, calib_i;
static HDenum calib_q[] = {HD_CALIBRATION_NEEDS_MANUAL_INPUT, HD_CALIBRATION_NEEDS_MANUAL_INPUT,
                           HD_CALIBRATION_NEEDS_MANUAL_INPUT, HD_CALIBRATION_NEEDS_UPDATE};
static double fz;  /* the HD z of the last force set: the bridge's -x */
HHD hdInitDevice(const char *n) { (void)n; return 1; }
HHD hdGetCurrentDevice(void) { return 1; }
void hdBeginFrame(HHD h) { (void)h; }
void hdEndFrame(HHD h) { (void)h; }
void hdGetDoublev(HDenum p, HDdouble *v) { v[0] = v[1] = 0.0; v[2] = p == HD_CURRENT_POSITION ? -20.0 : -100.0; }
void hdGetIntegerv(HDenum p, HDint *v) { *v = p == HD_CALIBRATION_STYLE ? 4 : 1; }
void hdSetDoublev(HDenum p, const HDdouble *v) { if (p == HD_CURRENT_FORCE) fz = v[2]; }
HDErrorInfo hdGetError(void) {
    HDErrorInfo e = {0, 0, 1};
    if (err_n) { e.errorCode = err_q[0]; memmove(err_q, err_q + 1, (size_t)--err_n * sizeof err_q[0]); }
    return e;
}
HDstring hdGetErrorString(HDerror c) { return c == HD_COMM_ERROR ? "HD_COMM_ERROR" : "HD_STUB_ERROR"; }
void hdEnable(HDenum c) { enables += c == HD_FORCE_OUTPUT; }
void hdDisable(HDenum c) { disables += c == HD_FORCE_OUTPUT; }
void hdSetSchedulerRate(HDulong hz) { (void)hz; }
HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback cb, void *d, HDushort p) {
    (void)cb; (void)d; (void)p; return 1;
}
void hdStartScheduler(void) {}
void hdStopScheduler(void) {}
void hdUnschedule(HDSchedulerHandle h) { (void)h; }
void hdDisableDevice(HHD h) { (void)h; }
HDenum hdCheckCalibration(void) { return calib_i < 4 ? calib_q[calib_i++] : HD_CALIBRATION_OK; }
void hdUpdateCalibration(HDenum s) { (void)s; updates++; }

static bridge_t b;
static int m_sock, states, cmd_seq;

static HDCallbackCode tick(void) {  /* the master answers the newest state; one 1 ms servo tick */
    uint8_t buf[128], out[FORCE_B];
    int n;
    while ((n = (int)recv(m_sock, buf, sizeof buf, 0)) == STATE_B) {
        states++;
        memset(out, 0, sizeof out);
        out[0] = 'T'; out[1] = 'B'; out[2] = BRIDGE_VERSION; out[3] = MSG_FORCE;
        put_u32(out + 4, (uint32_t)cmd_seq++);
        memcpy(out + 8, buf + 4, 4);  /* echo_seq */
        put_u32(out + 12, 20000);
        memcpy(out + 16, buf + 8, 8);  /* echo_t_dev_ns */
        put_f64(out + 32, -3.3);
        send(m_sock, out, sizeof out, 0);
    }
    vclock += 1000000;
    return servo(&b);
}

int main(void) {
    struct sockaddr_in a;
    socklen_t len = sizeof a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    b.sock = socket(AF_INET, SOCK_DGRAM, 0);
    m_sock = socket(AF_INET, SOCK_DGRAM, 0);
    bind(b.sock, (struct sockaddr *)&a, sizeof a);
    bind(m_sock, (struct sockaddr *)&a, sizeof a);
    getsockname(m_sock, (struct sockaddr *)&b.master, &len);
    struct sockaddr_in own;
    len = sizeof own;
    getsockname(b.sock, (struct sockaddr *)&own, &len);
    connect(m_sock, (struct sockaddr *)&own, sizeof own);
    fcntl(b.sock, F_SETFL, O_NONBLOCK);
    fcntl(m_sock, F_SETFL, O_NONBLOCK);
    b.force_max_N = 3.3; b.force_cont_N = 0.88; b.ramp_N_per_s = 100.0; b.watchdog_ns = 50000000; b.tripped = 1;
    vclock = 1000000000;
    for (int k = 0; k < 4; k++) tick();
    int uncal_states = states, uncal_zero = fz == 0.0;
    double prev = 0.0, max_step = 0.0;
    for (int k = 0; k < 200; k++) { tick(); if (fz - prev > max_step) max_step = fz - prev; prev = fz; }
    double peak = fz;
    err_q[err_n++] = HD_EXCEEDED_MAX_FORCE_IMPULSE;
    int ret_recover = (int)tick(), zero_ticks = 0;
    for (int k = 0; k < 600; k++) {
        tick();
        zero_ticks += fz == 0.0;
        if (fz - prev > max_step) max_step = fz - prev;
        prev = fz;
    }
    double back = fz;
    for (int k = 0; k < 60000; k++) tick();  /* a minute at 3.3 N asked */
    double cont = fz;
    err_q[err_n++] = HD_COMM_ERROR;
    int ret_fatal = (int)tick();
    printf("{\"uncal_states\": %d, \"uncal_zero\": %d, \"updates\": %d, \"max_step\": %.9g, \"peak\": %.9g, "
           "\"ret_recover\": %d, \"zero_ticks\": %d, \"back\": %.9g, \"enables\": %d, \"cont\": %.9g, "
           "\"ret_fatal\": %d, \"disables\": %d, \"failed\": %u, \"hd_errors\": %llu}\n",
           uncal_states, uncal_zero, updates, max_step, peak, ret_recover, zero_ticks, back, enables, cont,
           ret_fatal, disables, b.failed, (unsigned long long)b.hd_errors);
    return 0;
}
"""


def test_the_c_bridge_ramps_derates_recovers_and_stops_like_the_python_one(tmp_path):
    """omni_bridge.c with -Wall -Werror against a stand-in HD/hd.h; its servo callback driven tick
    by tick on a virtual clock by a stub libHD, a loopback master answering every state with 3.3 N."""
    import json
    import shutil
    import subprocess

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    (tmp_path / "HD").mkdir()
    (tmp_path / "HD" / "hd.h").write_text(HD_H)
    (tmp_path / "harness.c").write_text(HARNESS)
    src = Path(__file__).resolve().parent.parent / "tools" / "omni_bridge.c"
    r = subprocess.run([cc, "-O2", "-Wall", "-Wextra", "-Werror", f"-I{tmp_path}", "-c", str(src), "-o",
                        str(tmp_path / "omni_bridge.o")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr  # as shipped: its own clock and main()
    exe = tmp_path / "harness"
    r = subprocess.run([cc, "-O1", "-Wall", "-Wextra", "-Werror", f"-I{tmp_path}", f'-DBRIDGE_SRC="{src}"',
                        str(tmp_path / "harness.c"), "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    print(f"\nomni_bridge.c against the stub: {out}")
    assert out["uncal_states"] == 0 and out["uncal_zero"] == 1 and out["updates"] == 1  # no state until calibrated
    assert out["max_step"] <= 0.1 + 1e-9 and out["peak"] == pytest.approx(3.3)  # ramped, never a step
    assert out["ret_recover"] == 1 and 495 <= out["zero_ticks"] <= 500 and out["enables"] == 1
    assert out["back"] == pytest.approx(3.3, rel=0.05)  # ramped back; the heat derates it a little
    assert out["cont"] == pytest.approx(0.88, rel=0.01)  # the continuous rating after a minute
    assert out["ret_fatal"] == 0 and out["disables"] == 1 and out["failed"] == 0x0302 and out["hd_errors"] == 2
    assert r.stderr.count("HD error") == 2  # each logged, once


CALLER_C = r"""
#include <pthread.h>
typedef unsigned (*cb_t)(void *);
static cb_t g_cb; static int g_n;
static void *run(void *a) { (void)a; for (int i = 0; i < g_n; i++) g_cb(0); return 0; }
int call_from_c_thread(cb_t cb, int n) {
    pthread_t t; g_cb = cb; g_n = n;
    if (pthread_create(&t, 0, run, 0)) return -1;
    return pthread_join(t, 0);
}
"""


def test_the_servo_thread_keeps_its_python_thread_state_between_ticks(tmp_path):
    """OpenHaptics calls the servo callback from a C thread. ctypes gives such a thread a Python
    thread state for each call and deletes it after (27-33 us a call measured, up to ms); the
    bridge keeps the first one. Seen from Python: a ``threading.local`` set in the first tick is
    still there in the later ones (it lives in the thread state) -- and is not, without the pin."""
    import ctypes
    import shutil
    import subprocess

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    (tmp_path / "caller.c").write_text(CALLER_C)
    lib_path = tmp_path / "libcaller.so"
    r = subprocess.run([cc, "-O1", "-Wall", "-Werror", "-shared", "-fPIC", str(tmp_path / "caller.c"), "-o",
                        str(lib_path), "-lpthread"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    lib = ctypes.CDLL(str(lib_path))
    ob = _omni()

    class CountingServo:
        def __init__(self) -> None:
            self.local = threading.local()
            self.fresh_states = 0
            self.ticks = 0

        def tick(self) -> bool:
            self.ticks += 1
            if not getattr(self.local, "seen", False):
                self.local.seen = True
                self.fresh_states += 1
            return True

        def fail(self, why: str) -> None:
            raise AssertionError(why)

    servo = CountingServo()
    callback = ob.servo_callback(servo)
    assert lib.call_from_c_thread(callback, 50) == 0
    assert servo.ticks == 50
    assert servo.fresh_states == 1  # one thread state for the whole servo, not one per tick

    unpinned = CountingServo()  # the same callback without the pin: a new thread state every tick
    saved = ob.pin_thread_state
    ob.pin_thread_state = lambda: None
    try:
        assert lib.call_from_c_thread(ob.servo_callback(unpinned), 50) == 0
    finally:
        ob.pin_thread_state = saved
    assert unpinned.fresh_states == 50
