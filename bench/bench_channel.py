"""The virtual-time ``dcf`` channel alone against NS2 2.35 on the same configuration, same run.

Each configuration is a netem.ns2 validation case (10 s of measured traffic, seed 1): NS2's wall
time is the ``ns`` process on the generated script (trace parsing not counted); dcf's is the model
driven through offer / advance / next_deadline_s exactly as ``teleop channel`` drives it
("incremental"), and with every frame offered first and one ``advance`` ("batch", the same code).
Best of ``repeats``; the numba cache is loaded before timing. Without ``ns`` the NS2 side is
skipped with a message (``make validate-ns2`` installs it).
"""

from __future__ import annotations

import sys

from bench.report import Row

CASES = ("paper-2w-1ms-25m", "paper-2w-0.2ms-50m", "paper-1w-1ms-114m")
DURATION_S = 10.0


def measure(repeats: int = 3, duration_s: float = DURATION_S) -> list[dict]:
    from netem.ns2 import compare
    from netem.ns2.drive import run_dcf
    from netem.ns2.runner import find_ns, run_ns2

    compare.warm_up()
    have_ns = find_ns() is not None
    by_name = {c.name: c for c in compare.CASES}
    out = []
    for name in CASES:
        case = by_name[name]
        setup = case.setup(1, duration_s)
        ns_w = [run_ns2(setup).wall_s for _ in range(repeats)] if have_ns else []
        inc, bat = [], []
        events = 0
        for _ in range(repeats):
            r = run_dcf(setup, 1)  # wall_s: the offer/advance loop (frames created inside), model only
            inc.append(r.wall_s)
            bat.append(run_dcf(setup, 1, batch=True).wall_s)
            events = r.events
        packets = sum(d.sent for d in r.dirs.values())
        out.append({"case": name, "describe": case.describe, "packets": packets, "events": events,
                    "ns2_s": min(ns_w) if ns_w else None, "dcf_s": min(inc), "dcf_batch_s": min(bat)})
    return out


def rows(repeats: int = 3) -> list[Row]:
    res = measure(repeats)
    out = []
    for r in res:
        base = r["ns2_s"] or 0.0
        bname = "NS2 2.35, same run" if r["ns2_s"] else "NS2 not installed"
        for key, how in (("dcf_s", "incremental"), ("dcf_batch_s", "batch")):
            out.append(Row(f"dcf channel alone, {r['describe']}, {DURATION_S:g} s ({how})", r[key], "s",
                           bname, base, target="<= 1" if base else ""))
    return out


def main() -> int:
    from netem.ns2.runner import find_ns

    if find_ns() is None:
        print("ns (NS2 2.35) not found: NS2 side skipped (`make validate-ns2` installs it)", file=sys.stderr)
    res = measure()
    print(f"{'configuration (10 s of traffic, seed 1)':44s} {'packets':>8s} {'NS2 s':>8s} {'dcf s':>8s} "
          f"{'NS2/dcf':>8s} {'batch s':>8s} {'NS2/batch':>9s}")
    for r in res:
        ns = r["ns2_s"]
        ratio = f"{ns / r['dcf_s']:8.2f}" if ns else f"{'-':>8s}"
        ratio_b = f"{ns / r['dcf_batch_s']:9.2f}" if ns else f"{'-':>9s}"
        ns_s = f"{ns:8.3f}" if ns else f"{'-':>8s}"
        print(f"{r['describe']:44s} {r['packets']:8d} {ns_s} {r['dcf_s']:8.3f} {ratio} "
              f"{r['dcf_batch_s']:8.3f} {ratio_b}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
