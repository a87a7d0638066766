"""A device bridge against ``teleop run omni`` on the wall clock, its HD library a stub with a real
1 kHz scheduler (bench/hd_stub.py): every servo-callback interval and the bridge's memory.

    python -m bench.bench_bridge_soak --bridge c --duration 3600 --out /tmp/soak/c
    python -m bench.bench_bridge_soak --bridge py --duration 3600 --out /tmp/soak/py --port-base 47520

``c``: tools/omni_bridge.c, unmodified, compiled (-O2 -Wall -Wextra -Werror) against the stand-in
``HD/hd.h`` and linked to the stub libHD (a shared library). ``py``: tools/omni_bridge.py with a
stand-in ``pyOpenHaptics`` on PYTHONPATH whose ``hd._lib_hd`` is the same stub library, so its
servo callback is called from the stub's C scheduler thread, as with OpenHaptics: by default its
C tick (tools/omni_servo.c), ``--servo python`` its ctypes callback (the bridge before
2026-12-24). The run: ``teleop run omni`` (master, netem, slave) with its ports moved to
``--port-base`` + 1..4 and the bridge port to ``--port-base`` + 10 (all on 127.0.0.1), the bridge
started right after it (its states before START are counted ``before_start`` by the master), and
stopped (SIGINT) when the run has ended. Every 10 s the bridge's VmRSS and the load average are
sampled. DIR/bridge_soak.json has the figures; the stub's own record is DIR/hd_stub.json, the
bridge's stderr DIR/bridge.log, the run DIR/run.

Not in ``make bench``'s default list: its point is the hour (``rows()`` runs ``BRIDGE_SOAK_S``,
default 3600 s, per bridge).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from bench.hd_stub import LIBHD_C, write_fake_pyopenhaptics, write_header
from bench.report import Row

ROOT = Path(__file__).resolve().parent.parent
SAMPLE_S = 10.0
PORT_BASE = {"c": 47500, "py": 47520}  # away from the defaults (47101-47110) that tests and users run on


# The host's baseline: the stub's scheduler calling a callback that does nothing, no run.
NOOP_C = r"""
#include <HD/hd.h>
#include <stdlib.h>
#include <unistd.h>
static HDCallbackCode HDCALLBACK noop(void *d) { (void)d; return HD_CALLBACK_CONTINUE; }
int main(int argc, char **argv) {
    double s = argc > 1 ? atof(argv[1]) : 10.0;
    hdInitDevice(HD_DEFAULT_DEVICE);
    HDSchedulerHandle h = hdScheduleAsynchronous(noop, NULL, HD_MAX_SCHEDULER_PRIORITY);
    hdStartScheduler();
    usleep((useconds_t)(s * 1e6));
    hdStopScheduler();
    hdUnschedule(h);
    return 0;
}
"""


def build(work: Path, bridge: str) -> dict[str, Path]:
    """The stub libHD (and, for ``c``, the bridge linked to it) in ``work``."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no C compiler")
    inc = write_header(work / "include")
    src = work / "libHD_stub.c"
    src.write_text(LIBHD_C)
    lib = work / "libHD.so"
    flags = ["-O2", "-Wall", "-Wextra", "-Werror"]
    _cc([cc, *flags, "-fPIC", "-shared", f"-I{inc}", str(src), "-o", str(lib), "-lpthread", "-lm"])
    out = {"lib": lib}
    if bridge == "none":
        (work / "noop.c").write_text(NOOP_C)
        exe = work / "noop"
        _cc([cc, *flags, f"-I{inc}", str(work / "noop.c"), "-o", str(exe), f"-L{work}", "-lHD",
             f"-Wl,-rpath,{work}", "-lm", "-lpthread"])
        out["exe"] = exe
    elif bridge == "c":
        exe = work / "omni_bridge"
        _cc([cc, *flags, f"-I{inc}", str(ROOT / "tools" / "omni_bridge.c"), "-o", str(exe), f"-L{work}", "-lHD",
             f"-Wl,-rpath,{work}", "-lm", "-lpthread"])
        out["exe"] = exe
    else:
        out["pythonpath"] = write_fake_pyopenhaptics(work / "py")
    return out


def _cc(cmd: list[str]) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}:\n{r.stderr}")


def rss_kB(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def loadavg() -> list[float]:
    try:
        return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return []


def cpu_ticks() -> list[int]:
    """/proc/stat's all-CPU line: user nice system idle iowait irq softirq steal (clock ticks)."""
    try:
        return [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:9]]
    except (OSError, ValueError, IndexError):
        return []


