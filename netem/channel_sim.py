"""Run a channel model alone, with the scenario's traffic, in virtual time (``teleop channel``).

The offers are the twin's, instant for instant (common/traffic.py): the master's datagram at
``k * period``, the slave's at ``slave_t0 + k * period`` (the cores' own expressions, so the floats
are equal too), only for the directions ``traffic.directions`` says send, master first at equal
instants. The channel therefore decides every packet's fate as it does inside the twin (tested
packet by packet). The driver only uses the ``ChannelModel`` interface (offer / advance /
next_deadline_s), so it runs any registered model -- the event-driven ``dcf`` included.

Stop. The traffic covers ``[0, duration)``; the channel keeps running ``drain_s`` longer (default
`DRAIN_S`, what the real-time netem does after the traffic stops) and then stops. Whatever is still
queued or on the air then is reported as ``in_flight``, never delivered later. ``ns2_stop`` gives
NS2's semantics on top: no drain unless one is asked for, and ``loss`` counts the frames in
flight as lost (NS2's ``1 - received / sent``: its simulation ends at the end time and a queued
packet never arrives).

`medium_load` and `saturation_warning` say, before the run, whether the offered load fits the
802.11 medium at all (the paper's 0.2 ms interval does not); `summarise` turns a run into the
numbers ``teleop channel`` prints, with Eq. 5's analytic loss alongside where the model has a radio.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from common.histogram import sample_percentiles
from common.rng import stream
from common.traffic import DRAIN_S, TrafficParams, tick_times
from netem.config import ChannelConfig
from netem.fates import FateLog
from netem.link import ChannelModel, Delivery, Direction, Frame
from netem.models import REGISTRY

RADIO_MODELS = ("phy", "retry", "dcf")  # models whose loss comes from Eqs. 4-5
MAC_MODELS = ("retry", "dcf")  # models that spend airtime (and can saturate)
_LABEL = {"m2s": Direction.M2S, "s2m": Direction.S2M}


@dataclass
class ChannelRun:
    name: str  # the scenario's, for the report
    channel: ChannelConfig
    model: ChannelModel
    seed: int
    duration_s: float
    traffic: TrafficParams
    t_offer_s: dict[Direction, np.ndarray]  # each sending direction's offer instants
    drain_s: float
    ns2_stop: bool
    load_s: float  # building the model (imports, numba's cache) before the first offer
    run_s: float  # the offers and the drain
    deliveries: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def rate_hz(self) -> float:
        return self.traffic.rate_hz

    @property
    def payload_B(self) -> int:
        return self.traffic.payload_B

    @property
    def wall_s(self) -> float:
        return self.load_s + self.run_s

    @property
    def fates(self) -> FateLog | None:
        return getattr(self.model, "fates", None)

    @property
    def packets(self) -> int:
        return sum(len(t) for t in self.t_offer_s.values())


#: Models that couple the two directions through one medium need offers in time order across both;
#: wall-clock arrival interleaves the directions differently from intended time, so the real-time
#: netem offers these at read time (their fates agree with the twin only statistically), and their
#: fates are not known at offer, so they send no fate notices and receivers do not wait on them.
READ_TIME_MODELS = ("dcf",)


def causal(cfg: ChannelConfig) -> bool:
    """Whether the real-time netem offers frames at their intended instants (and can send notices)."""
    return cfg.model not in READ_TIME_MODELS


def releases_on_arrival(cfg: ChannelConfig) -> bool:
    """Whether every frame the channel delivers leaves the moment it arrives (no delay, no jitter,
    no MAC airtime). Such a netem wakes once per packet; any other wakes twice (arrival, release),
    which decides whether the testbed fits on one vCPU (teleop/cmd_run.py placement)."""
    if cfg.model in MAC_MODELS or cfg.delay_s > 0 or cfg.jitter_s > 0:
        return False
    return cfg.schedule.get("delay_s") is None and cfg.schedule.get("jitter_s") is None


def build_model(cfg: ChannelConfig, seed: int, rate_hz: float) -> ChannelModel:
    rngs = {Direction.M2S: stream(seed, "channel_m2s"), Direction.S2M: stream(seed, "channel_s2m")}
    return REGISTRY[cfg.model](cfg, rngs, rate_hz)


def offer_times(traffic: TrafficParams, duration_s: float) -> dict[Direction, np.ndarray]:
    """The instants each sending direction offers a datagram at in ``[0, duration_s)``."""
    return {_LABEL[d]: tick_times(traffic.t0_s(d), traffic.period_s, duration_s) for d in traffic.sending}


ADVANCE_EVERY = 64  # offers between two advances of the command's channel (see run_channel)


def run_channel(
    channel: ChannelConfig,
    traffic: TrafficParams,
    seed: int,
    duration_s: float,
    rate_hz: float | None = None,
    name: str = "",
    drain_s: float | None = None,
    ns2_stop: bool = False,
    advance_every: int = ADVANCE_EVERY,
) -> ChannelRun:
    """Offer the traffic of ``duration_s`` to the channel, then run it ``drain_s`` longer (default
    `DRAIN_S`; 0 with ``ns2_stop``) and stop. ``rate_hz`` overrides ``traffic.rate_hz``.

    The channel is advanced before every ``advance_every``-th offer, not before each: every model
    is a discrete-event simulation of timestamped offers, so a frame's fate does not depend on
    when ``advance`` is called, only on the offers and the instants (tests/test_traffic.py
    checks the fates against the twin, which advances at every tick). Fewer calls is most of
    the command's run time saved (dcf, 20 000 packets: 0.107 -> 0.04 s).
    """
    if rate_hz is not None:
        traffic = replace(traffic, rate_hz=rate_hz)
    drain = (0.0 if ns2_stop else DRAIN_S) if drain_s is None else drain_s
    T = duration_s
    size = traffic.payload_B
    w0 = time.perf_counter()
    model = build_model(channel, seed, traffic.rate_hz)
    load = getattr(model, "load", None)
    if callable(load):
        load()  # e.g. dcf's numba kernel: its cache load is start-up, not the run
    w1 = time.perf_counter()
    times = offer_times(traffic, T)
    # One merged, time-ordered list; at equal instants the master's first, as in the twin.
    ts = np.concatenate([times[d] for d in times]) if times else np.zeros(0)
    ds = np.concatenate([np.full(len(times[d]), int(d)) for d in times]) if times else np.zeros(0, int)
    ks = np.concatenate([np.arange(len(times[d])) for d in times]) if times else np.zeros(0, int)
    order = np.lexsort((ds, ts))
    offer, advance, deadline = model.offer, model.advance, model.next_deadline_s
    dirs = (Direction.M2S, Direction.S2M)
    delivered = 0
    for i, (t, d, k) in enumerate(zip(ts[order].tolist(), ds[order].tolist(), ks[order].tolist(), strict=True)):
        if i % advance_every == 0 and (dl := deadline()) is not None and dl <= t:
            delivered += len(advance(t))
        offer(Frame(dirs[d], k, t, size), t)
    t_stop = T + drain
    while (dl := deadline()) is not None and dl <= t_stop:
        out: list[Delivery] = advance(dl)
        delivered += len(out)
    delivered += len(advance(t_stop))  # MAC events up to the stop (a retry drop delivers nothing)
    w2 = time.perf_counter()
    return ChannelRun(name, channel, model, seed, T, traffic, times, drain, ns2_stop, w1 - w0, w2 - w1,
                      delivered)


def _background(model: Any, elapsed_s: float) -> dict[str, Any]:
    """``dcf``'s background station groups, when the channel has any (per group, counted in the kernel)."""
    bg = getattr(model, "background_stats", None)
    if not callable(bg) or not model.cfg.stations:
        return {}
    return {"background": bg(elapsed_s)}


