"""The slave process: the slave core (controller + numba plant) on a precise schedule."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from common.messages import MasterState, SlaveState
from common.node import PeriodicNode
from common.scenario import Scenario
from common.wire import MSG_MASTER_STATE, encode_slave
from slave.core import SLAVE_TRACE_COLUMNS, SlaveCore
from slave.plant import Plant, warm_up


class SlaveNode(PeriodicNode):
    role = "slave"
    expect_type = MSG_MASTER_STATE
    trace_columns = SLAVE_TRACE_COLUMNS

    def __init__(self, scn: Scenario, seed: int, run_dir: Path, **kw: Any) -> None:
        super().__init__(scn, seed, run_dir, **kw)
        self.core = SlaveCore(scn.control, Plant(scn.plant), scn.traffic.period_s, t0_s=scn.traffic.slave_t0_s)
        self.peer_addr = (self.rt.host, self.rt.netem_slave_port)
        self.own_port = self.rt.slave_port

    async def setup(self) -> None:
        warm_up()  # compile or load the numba cache before the first deadline
        await super().setup()

    def encode(self, msg: SlaveState, t_ns: int) -> bytes:
        return encode_slave(msg, t_ns)

    def deliver(self, msg: MasterState, now_s: float) -> bool:
        return self.core.on_master_state(msg, now_s)

    def status(self) -> dict[str, Any]:
        s = self.core.state
        return {"sent": self.counters.get("sent", 0), "received": self.counters.get("received", 0),
                "x_s": float(s[0]), "u": self.core.u, "xm_rx": self.core.xm_rx}


def main(argv: list[str] | None = None) -> int:
    from teleop.cmd_nodes import node_main

    return node_main("slave", argv)