def _cpu_figures(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Busy and steal shares of the machine's CPUs between consecutive samples (max and overall)."""
    ticks = [s["cpu_ticks"] for s in samples if s.get("cpu_ticks")]
    busy, steal = [], []
    for a, b in zip(ticks, ticks[1:], strict=False):
        d = [y - x for x, y in zip(a, b, strict=True)]
        tot = sum(d)
        if tot > 0:
            busy.append(100.0 * (tot - d[3] - d[4]) / tot)
            steal.append(100.0 * d[7] / tot)
    if len(ticks) < 2:
        return {}
    d = [y - x for x, y in zip(ticks[0], ticks[-1], strict=True)]
    tot = sum(d) or 1
    return {"host_cpu_busy_pct": {"mean": 100.0 * (tot - d[3] - d[4]) / tot, "max_10s": max(busy, default=None)},
            "host_cpu_steal_pct": {"mean": 100.0 * d[7] / tot, "max_10s": max(steal, default=None)}}


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return " ".join(map(str, loadavg()))


def _default_sigint() -> None:
    """In the child before exec: SIGINT back to its default. Started in the background by a
    non-interactive shell (``nohup ... &``), this process and so its children ignore SIGINT, and a
    Python child that starts with SIGINT ignored never raises KeyboardInterrupt: the Python bridge
    then never stopped (the 2-minute trial's bridge was killed after its 15 s grace)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _stop(p: subprocess.Popen, sig: int, grace_s: float) -> int | None:
    """``sig`` to the process, then SIGKILL to its group after ``grace_s``; its exit code."""
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            p.send_signal(sig)
        try:
            p.wait(grace_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(10)
    return p.returncode


def _bridge_counts(log: str) -> dict[str, int]:
    """The last status line's sent / answered (both bridges print one each second)."""
    hits = re.findall(r"sent (\d+) answered (\d+)", log)
    out = {"sent": int(hits[-1][0]), "answered": int(hits[-1][1])} if hits else {}
    errs = re.findall(r"HD errors (\d+)", log)  # the C bridge's count
    if errs:
        out["hd_errors"] = int(errs[-1])
    trips = re.findall(r"\(trips (\d+)\)", log)  # the C bridge's watchdog trips
    if trips:
        out["watchdog_trips"] = int(trips[-1])
    return out


def soak(bridge: str, duration_s: float, out: Path, port_base: int | None = None, priority: int = 2,
         sample_s: float = SAMPLE_S, ports: list[int] | None = None, servo: str = "auto") -> dict[str, Any]:
    """One bridge against ``teleop run omni`` for ``duration_s``; writes and returns bridge_soak.json.
    ``ports``: master, netem (master side), netem (slave side), slave, bridge; default ``port_base`` +
    1, 2, 3, 4, 10. ``servo``: the Python bridge's ``--servo`` (auto, c, python)."""
    if bridge not in ("c", "py"):
        raise ValueError(f"bridge {bridge!r}: c or py")
    base = PORT_BASE[bridge] if port_base is None else port_base
    if ports is None:
        ports = [base + 1, base + 2, base + 3, base + 4, base + 10]
    out.mkdir(parents=True, exist_ok=True)
    run_dir = out / "run"
    if run_dir.exists():
        shutil.rmtree(run_dir)
    stats_path = out / "hd_stub.json"
    stats_path.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="bridge_soak_") as tmp:
        built = build(Path(tmp), bridge)
        env = {**os.environ, "HD_STUB_STATS": str(stats_path), "HD_STUB_PRIORITY": str(priority),
               "HD_STUB_LIB": str(built["lib"])}
        bridge_port = ports[4]
        settings = {"realtime.master_port": ports[0], "realtime.netem_master_port": ports[1],
                    "realtime.netem_slave_port": ports[2], "realtime.slave_port": ports[3],
                    "realtime.bridge_port": bridge_port, "realtime.host": "127.0.0.1",
                    "realtime.bridge_host": "127.0.0.1"}
        run_cmd = [sys.executable, "-m", "teleop", "run", "omni", "--duration", f"{duration_s:g}", "--quiet",
                   "--out", str(run_dir)]
        for k, v in settings.items():
            run_cmd += ["--set", f"{k}={v}"]
        if bridge == "c":
            br_cmd = [str(built["exe"]), "127.0.0.1", str(bridge_port)]
        else:
            br_cmd = [sys.executable, str(ROOT / "tools" / "omni_bridge.py"), "--master", f"127.0.0.1:{bridge_port}",
                      "--bind", "127.0.0.1", "--duration", f"{duration_s + 120:g}", "--servo", servo]
            env["PYTHONPATH"] = os.pathsep.join([str(built["pythonpath"]), str(ROOT)])
        result: dict[str, Any] = {"bridge": bridge, "duration_s": duration_s, "ports": ports,
                                  "servo_tick": servo if bridge == "py" else "c",
                                  "hd_library": "stub (bench/hd_stub.py), not a device",
                                  "uptime_start": uptime(), "started_unix_s": time.time()}
        samples: list[dict[str, Any]] = []
        run_log = (out / "teleop_run.log").open("w")
        br_log_path = out / "bridge.log"
        br_log = br_log_path.open("w")
        run_p = br_p = None
        interrupted = False
        try:
            run_p = subprocess.Popen(run_cmd, cwd=ROOT, stdout=run_log, stderr=subprocess.STDOUT,
                                     start_new_session=True, preexec_fn=_default_sigint)
            br_p = subprocess.Popen(br_cmd, cwd=ROOT, env=env, stdout=br_log, stderr=subprocess.STDOUT,
                                    start_new_session=True, preexec_fn=_default_sigint)
            t0 = time.monotonic()
            deadline = t0 + duration_s + 120 + 0.05 * duration_s  # the run's setup and its summary
            next_sample = t0 + 2.0  # once the bridge has exec()ed
            while run_p.poll() is None and time.monotonic() < deadline:
                now = time.monotonic()
                if now >= next_sample:
                    next_sample += sample_s
                    samples.append({"t_s": round(now - t0, 1), "rss_kB": rss_kB(br_p.pid),
                                    "bridge_alive": br_p.poll() is None, "loadavg": loadavg(),
                                    "cpu_ticks": cpu_ticks()})
                time.sleep(min(0.5, max(0.0, next_sample - time.monotonic())))
            if run_p.poll() is None:
                result["run_timed_out"] = True
        except KeyboardInterrupt:
            interrupted = True
        finally:
            samples.append({"t_s": round(time.monotonic() - t0, 1) if "t0" in locals() else 0.0,
                            "rss_kB": rss_kB(br_p.pid) if br_p else None,
                            "bridge_alive": br_p is not None and br_p.poll() is None, "loadavg": loadavg(),
                            "cpu_ticks": cpu_ticks()})
            result["bridge_exited_early"] = br_p is not None and br_p.poll() is not None
            rc_run = _stop(run_p, signal.SIGINT, 60) if run_p else None
            rc_br = _stop(br_p, signal.SIGINT, 15) if br_p else None
            run_log.close()
            br_log.close()
    result["interrupted"] = interrupted
    result["uptime_end"] = uptime()
    result["run_exit_code"] = rc_run
    result["bridge_exit_code"] = rc_br
    log = br_log_path.read_text(errors="replace")
    result["bridge_counts"] = _bridge_counts(log)
    result["bridge_hd_error_lines"] = [ln for ln in log.splitlines() if re.search(r"\bHD error\b", ln)][:20]
    result.update(_stub_figures(stats_path))
    result.update(_rss_figures(samples))
    result["load_max_1min"] = max((s["loadavg"][0] for s in samples if s["loadavg"]), default=None)
    result.update(_cpu_figures(samples))
    result.update(_run_figures(run_dir))
    result["samples"] = samples
    (out / "bridge_soak.json").write_text(json.dumps(result, indent=1))
    return result


