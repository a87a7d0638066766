"""Scenarios: YAML files in ``scenarios/``, each extending another and overriding only what differs.

    extends: defaults        # implicit for every file but defaults.yaml itself
    name: S3
    channel: {radio: {n: 2.3, pt_mW: 60, d_m: 120}}

Loading = read the chain of files, deep-merge them, apply ``--set key.path=value`` overrides (values
parsed as YAML, so ``--set channel.loss=0.2`` is a number), then build the frozen ``Scenario``,
which checks every key and value (common.schema). Any mistake is a one-line ConfigError.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from common.control import ControlParams
from common.errors import ConfigError, InputFileError
from common.paths import SCENARIO_DIR
from common.records import read_json_object, read_user_text
from common.rt.params import RealtimeParams
from common.schema import build, spec, to_plain
from common.traffic import IPV4_HEADER_B, UDP_HEADER_B, TrafficParams
from master.device import MasterParams
from master.operator import OperatorParams, Spring
from master.recording import check_operator_drive
from netem.config import ChannelConfig, RadioParams
from netem.mac_params import MacParams
from netem.schedule import model_reads, reads_list
from slave.params import PlantParams
from testbed.indices import IndexParams

_SafeLoader: type = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's when built with it: ~5x faster


class _Loader(_SafeLoader):
    """A safe loader that reads ``17.2e6`` as a number: YAML 1.2 floats (PyYAML is YAML 1.1)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                 |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                 |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                 |[-+]?\.(?:inf|Inf|INF)
                 |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def parse_yaml(text: str):
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


@dataclass(frozen=True)
class Scenario:
    name: str = ""
    description: str = ""
    duration_s: float = field(default=20.0, metadata=spec(gt=0, doc="trial length"))
    seed: int = field(default=1, metadata=spec(ge=0))
    expected_region: str | None = field(default=None, metadata=spec(doc="Table VI label, for validation"))
    traffic: TrafficParams = field(default_factory=TrafficParams)
    plant: PlantParams = field(default_factory=PlantParams)
    control: ControlParams = field(default_factory=ControlParams)
    master: MasterParams = field(default_factory=MasterParams)
    operator: OperatorParams = field(default_factory=OperatorParams)
    channel: ChannelConfig = field(default_factory=ChannelConfig)
    indices: IndexParams = field(default_factory=IndexParams)
    realtime: RealtimeParams = field(default_factory=RealtimeParams)
    source_file: str = ""

    def __post_init__(self) -> None:
        # One packet size: the MAC carries the IP packet of traffic.payload_B (common/traffic.py).
        mac, size = self.channel.mac, self.traffic.ip_packet_B
        if mac.packet_B != size:
            object.__setattr__(self, "channel", replace(self.channel, mac=replace(mac, packet_B=size)))

    @property
    def spring(self) -> Spring:
        return Spring(self.plant.contact_m, self.plant.ks_N_per_m)

    def check(self, path: str) -> None:
        if self.expected_region not in (None, "acceptable", "marginal", "unacceptable"):
            raise ConfigError("expected_region", self.expected_region, "expected acceptable, marginal or unacceptable")
        if self.channel.model == "trace":  # a recorded link that cannot carry this trial: said now
            from netem.models.trace import check_trace

            tr = self.traffic
            check_trace(self.channel.trace, tr.rate_hz, self.duration_s, tr.sending)


def check_drive(scn: Scenario) -> None:
    """The rules that span the operator, master and realtime blocks; call before any trial."""
    check_operator_drive(scn.operator, scn.master.hand, scn.realtime)