def _dcf_kernel_kind() -> str:
    """"aot" or "jit": which build of the dcf kernel ran (common/aot.py)."""
    from netem.models.dcf_core import KERNELS

    return KERNELS.kind


def medium_load(cfg: ChannelConfig, rate_hz: float, directions: int = 2) -> dict[str, float]:
    """How much of the 802.11 medium the traffic needs (1.0 = all of it).

    ``per_station`` is one direction's share (what ``retry`` sees: each direction has a medium
    of its own there); ``shared`` is every sending direction (``directions`` of them) on one
    half-duplex medium (what ``dcf`` and real Wi-Fi see), ignoring collisions. Service times
    include the retries the radio's mean per-frame loss implies
    (`netem.models.retry.mean_service_s`), at the start of any radio schedule.
    """
    from netem.models.phy import RadioTimeline
    from netem.models.retry import exchange_s, mean_service_s

    mac = cfg.mac
    radio = RadioTimeline(cfg.radio, cfg.schedule)
    p = float(radio.frame_loss(0.0))
    d_m = radio.at(0.0).d_m
    service = mean_service_s(mac, d_m, p)
    # dcf's background stations: their first-attempt exchanges (a saturated one takes all it gets)
    background = sum(g.count * g.rate_hz * exchange_s(replace(mac, packet_B=g.packet_B), d_m / 2)
                     for g in cfg.stations if g.traffic != "saturated")
    return {
        "exchange_us": exchange_s(mac, d_m) * 1e6,
        "service_us": service * 1e6,
        "capacity_pps": 1.0 / service,
        "offered_pps_per_direction": rate_hz,
        "per_station": rate_hz * service,
        "shared": directions * rate_hz * service,
        "background": background,
        "background_saturated": sum(g.count for g in cfg.stations if g.traffic == "saturated"),
    }