def baseline(duration_s: float, out: Path, priority: int = 2) -> dict[str, Any]:
    """The host's own noise: the stub's scheduler calling a no-op callback, no bridge, no run."""
    out.mkdir(parents=True, exist_ok=True)
    stats_path = out / "hd_stub.json"
    stats_path.unlink(missing_ok=True)
    result: dict[str, Any] = {"bridge": "none", "duration_s": duration_s, "uptime_start": uptime()}
    c0 = cpu_ticks()
    with tempfile.TemporaryDirectory(prefix="bridge_soak_") as tmp:
        built = build(Path(tmp), "none")
        env = {**os.environ, "HD_STUB_STATS": str(stats_path), "HD_STUB_PRIORITY": str(priority)}
        p = subprocess.Popen([str(built["exe"]), f"{duration_s:g}"], env=env, start_new_session=True)
        try:
            p.wait(duration_s + 60)
        except (KeyboardInterrupt, subprocess.TimeoutExpired):
            result["interrupted"] = True  # hd_stub.json then holds the last 10-s record
        rc = _stop(p, signal.SIGTERM, 5)
    result["exit_code"] = rc
    result["uptime_end"] = uptime()
    result.update(_stub_figures(stats_path))
    result.update(_cpu_figures([{"cpu_ticks": c0}, {"cpu_ticks": cpu_ticks()}]))
    (out / "bridge_soak.json").write_text(json.dumps(result, indent=1))
    return result


def _stub_figures(path: Path) -> dict[str, Any]:
    try:
        st = json.loads(path.read_text())
    except (OSError, ValueError):
        return {"servo": None}
    st.pop("interval_hist_us", None)
    iv = st["interval_us"]
    return {"servo": st, "servo_interval_us": {k: iv[k] for k in ("p50", "p99", "p999", "max")},
            "servo_over_2ms": st["over_2ms"], "servo_callbacks": st["callbacks"],
            "servo_callbacks_per_s": st["callbacks"] / st["t_s"] if st["t_s"] > 0 else None}


