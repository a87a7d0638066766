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
        self._running = [0.0, 0.0, 0.0, 0.0]  # ISE_x, IAE_x, ISE_F, IAE_F in SI, from the start

    def tick(self) -> None:
        super().tick()
        # Running ISE/IAE as the master sees them (against the slave data it holds), for the
        # dashboard only; the run's real indices come from the traces afterwards.
        c = self.core
        if c.xs_rx is not None:
            dt = c.period_s
            ex = c.x_m - c.xs_rx
            ef = c.f_m / c.c.H - c.fs_rx
            r = self._running
            r[0] += ex * ex * dt
            r[1] += abs(ex) * dt
            r[2] += ef * ef * dt
            r[3] += abs(ef) * dt

    def encode(self, msg: MasterState, t_ns: int) -> bytes:
        return encode_master(msg, t_ns)

    def deliver(self, msg: SlaveState, now_s: float) -> None:
        self.core.on_slave_state(msg, now_s)

    def status(self) -> dict[str, Any]:
        c = self.core
        t = max(self.clock.now_s(), 1e-9)
        norm = self.scn.indices.normalise_to_s
        k = 1.0 if norm is None else norm / t
        ise_x, iae_x, ise_F, iae_F = self._running
        return {"sent": self.counters.get("sent", 0), "received": self.counters.get("received", 0),
                "x_m": c.x_m, "f_m": c.f_m, "xs_rx": c.xs_rx, "fs_rx": c.fs_rx,
                "running": {"ise_x": ise_x * 1e6 * k, "iae_x": iae_x * 1e3 * k, "ise_F": ise_F * k,
                            "iae_F": iae_F * k}}


def main(argv: list[str] | None = None) -> int:
    from teleop.cmd_nodes import node_main

    return node_main("master", argv)
