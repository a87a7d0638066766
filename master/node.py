"""The master process: the master core on a precise send schedule, slave data from the netem.

With ``operator.source: device`` it also binds the device-bridge port (realtime.bridge_host:
bridge_port): each tick drains it into the device source before the core ticks, and sends the
force commands after (master/device_source.py, docs/bridge.md). Every run records the operator's
trajectory in operator.csv (master/recording.py).
"""

from __future__ import annotations

from typing import Any

from common.bridge.device import BridgePort, DeviceSource
from common.control import ControlParams
from common.messages import MasterState, SlaveState
from common.rng import stream
from common.rt.node import NodeRun
from common.rt.periodic import PeriodicNode
from common.wire import MSG_SLAVE_STATE
from master.core import MASTER_TRACE_COLUMNS, MasterCore
from master.device import MasterParams
from master.operator import OperatorParams, Spring, make_source
from master.recording import OPERATOR_FILE, OperatorRecorder, TappedSource, check_operator_drive, driver_label


class MasterNode(PeriodicNode):
    role = "master"
    expect_type = MSG_SLAVE_STATE
    trace_columns = MASTER_TRACE_COLUMNS

    def __init__(self, run: NodeRun, control: ControlParams, master: MasterParams, operator: OperatorParams,
                 spring: Spring, normalise_to_s: float | None = None,
                 mmo_deadbands: tuple[float, float] = (1e-3, 50.0)) -> None:
        super().__init__(run)
        check_operator_drive(operator, master.hand, run.rt)
        source = make_source(operator, spring, stream(run.seed, "operator"), master=master)
        self.device = source if isinstance(source, DeviceSource) else None
        self.bridge: BridgePort | None = None
        self.tap = TappedSource(source, driver_label(operator))
        self.core = MasterCore(control, master, self.tap, run.traffic.period_s)
        self.normalise_to_s = normalise_to_s  # the running indices' scale (the indices block)
        self.peer_addr = (self.rt.host, self.rt.netem_master_port)
        self.own_port = self.rt.master_port
        self._running = [0.0, 0.0, 0.0, 0.0]  # ISE_x, IAE_x, ISE_F, IAE_F in SI, from the start
        # Running MMO_x, MMO_F (peaks, SI) with the reference's last (value, held direction of travel):
        # testbed/indices.py `overshoot`, one sample at a time, with the indices block's deadbands.
        self._mmo = [0.0, 0.0]
        self._mmo_ref: list[tuple[float, float] | None] = [None, None]
        self._mmo_band = mmo_deadbands

    async def setup(self) -> None:
        await super().setup()
        self.operator_rec = OperatorRecorder(self.run_dir / OPERATOR_FILE)
        if self.device is not None:
            rt = self.rt
            self.bridge = BridgePort(self.device, rt.bridge_host, rt.bridge_port, rt.rcvbuf_B, self.run_dir)
            self.ports.append(self.bridge.port)

    def tick(self) -> None:
        t = self.core.next_deadline_s()
        b = self.bridge
        if b is not None:
            b.drain(self.clock.of_ns, t)
        super().tick()
        if b is not None:
            f_max = self.core.c.f_max_N  # the core clamps to exactly this: flag bit 0 says so
            b.reply(t, self.core.fm_N, self.clock.now_s(), core_clamped=abs(self.core.fm_N) >= f_max)
        tap = self.tap
        self.operator_rec.append((t, self.core.xm_m, self.core.vm_m_per_s, tap.x, tap.v, self.core.fm_N, tap.driver))
        # Running ISE/IAE as the master sees them (against the slave data it holds), for the
        # dashboard only; the run's real indices come from the traces afterwards.
        c = self.core
        if c.xs_rx_m is not None:
            dt = c.period_s
            ex = c.xm_m - c.xs_rx_m
            ef = c.fm_N / c.c.H - c.fs_rx_N
            r = self._running
            r[0] += ex * ex * dt
            r[1] += abs(ex) * dt
            r[2] += ef * ef * dt
            r[3] += abs(ef) * dt
            self._overshoot(0, c.xm_m, c.xs_rx_m, dt)
            self._overshoot(1, c.fs_rx_N, c.fm_N / c.c.H, dt)

    def _overshoot(self, i: int, ref: float, act: float, dt: float) -> None:
        """How far the actual passes the reference in the reference's direction of travel (held
        while the reference moves slower than the deadband): the running peak of it."""
        prev = self._mmo_ref[i]
        direction = 0.0
        if prev is not None:
            rate = (ref - prev[0]) / dt
            direction = (1.0 if rate > 0 else -1.0) if abs(rate) > self._mmo_band[i] else prev[1]
        self._mmo_ref[i] = (ref, direction)
        ov = -direction * (ref - act)
        if ov > self._mmo[i]:
            self._mmo[i] = ov

    def flush(self) -> None:
        super().flush()
        self.operator_rec.flush()
        if self.bridge is not None:
            self.bridge.flush()

    def finish(self) -> dict[str, Any]:
        out = super().finish()
        self.operator_rec.close()
        if self.bridge is not None:
            self.bridge.close()
            out["bridge"] = self.bridge.source.stats()
        return out

    def payload(self, msg: MasterState) -> tuple[float, float]:
        return msg.xm_m, msg.vm_m_per_s

    def message(self, seq: int, t_s: float, a: float, b: float) -> SlaveState:
        return SlaveState(seq, t_s, a, b)

    def deliver(self, msg: SlaveState, now_s: float) -> bool:
        return self.core.on_slave_state(msg, now_s)

    def status(self) -> dict[str, Any]:
        c = self.core
        t = max(self.clock.now_s(), 1e-9)
        norm = self.normalise_to_s
        k = 1.0 if norm is None else norm / t
        ise_x, iae_x, ise_F, iae_F = self._running
        extra = {} if self.device is None else {"bridge": {"driver": self.device.driver,
                                                            "accepted": self.device.counters.get("accepted", 0)}}
        return {"sent": self.counters.get("sent", 0), "received": self.counters.get("received", 0),
                "xm_m": c.xm_m, "fm_N": c.fm_N, "xs_rx_m": c.xs_rx_m, "fs_rx_N": c.fs_rx_N, **extra,
                "running": {"ise_x": ise_x * 1e6 * k, "iae_x": iae_x * 1e3 * k, "mmo_x": self._mmo[0] * 1e3,
                            "ise_F": ise_F * k, "iae_F": iae_F * k, "mmo_F": self._mmo[1]}}