def _rss_figures(samples: list[dict[str, Any]]) -> dict[str, Any]:
    rss = [(s["t_s"], s["rss_kB"]) for s in samples if s["rss_kB"]]
    if not rss:
        return {"rss_kB": None}
    warm = [r for t, r in rss if t >= 60.0] or [rss[-1][1]]
    return {"rss_kB": {"first": rss[0][1], "last": rss[-1][1], "max": max(r for _, r in rss),
                       "after_60s": warm[0], "growth_after_60s": rss[-1][1] - warm[0],
                       "growth_after_60s_pct": 100.0 * (rss[-1][1] - warm[0]) / warm[0], "samples": len(rss)}}


def _run_figures(run_dir: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    try:
        s = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return {"summary": None}
    out["summary"] = {k: s.get(k) for k in ("complete", "records_complete", "ran_s", "region", "indices",
                                             "exit_code", "interrupted", "verdict")}
    out["master_bridge"] = s.get("bridge")
    out["host_late"] = s.get("host_late")
    return out


def rows() -> list[Row]:
    """Both bridges for ``BRIDGE_SOAK_S`` (default 3600 s) each: long; not in ``make bench``'s list."""
    duration = float(os.environ.get("BRIDGE_SOAK_S", "3600"))
    out: list[Row] = []
    with tempfile.TemporaryDirectory() as d:
        for bridge in ("c", "py"):
            r = soak(bridge, duration, Path(d) / bridge)
            tag = f"bridge soak {bridge}, {duration / 60:g} min"
            iv = r.get("servo_interval_us") or {}
            out.append(Row(f"{tag}: servo interval max", iv.get("max", float("nan")), "us", "period", 1000.0,
                           target="<= 2000"))
            out.append(Row(f"{tag}: servo interval p99", iv.get("p99", float("nan")), "us", "period", 1000.0))
            out.append(Row(f"{tag}: servo intervals > 2 ms", r.get("servo_over_2ms", -1), "", "none", 0.0,
                           target="<= 0"))
            m = r.get("rss_kB") or {}
            if m:
                out.append(Row(f"{tag}: bridge resident memory at the end", m["last"] / 1024, "MiB", "after 60 s",
                               m["after_60s"] / 1024, target=f"<= {1.05 * m['after_60s'] / 1024:.2f}"))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.bench_bridge_soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--bridge", choices=("c", "py", "none"), required=True,
                    help="none: the host's baseline, the stub scheduler with a no-op callback and no run")
    ap.add_argument("--duration", type=float, default=3600.0, help="seconds (default 3600)")
    ap.add_argument("--out", type=Path, default=None, help="directory (default /tmp/bridge_soak_<bridge>)")
    ap.add_argument("--port-base", type=int, default=None,
                    help="testbed ports BASE+1..4, bridge port BASE+10 (default 47500 for c, 47520 for py)")
    ap.add_argument("--servo", choices=("auto", "c", "python"), default="auto",
                    help="py: the bridge's servo tick (tools/omni_bridge.py --servo; default auto, the C one)")
    ap.add_argument("--priority", type=int, default=2,
                    help="SCHED_FIFO priority of the stub's servo thread, 0 for SCHED_OTHER (default 2)")
    args = ap.parse_args(argv)

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt  # soak() then stops the run and the bridge, and still writes its JSON

    signal.signal(signal.SIGTERM, on_term)
    out = args.out or Path(tempfile.gettempdir()) / f"bridge_soak_{args.bridge}"
    if args.bridge == "none":
        r = baseline(args.duration, out, args.priority)
        print(json.dumps({k: v for k, v in r.items() if k != "servo"}, indent=1))
        return 0 if r.get("servo") is not None else 1
    r = soak(args.bridge, args.duration, out, args.port_base, args.priority, servo=args.servo)
    short = {k: r.get(k) for k in ("bridge", "servo_tick", "duration_s", "servo_interval_us", "servo_over_2ms",
                                   "servo_callbacks_per_s", "rss_kB", "bridge_counts", "run_exit_code",
                                   "bridge_exit_code", "uptime_start", "uptime_end", "host_cpu_busy_pct",
                                   "host_cpu_steal_pct")}
    short["summary"] = {k: (r.get("summary") or {}).get(k) for k in ("complete", "region")}
    print(json.dumps(short, indent=1))
    print(f"-> {out / 'bridge_soak.json'}")
    return 0 if r.get("run_exit_code") == 0 and r.get("servo") is not None else 1


if __name__ == "__main__":
    raise SystemExit(main())