def scenario_names() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def find_scenario(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml", ".json") or p.exists():
        if not p.is_file():
            raise InputFileError(f"{name}: no such scenario file")
        return p
    for cand in SCENARIO_DIR.glob("*.yaml"):
        if cand.stem.lower() == name.lower():
            return cand
    raise InputFileError(f"{name}: no such scenario (known: {', '.join(scenario_names())})")


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = parse_yaml(read_user_text(path))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise InputFileError(f"{path}:{where} not valid YAML ({getattr(e, 'problem', e)})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise InputFileError(f"{path}: a scenario must be a mapping of settings, not {type(data).__name__}")
    return data


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _resolve(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    if path.resolve() in seen:
        raise InputFileError(f"{path}: 'extends' loops back on itself")
    data = _read_yaml(path)
    parent = data.pop("extends", None if path.stem == "defaults" and path.parent == SCENARIO_DIR else "defaults")
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ConfigError("extends", parent, "expected a scenario name")
    return _merge(_resolve(find_scenario(parent), (*seen, path.resolve())), data)


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply one ``key.path=value`` (value parsed as YAML) in place."""
    key, sep, raw = assignment.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError("--set", assignment, "expected key.path=value")
    try:
        value = parse_yaml(raw) if raw.strip() else None
    except yaml.YAMLError:
        value = raw
    node = data
    parts = key.split(".")
    for i, part in enumerate(parts[:-1]):
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise ConfigError(".".join(parts[: i + 1]), nxt, f"is a value, so {key} cannot be set")
        node = nxt
    old = node.get(parts[-1])
    # A mapping merges into the block it names, as a file's block does: --set 'channel.radio={n: 3}'
    # changes n and keeps the rest of the radio, not a radio of defaults. An empty one, {}, empties
    # the block (--set channel.schedule={} clears every schedule the scenario had).
    if isinstance(value, dict) and value and isinstance(old, dict):
        value = _merge(old, value)
    node[parts[-1]] = value


def load_scenario(name: str, overrides: list[str] | tuple[str, ...] = (), seed: int | None = None,
                  duration_s: float | None = None, radio_reader: str | None = None) -> Scenario:
    """A scenario by name or file, with ``--set`` overrides; ``seed`` and ``duration_s`` (numbers,
    from the command line) win over both. ``radio_reader``: the channel model whose reading of
    ``channel.radio`` decides whether a radio override counts, when it is not the scenario's own
    (``teleop thresholds --loss-model phy`` puts its loss on the radio of a bernoulli scenario)."""
    path = find_scenario(name)
    if path.suffix == ".json":  # a resolved scenario (a run's scenario.json): nothing to extend
        return scenario_from_plain(read_json_object(path, "a mapping of settings (a scenario)"))
    data = _resolve(path)
    # A file is named by its own ``name``, or else by itself: never by the scenario it extends.
    data["name"] = _read_yaml(path).get("name", path.stem)
    for a in overrides:
        apply_override(data, a)
    if seed is not None:
        data["seed"] = seed
    if duration_s is not None:
        data["duration_s"] = duration_s
    data["source_file"] = str(path)
    _take_mac_size(data, resolved=False)
    scn = build(Scenario, data)
    _check_radio_overrides(radio_reader or scn.channel.model, overrides)
    return scn


# What `load_radio` lets the command line change: the blocks Eq. 5 and the 802.11 retries read
# (a trailing "." stands for the whole block, as in netem.schedule.MODEL_SETTINGS).
RADIO_READS = ("channel.radio.", "channel.mac.")


def load_radio(name: str, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """A scenario read for its radio and MAC only (teleop advise, charts, fit: they compute Eq. 5
    and the retries from those blocks themselves, whatever the scenario's channel model). ``--set``
    may change only those blocks, each setting checked as a setting of its block: the scenario's
    model does not judge them (``advise paper --n 2.7`` on the bernoulli preset), and a setting
    outside them is refused, as nothing the command computes would read it."""
    scn = load_scenario(name)
    blocks = {"channel": {"radio": to_plain(scn.channel.radio), "mac": to_plain(scn.channel.mac)}}
    del blocks["channel"]["mac"]["packet_B"]  # derived from traffic.payload_B (Scenario.__post_init__)
    check_overrides_read(overrides, RADIO_READS)
    for a in overrides:
        apply_override(blocks, a)
    radio = build(RadioParams, blocks["channel"]["radio"], "channel.radio")
    mac = build(MacParams, blocks["channel"]["mac"], "channel.mac")
    return replace(scn, channel=replace(scn.channel, radio=radio, mac=mac))


def check_overrides_read(overrides: list[str] | tuple[str, ...], reads: tuple[str, ...]) -> None:
    """Refuse a ``--set`` of a command that reads only part of a scenario (``reads``: key paths, a
    trailing "." for a whole block) outside that part: nothing would read it, and a setting nothing
    reads is a wrong experiment that looks right. The MAC's packet size is refused as everywhere."""
    for a in overrides:
        key, _, raw = a.partition("=")
        for path, value in _leaf_keys(key.strip(), raw):
            if path == MAC_SIZE_KEY:
                raise ConfigError(path, value, "not a setting: the MAC carries traffic.payload_B + the UDP/IP header")
            if not any(path == r or (r.endswith(".") and path.startswith(r)) for r in reads):
                shown = ", ".join(r + "*" if r.endswith(".") else r for r in reads)
                raise ConfigError(path, value, f"not read by this command: it reads only {shown} of the scenario")


def scenario_from_plain(data: dict[str, Any]) -> Scenario:
    """The inverse of ``common.schema.to_plain``: what the orchestrator hands each child."""
    _take_mac_size(data, resolved=True)
    return build(Scenario, data)


MAC_SIZE_KEY = "channel.mac.packet_B"


def _check_radio_overrides(model: str, overrides: list[str] | tuple[str, ...]) -> None:
    """A radio setting given on the command line (``--set``, ``sweep --param``) must be read by the
    model. From a file it is the scenario's geometry on record and stays (netem.config.check_reads)."""
    if model_reads(model, "radio.d_m"):
        return
    for a in overrides:
        key, _, raw = a.partition("=")
        for path, value in _leaf_keys(key.strip(), raw):
            if path.startswith("channel.radio."):
                raise ConfigError(path, value, f"model {model} does not read this setting "
                                  f"(it reads: {reads_list(model)}); pick a model that reads it")


def _leaf_keys(key: str, raw: str) -> list[tuple[str, Any]]:
    """The key paths one ``key=value`` assignment sets (a mapping value sets each of its leaves)."""
    try:
        value = parse_yaml(raw) if raw.strip() else None
    except yaml.YAMLError:
        value = raw
    if isinstance(value, dict) and value:
        return [kv for k, v in value.items() for kv in _leaf_keys(f"{key}.{k}", _dump(v))]
    return [(key, value)]


def _dump(v: Any) -> str:
    return yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()


def _take_mac_size(data: dict[str, Any], resolved: bool) -> None:
    """``channel.mac.packet_B`` is not a setting: the scenario derives it from traffic.payload_B.

    In a user's file or ``--set`` it is refused; a resolved scenario (to_plain's output, which
    lists it) may carry it only with the value it derives to, and it is dropped before the build."""
    channel, traffic = data.get("channel"), data.get("traffic")
    mac = channel.get("mac") if isinstance(channel, dict) else None
    if not isinstance(mac, dict) or "packet_B" not in mac:
        return
    value = mac["packet_B"]
    payload = (traffic if isinstance(traffic, dict) else {}).get("payload_B", TrafficParams.payload_B)
    derived = payload + UDP_HEADER_B + IPV4_HEADER_B if isinstance(payload, int) else None
    if not resolved or value != derived:
        raise ConfigError(MAC_SIZE_KEY, value, "not a setting: set traffic.payload_B (the UDP payload); "
                          f"the MAC carries it + {UDP_HEADER_B + IPV4_HEADER_B} B of UDP/IP header")
    del mac["packet_B"]


