"""The master process: the master core on a precise send schedule, slave data from the netem."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from common.messages import MasterState, SlaveState
from common.node import PeriodicNode
from common.rng import stream
from common.scenario import Scenario
from common.wire import MSG_SLAVE_STATE, encode_master
from master.core import MASTER_TRACE_COLUMNS, MasterCore
from master.operator import make_source


class MasterNode(PeriodicNode):
    role = "master"
    expect_type = MSG_SLAVE_STATE
    trace_columns = MASTER_TRACE_COLUMNS

    def __init__(self, scn: Scenario, seed: int, run_dir: Path, **kw: Any) -> None:
        super().__init__(scn, seed, run_dir, **kw)
        source = make_source(scn.operator, scn.plant.contact_m, scn.plant.ks_N_per_m, stream(seed, "operator"))
        self.core = MasterCore(scn.control, scn.master, source, scn.traffic.period_s)
        self.peer_addr = (self.rt.host, self.rt.netem_master_port)
        self.own_port = self.rt.master_port

    def encode(self, msg: MasterState, t_ns: int) -> bytes:
        return encode_master(msg, t_ns)

    def deliver(self, msg: SlaveState, now_s: float) -> None:
        self.core.on_slave_state(msg, now_s)

    def status(self) -> dict[str, Any]:
        c = self.core
        return {"sent": self.counters.get("sent", 0), "received": self.counters.get("received", 0),
                "x_m": c.x_m, "f_m": c.f_m, "xs_rx": c.xs_rx, "fs_rx": c.fs_rx}


def main(argv: list[str] | None = None) -> int:
    from teleop.cmd_nodes import node_main

    return node_main("master", argv)
