"""Does the Python bridge's servo wait for the GIL? tools/omni_bridge.py's servo (its Python tick, or
its C tick, ``--servo``) under the stub libHD's real 1 kHz scheduler thread (bench/hd_stub.py),
while the bridge's main thread either idles (blocked in ``time.sleep``, the GIL released, as in
``_follow``) or is busy in pure Python (a tight loop that holds the GIL but for the switch
interval). A responder process answers every state with a force command, as a master would.

    python -m bench.bench_bridge_gil --servo python --main busy --duration 10
    python -m bench.bench_bridge_gil --all --duration 10      # every combination, interleaved

Each combination runs in a process of its own (the stub has one scheduler per process) and
reports the stub's own record: servo intervals (> 2 ms counted), callback durations, and the
responder's count of states. No `teleop run`: the point is the bridge's process alone.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.bench_bridge_soak import build

ROOT = Path(__file__).resolve().parent.parent

# The master's stand-in: answers each state at once with 1 N along -x (valid 20 ms).
RESPONDER = r"""
import socket, struct, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
st = struct.Struct("<2sBBIq3d3dII")
fc = struct.Struct("<2sBBIIIqq3dII")
k = 0
while True:
    data, addr = s.recvfrom(2048)
    if data == b"quit":
        break
    if len(data) != 72:
        continue
    _, _, _, seq, t, *_ = st.unpack(data)
    s.sendto(fc.pack(b"TB", 1, 2, k, seq, 20000, t, 0, -1.0, 0.0, 0.0, 0, 100), addr)
    k += 1
"""

# The bridge's process: the servo as main() builds it, the main thread idle or busy for a while.
CHILD = r"""
import ctypes, json, os, socket, sys, time
sys.path.insert(0, os.environ["OB_ROOT"])
sys.path.insert(0, os.path.join(os.environ["OB_ROOT"], "tools"))
import omni_bridge as ob
from common.bridge.protocol import BridgeDevice, ForceLimiter
servo_kind, main_kind, duration = sys.argv[1], sys.argv[2], float(sys.argv[3])
master = ("127.0.0.1", int(sys.argv[4]))
io = ob.OpenHapticsIO()
io.open("Default Device")
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 0))
sock.setblocking(False)
dev = BridgeDevice(3.3, 0.05, peer=master, limiter=ForceLimiter(3.3, 0.88, 100.0))
if servo_kind == "c":
    servo = ob.CompiledServo(ob.load_servo_lib(), sock, master, dev, ob.hd_api(io.lib), calib_style=io.style)
else:
    servo = ob.Servo(sock, master, dev, io)
sys.setswitchinterval(float(os.environ.get("OB_SWITCH_S", "0.0005")))  # as main() does
import gc
gc.collect()
gc.freeze()
if isinstance(servo, ob.CompiledServo):
    io.start(*servo.callback())
else:
    io.start(ob.servo_callback(servo))
t_end = time.monotonic() + duration
spins = 0
if main_kind == "busy":  # pure Python, holding the GIL but for the switch interval
    while time.monotonic() < t_end:
        for _ in range(1000):
            spins += 1
else:
    while time.monotonic() < t_end:
        time.sleep(0.05)
        if isinstance(servo, ob.CompiledServo):
            servo.sync()
servo.stopping = True
time.sleep(0.05)
io.close()
if isinstance(servo, ob.CompiledServo):
    servo.sync()
s = dev.stats()
print(json.dumps({"sent": s["sent"], "answered": s["answered"], "failed": servo.failed, "spins": spins,
                  "counters": s["counters"]}))
"""


def run_one(servo: str, main: str, duration_s: float, work: Path, switch_s: float = 0.0005,
            priority: int = 2) -> dict[str, Any]:
    """One combination in a fresh process; the stub's record and the bridge's counters."""
    built = build(work, "py")
    stats = work / f"hd_stub_{servo}_{main}_{time.monotonic_ns()}.json"
    resp = subprocess.Popen([sys.executable, "-c", RESPONDER], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL,
                            text=True)
    try:
        assert resp.stdout is not None
        port = int(resp.stdout.readline())
        env = {**os.environ, "HD_STUB_STATS": str(stats), "HD_STUB_PRIORITY": str(priority),
               "HD_STUB_LIB": str(built["lib"]), "OB_ROOT": str(ROOT), "OB_SWITCH_S": f"{switch_s:g}",
               "PYTHONPATH": os.pathsep.join([str(built["pythonpath"]), str(ROOT)])}
        r = subprocess.run([sys.executable, "-c", CHILD, servo, main, f"{duration_s:g}", str(port)], env=env,
                           capture_output=True, text=True, timeout=duration_s + 60)
    finally:
        import socket
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as q:
            q.sendto(b"quit", ("127.0.0.1", port))
        try:
            resp.wait(5)
        except subprocess.TimeoutExpired:
            resp.kill()
            resp.wait(5)
        if resp.stdout is not None:
            resp.stdout.close()
    if r.returncode != 0:
        raise RuntimeError(f"bridge process ({servo}, {main}) exited {r.returncode}:\n{r.stderr[-2000:]}")
    st = json.loads(stats.read_text())
    st.pop("interval_hist_us", None)
    bridge = json.loads(r.stdout.strip().splitlines()[-1])
    return {"servo": servo, "main": main, "switch_s": switch_s, "duration_s": duration_s,
            "intervals": st["intervals"], "over_2ms": st["over_2ms"], "over_1500us": st["over_1500us"],
            "interval_us": st["interval_us"], "callback_us": st["callback_us"], "callbacks": st["callbacks"],
            "callback_over_1ms": st["callback_over_1ms"], "callback_over_2ms": st["callback_over_2ms"],
            "over_2ms_after_long_callback": st["over_2ms_after_long_callback"],
            "policy": st["policy"], "bridge": bridge}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_bridge_gil", description=__doc__.split("\n\n")[0])
    ap.add_argument("--servo", choices=("python", "c"), default="python")
    ap.add_argument("--main", choices=("idle", "busy"), default="idle")
    ap.add_argument("--all", action="store_true", help="every servo x main combination, interleaved, --rounds times")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per combination")
    ap.add_argument("--switch", type=float, default=0.0005, help="sys.setswitchinterval, s (the bridge's 0.5 ms)")
    args = ap.parse_args(argv)
    combos = [(s, m) for s in ("python", "c") for m in ("idle", "busy")] if args.all else [(args.servo, args.main)]
    out = []
    with tempfile.TemporaryDirectory(prefix="bridge_gil_") as d:
        for _ in range(args.rounds if args.all else 1):
            for s, m in combos:
                r = run_one(s, m, args.duration, Path(d), args.switch)
                out.append(r)
                print(f"{s:6} main {m:4}: > 2 ms {r['over_2ms']:5} of {r['intervals']}, interval max "
                      f"{r['interval_us']['max'] / 1e3:.2f} ms, callback p50/p99/max {r['callback_us']['p50']:.0f}/"
                      f"{r['callback_us']['p99']:.0f}/{r['callback_us']['max']:.0f} us, callbacks > 1 ms "
                      f"{r['callback_over_1ms']}, "
                      f"gaps after one {r['over_2ms_after_long_callback']}, answered "
                      f"{r['bridge']['answered']}", flush=True)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