def saturation_warning(cfg: ChannelConfig, rate_hz: float, directions: int = 2) -> str | None:
    """A one-paragraph warning when the offered load exceeds what the medium carries, else None."""
    load = medium_load(cfg, rate_hz, directions)
    period_ms = 1e3 / rate_hz
    both = "for both directions" if directions == 2 else "for the one direction"
    head = (
        f"{rate_hz:g} packets/s {'each way' if directions == 2 else 'one way'} ({period_ms:.3g} ms interval) "
        f"needs {load['per_station'] * 100:.0f} % of the medium per direction and "
        f"{load['shared'] * 100:.0f} % {both} on one shared medium "
        f"(one exchange ~{load['service_us']:.0f} us, "
        f"capacity ~{load['capacity_pps']:.0f} packets/s)"
    )
    model = cfg.model
    if model == "retry" and load["per_station"] >= 1:
        return (
            f"{head}: saturated -- the {cfg.mac.queue_limit}-packet queue fills and tail-drops "
            f"(losses show as 'queue', delays grow by ~{cfg.mac.queue_limit - 1} exchanges)"
        )
    if model == "retry" and load["shared"] >= 1:
        return (
            f"{head}: `retry` gives each direction a medium of its own and will not show it; "
            f"`dcf` (one shared medium) will saturate"
        )
    if model in MAC_MODELS and load["shared"] >= 1:
        return f"{head}: saturated -- expect queue drops and growing delay"
    bg, n_sat = load["background"], load["background_saturated"]
    if model == "dcf" and (n_sat or load["shared"] + bg >= 1):
        share = f"{n_sat} saturated stations" if n_sat else f"stations that need {bg * 100:.0f} % of it"
        return f"{head}, beside background {share}: saturated -- expect queue drops and growing delay"
    if model in RADIO_MODELS and load["shared"] >= 1:  # phy: the paper's radio, without its MAC
        return f"{head}: a real 802.11 link would saturate; model `{model}` spends no airtime and will not show it"
    return None


