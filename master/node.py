"""The master process: the master core on a precise send schedule, slave data from the netem.

With ``operator.source: device`` it also binds the device-bridge port (realtime.bridge_host:
bridge_port): each tick drains it into the device source before the core ticks, and sends the
force commands after (master/device_source.py, docs/bridge.md). Every run records the operator's
trajectory in operator.csv (master/recording.py).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from common.bridge.device import BridgePort, DeviceSource
from common.control import ControlParams
from common.messages import SlaveState
from common.rng import stream
from common.rt import kernels as rk
from common.rt.node import NodeRun
from common.rt.periodic import PeriodicNode
from common.traffic import tick_times
from common.wire import MSG_SLAVE_STATE
from master.core import MASTER_TRACE_COLUMNS, R_VINT, R_XINT, MasterCore
from master.device import MasterParams
from master.operator import OperatorParams, OperatorSource, Spring, intentions, make_source
from master.recording import DRIVERS, OPERATOR_COLUMNS, OPERATOR_FILE, TappedSource, check_operator_drive, driver_label
from master.serve import serve

_T, _XM, _VM, _FM = (MASTER_TRACE_COLUMNS.index(c) for c in ("t_s", "xm_m", "vm_m_per_s", "fm_N"))


class IntentionTable:
    """The operator's intention at the master's tick instants, asked ahead of the compiled ticks
    (master/serve.py): the source is asked at each tick's instant, in tick order, as the twin
    asks it, so a tick gets the very floats the twin's would. A run of up to ``SETUP_TICKS`` is
    asked whole at set-up (~0.56 us a tick: 0.1 s at most); a longer one is kept ``AHEAD_S``
    ahead at each flush."""

    SETUP_TICKS = 200_000
    AHEAD_S = 1.0
    STEP_TICKS = 64  # asked per housekeeping step (~40 us)

    def __init__(self, source: OperatorSource, t0_s: float, period_s: float, duration_s: float) -> None:
        self.source = source
        self.t0_s, self.period_s, self.duration_s = t0_s, period_s, duration_s
        self.n = len(tick_times(t0_s, period_s, duration_s))  # the run's ticks
        self.ahead = max(1, int(self.AHEAD_S / period_s))
        self.k0 = 0  # the tick of x[0]
        self.x = self.v = np.zeros(0)
        self.fill(0, self.n if self.n <= self.SETUP_TICKS else self.ahead)

    def fill_steps(self, k_now: int) -> Iterator[None]:
        """Keep the table ``AHEAD_S`` ahead of tick ``k_now``, ``STEP_TICKS`` at a time."""
        while self.k0 + len(self.x) < min(k_now + self.ahead, self.n):
            yield
            self.fill(k_now, self.k0 + len(self.x) + self.STEP_TICKS)

    def fill(self, k_now: int, k_end: int) -> None:
        """Ask the ticks up to ``k_end`` (exclusive; at most the run's), those before ``k_now`` dropped."""
        have = self.k0 + len(self.x)
        k_end = min(k_end, self.n)
        if k_end <= have:
            return
        t = tick_times(self.t0_s, self.period_s, self.duration_s, have, k_end - have)  # the cores' floats
        x, v = intentions(self.source, t)
        keep = slice(max(k_now - self.k0, 0), None)
        self.x = np.concatenate((self.x[keep], x))
        self.v = np.concatenate((self.v[keep], v))
        self.k0 = max(k_now, self.k0)


class MasterNode(PeriodicNode):
    role = "master"
    expect_type = MSG_SLAVE_STATE
    trace_columns = MASTER_TRACE_COLUMNS

    def __init__(self, run: NodeRun, control: ControlParams, master: MasterParams, operator: OperatorParams,
                 spring: Spring) -> None:
        super().__init__(run)
        check_operator_drive(operator, master.hand, run.rt)
        source = make_source(operator, spring, stream(run.seed, "operator"), master=master)
        self.device = source if isinstance(source, DeviceSource) else None
        self.bridge: BridgePort | None = None
        self.tap = TappedSource(source, driver_label(operator), log=self.device is not None)
        self.core = MasterCore(control, master, self.tap, run.traffic.period_s)
        if self.tap.codes is not None:
            self.tap.codes.clear()  # the core asked for its start position: not a tick
        self.peer_addr = (self.rt.host, self.rt.netem_master_port)
        self.own_port = self.rt.master_port
        self.table: IntentionTable | None = None

    async def setup(self) -> None:
        if self.device is None:  # a script or a replay: the ticks are compiled (master/serve.py)
            self.table = IntentionTable(self.tap.inner, self.core.t0_s, self.core.period_s, self.duration_s)
            self.serve_ticks = self._serve_ticks
        await super().setup()
        self.operator_rec = self.recorder(OPERATOR_FILE, OPERATOR_COLUMNS, labels={"driver": DRIVERS})
        self._driver_code = DRIVERS.index(self.tap.label)
        if self.table is not None:
            # Where the JIT runs, it compiles here, in the set-up, not in the first tick: a call
            # that returns at once (its housekeeping is long due), on copies nothing else reads.
            c, tab = self.core, self.table
            serve(*self.kern.serve_args(), c.ci.copy(), c.cf.copy(), c.rows, tab.x, tab.v, tab.k0, math.inf,
                  -math.inf)
        if self.device is not None:
            rt = self.rt
            self.bridge = BridgePort(self.device, rt.bridge_host, rt.bridge_port, rt.rcvbuf_B, self.run_dir)
            self.ports.append(self.bridge.port)

    def _serve_ticks(self, until_s: float) -> int:
        c, tab = self.core, self.table
        assert tab is not None
        while True:
            r = int(serve(*self.kern.serve_args(), c.ci, c.cf, c.rows, tab.x, tab.v, tab.k0, self.duration_s,
                          until_s))
            if r != rk.R_PLAN:
                return r
            tab.fill(c.ticks, c.ticks + tab.ahead)  # behind the flushes' filling: a host that fell behind

    def tick(self) -> None:
        """A device's tick, in Python: the bridge drained into the source first, the force sent after."""
        t = self.core.next_deadline_s()
        b = self.bridge
        if b is not None:
            b.drain(self.clock.of_ns, t)
        super().tick()
        if b is not None:
            f_max = self.core.c.f_max_N  # the core clamps to exactly this: flag bit 0 says so
            b.reply(t, self.core.fm_N, self.clock.now_s(), core_clamped=abs(self.core.fm_N) >= f_max)

    def core_rows_steps(self, rows: np.ndarray) -> Iterator[None]:
        """The core's rows since the last call: the trace, and operator.csv (the intention each
        tick had and what drove it). The dashboard's running indices are the orchestrator's, read
        from the trace (testbed/running.py): none of that work is done here, on the hot thread."""
        yield from super().core_rows_steps(rows)
        yield
        n = len(rows)
        logged = self.tap.codes  # a device's, one per tick (its intention asked once a tick)
        codes = np.full(n, float(self._driver_code)) if logged is None else np.array(logged[:n], float)
        if logged is not None:
            del logged[:n]
        self.operator_rec.append_rows(np.column_stack((rows[:, _T], rows[:, _XM], rows[:, _VM], rows[:, R_XINT],
                                                       rows[:, R_VINT], rows[:, _FM], codes)))

    def flush_steps(self) -> Iterator[None]:
        yield from super().flush_steps()
        yield
        self.operator_rec.flush()
        if self.table is not None:
            yield from self.table.fill_steps(self.core.ticks)
        if self.bridge is not None:
            yield
            self.bridge.flush()

    def finish(self) -> dict[str, Any]:
        out = super().finish()
        self.operator_rec.close()
        if self.bridge is not None:
            self.bridge.close()
            out["bridge"] = self.bridge.source.stats()
        return out

    def message(self, seq: int, t_s: float, *pay: float) -> SlaveState:
        return SlaveState(seq, t_s, *pay)

    def deliver(self, msg: SlaveState, now_s: float) -> bool:
        return self.core.on_slave_state(msg, now_s)

    def status(self) -> dict[str, Any]:
        c = self.core
        extra = {} if self.device is None else {"bridge": {"driver": self.device.driver,
                                                            "accepted": self.device.counters.get("accepted", 0)}}
        return {"sent": self.counters.get("sent", 0), "received": self.counters.get("received", 0),
                "xm_m": c.xm_m, "fm_N": c.fm_N, "xs_rx_m": c.xs_rx_m, "fs_rx_N": c.fs_rx_N, **extra}
