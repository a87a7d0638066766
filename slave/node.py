"""The slave process: the slave core (controller + numba plant) on a precise schedule."""

from __future__ import annotations

import math
from typing import Any

from common.control import ControlParams
from common.messages import MasterState
from common.rt.node import NodeRun
from common.rt.periodic import PeriodicNode
from common.wire import MSG_MASTER_STATE
from slave.core import SLAVE_TRACE_COLUMNS, SlaveCore
from slave.params import PlantParams
from slave.plant import Plant, warm_up
from slave.serve import serve


class SlaveNode(PeriodicNode):
    role = "slave"
    expect_type = MSG_MASTER_STATE
    trace_columns = SLAVE_TRACE_COLUMNS
    peer_ticks_first = True  # the twin runs the master's tick, then the slave's, at one instant

    def __init__(self, run: NodeRun, control: ControlParams, plant: PlantParams) -> None:
        super().__init__(run)
        self.core = SlaveCore(control, Plant(plant), run.traffic.period_s, t0_s=run.traffic.slave_t0_s)
        self.peer_addr = (self.rt.host, self.rt.netem_slave_port)
        self.own_port = self.rt.slave_port

    async def setup(self) -> None:
        warm_up()  # compile or load the numba cache before the first deadline
        await super().setup()
        c = self.core
        # Where the JIT runs, it compiles here, in the set-up, not in the first tick: a call that
        # returns at once (its housekeeping is long due), on a copy that nothing else reads.
        serve(*self.kern.serve_args(), c.ci.copy(), c.cf.copy(), c.state.copy(), c._p, c.rows, math.inf, -math.inf)

    def serve_ticks(self, until_s: float) -> int:
        c = self.core
        return int(serve(*self.kern.serve_args(), c.ci, c.cf, c.state, c._p, c.rows, self.duration_s, until_s))

    def message(self, seq: int, t_s: float, *pay: float) -> MasterState:
        return MasterState(seq, t_s, *pay)

    def deliver(self, msg: MasterState, now_s: float) -> bool:
        return self.core.on_master_state(msg, now_s)

    def status(self) -> dict[str, Any]:
        s = self.core.state
        return {"sent": self.counters.get("sent", 0), "received": self.counters.get("received", 0),
                "xs_m": float(s[0]), "fs_N": self.core.fs_N, "u_V": self.core.u,
                "xm_rx_m": self.core.xm_rx_m, "watchdog": self.core.watchdog}