def analytic(cfg: ChannelConfig, t_offer_s: np.ndarray) -> dict[str, float]:
    """What the model should give on average, per direction, for comparison with the run."""
    out: dict[str, float] = {}
    if cfg.model in RADIO_MODELS:
        from netem.models.phy import RadioTimeline

        radio = RadioTimeline(cfg.radio, cfg.schedule)
        p = np.asarray(radio.frame_loss(t_offer_s if len(t_offer_s) else np.zeros(1)))
        out["eq5_frame_loss"] = float(p.mean())
        if cfg.model in MAC_MODELS:
            from netem.models.retry import app_loss

            out["eq5_after_retries"] = float(np.mean(app_loss(p, cfg.mac)))
    elif cfg.model == "burst":
        from netem.models.burst import mean_burst_length, stationary_loss

        out["ge_stationary_loss"] = stationary_loss(cfg.burst)
        out["ge_mean_burst"] = mean_burst_length(cfg.burst)
    elif cfg.model == "bernoulli":
        for d in Direction:
            own = cfg.loss_m2s if d is Direction.M2S else cfg.loss_s2m
            ramp = cfg.schedule.get(f"loss_{d.label}") or (cfg.schedule.get("loss") if own is None else None)
            static = cfg.loss if own is None else own
            mean = float(ramp.at_many(t_offer_s).mean()) if ramp is not None and len(t_offer_s) else static
            out[f"configured_loss_{d.label}"] = mean
    return out


def summarise(run: ChannelRun, warning: str | None = None) -> dict[str, Any]:
    """The numbers ``teleop channel`` prints, one row per sending direction; the JSON keys are
    documented in docs/channel.md."""
    cfg = run.channel
    model = run.model
    fates = run.fates
    arrays = fates.to_arrays() if fates is not None else None
    dirs: dict[str, Any] = {}
    for d, t_offer in run.t_offer_s.items():
        ana = analytic(cfg, t_offer)
        st = model.stats[d]
        lost = dict(sorted(st.lost.items()))
        in_flight = st.offered - st.delivered - st.lost_total
        not_delivered = st.lost_total + (in_flight if run.ns2_stop else 0)
        row: dict[str, Any] = {
            "offered": st.offered,
            "delivered": st.delivered,
            "lost": lost,
            "lost_total": st.lost_total,
            "in_flight": in_flight,
            "loss": not_delivered / st.offered if st.offered else 0.0,
            "delay_ms": sample_percentiles(st.delay_s, 1e3),
        }
        if arrays is not None and len(arrays["seq"]):
            mine = arrays["direction"] == int(d)
            att = arrays["attempts"][mine]
            att = att[att > 0]  # transmissions per packet that reached the channel
            row["attempts_mean"] = float(att.mean()) if att.size else None
            tm = arrays["t_mac_s"][mine]
            te = arrays["t_enqueue_s"][mine]
            ok = np.isfinite(tm)
            wait = np.maximum(tm[ok] - te[ok] - cfg.mac.ll_delay_s, 0.0)  # LL delay is not queueing
            row["queue_wait_ms"] = sample_percentiles(wait, 1e3) if ok.any() else None
        qp = getattr(model, "queue_peak", None)
        if callable(qp):
            row["queue_peak"] = qp(d)
        row["analytic"] = {
            k.replace(f"_{d.label}", ""): v
            for k, v in ana.items()
            if not k.startswith("configured_loss_") or k.endswith(d.label)
        }
        dirs[d.label] = row
    tr = run.traffic
    load = medium_load(cfg, tr.rate_hz, len(tr.sending))
    return {
        "scenario": run.name,
        "model": cfg.model,
        "seed": run.seed,
        "duration_s": run.duration_s,
        "rate_hz": tr.rate_hz,
        "payload_B": tr.payload_B,
        "traffic": {"directions": tr.directions, "slave_phase": tr.slave_phase, "payload_B": tr.payload_B,
                    "ip_packet_B": tr.ip_packet_B, "mac_packet_B": cfg.mac.packet_B},
        "stop": {"drain_s": run.drain_s, "t_stop_s": run.duration_s + run.drain_s, "ns2": run.ns2_stop},
        "warning": warning,
        "load": load,
        "directions": dirs,
        **_background(model, run.duration_s + run.drain_s),
        "load_s": run.load_s,
        "run_s": run.run_s,
        **({"kernel": _dcf_kernel_kind()} if cfg.model == "dcf" else {}),
        "wall_s": run.wall_s,
        "packets_per_wall_s": run.packets / run.run_s if run.run_s > 0 else None,
    }
