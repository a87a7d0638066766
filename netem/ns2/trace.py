"""Read an NS2 new-format trace (``$ns use-newtrace``) into per-direction packet fates.

Only the measured flows (``-If`` 1 = m2s, 2 = s2m, see netem.ns2.script) are kept:

- ``s ... -Nl AGT``: the CBR agent sent the packet (offer time), keyed by its uid ``-Ii``;
- ``r ... -Nl AGT``: the far agent received it (delivery time);
- ``d ... -Nl IFQ -Nw ---``: the interface queue was full (tail drop); ``-Nw ARP``: ARP held or
  dropped it (should not happen after the warm-up; counted apart).

Everything else that was sent and never received was lost in the MAC (retry limit); NS2 logs those
drops only with ``-macTrace ON``, which the comparison leaves off (it costs NS2 half its speed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common.errors import InputFileError

FLOWS = {"1": "m2s", "2": "s2m"}


@dataclass
class FlowTrace:
    t_send_s: dict[int, float] = field(default_factory=dict)
    t_recv_s: dict[int, float] = field(default_factory=dict)
    queue_drops: int = 0
    queue_uids: set[int] = field(default_factory=set)  # the packets the interface queue dropped
    arp_drops: int = 0
    other_drops: int = 0

    @property
    def sent(self) -> int:
        return len(self.t_send_s)

    @property
    def delivered(self) -> int:
        return len(self.t_recv_s)

    def send_times(self) -> np.ndarray:
        return np.array(sorted(self.t_send_s.values()))

    def delays_s(self) -> np.ndarray:
        s = self.t_send_s
        return np.array([t - s[u] for u, t in self.t_recv_s.items() if u in s])


def parse_trace(path: str) -> dict[str, FlowTrace]:
    out = {name: FlowTrace() for name in FLOWS.values()}
    try:
        fh = open(path)  # noqa: SIM115 -- closed below; the loop is the hot path
    except OSError as e:
        raise InputFileError(f"{path}: cannot read NS2 trace ({e.strerror})") from None
    with fh:
        for line in fh:
            if "-It cbr" not in line or not ("-If 1 " in line or "-If 2 " in line):
                continue  # (background stations' flows have ids 10 and up)
            tok = line.split()
            kv = dict(zip(tok[1::2], tok[2::2], strict=False))
            flow = FLOWS.get(kv.get("-If", ""))
            if flow is None:
                continue
            ft = out[flow]
            ev, level = tok[0], kv.get("-Nl")
            uid = int(kv["-Ii"])
            t = float(kv["-t"])
            if level == "AGT":
                if ev == "s":
                    ft.t_send_s[uid] = t
                elif ev == "r":
                    ft.t_recv_s.setdefault(uid, t)
            elif ev == "d":
                why = kv.get("-Nw")
                if level == "IFQ" and why == "---":
                    ft.queue_drops += 1
                    ft.queue_uids.add(uid)
                elif why == "ARP":
                    ft.arp_drops += 1
                else:
                    ft.other_drops += 1
    return out
