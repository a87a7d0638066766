"""The six performance indices of Section IV-A (Table III) over recorded signals: a pure library.

Theory of operation (the full definitions, with a worked example, are in docs/indices.md):

* Errors. Position e_x = x_m - x_s (reference x_m, actual x_s). Force e_F = F_m/H - F_s: the
  master should reproduce the slave's force scaled by 1/H, so the reference is F_s and the actual
  is F_m/H.
* Integrals (ISE, IAE) use the trapezoidal rule on the recorded, possibly non-uniform, stamps.
  The trapezoid integrates the piecewise-linear interpolant of the sampled integrand (e^2 or |e|);
  a window boundary that falls between two samples cuts that interpolant, so a window is exact to
  the same rule wherever it starts.
* The trial window runs from ``t_s[0] + start_s`` to the last sample. With ``normalise_to_s`` set
  (default 10 s) each integral is scaled by normalise_to_s / window length: "per 10 s of trial".
* MMO is the largest amount by which the actual passes the reference in the reference's current
  direction of travel (see `overshoot`). It is a peak, so it is never normalised.
* Everything inside is SI; the reported numbers are in Table III's units: mm for position
  (ISE_x in mm^2*s, IAE_x in mm*s, MMO_x in mm), N for force.

`compute_indices` cuts arrays and calls ``np.trapezoid``; `sliding_indices` and `running_indices`
(the indices evaluated during the trial, cumulative from its start: the paper's Fig. 8 procedure)
use cumulative trapezoid sums instead: independent implementations of one definition, which the
tests hold to each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.errors import ConfigError, InputFileError
from common.schema import spec
from common.traffic import SIMULTANEOUS_S, TrafficParams

INDEX_NAMES = ("ise_x", "iae_x", "mmo_x", "ise_F", "iae_F", "mmo_F")
#: the units each index is reported in (Table III's, with the "*s" kept: below)
INDEX_UNITS = {"ise_x": "mm²·s", "iae_x": "mm·s", "mmo_x": "mm", "ise_F": "N²·s", "iae_F": "N·s", "mmo_F": "N"}

# Report position indices in mm: ISE scales with the square of the unit, IAE and MMO linearly.
_REPORT_SCALE = {"ise_x": 1e6, "iae_x": 1e3, "mmo_x": 1e3, "ise_F": 1.0, "iae_F": 1.0, "mmo_F": 1.0}

# Index name -> Thresholds field, in INDEX_NAMES order.
_THRESHOLD_FIELD = {
    "ise_x": "ise_x_mm2s",
    "iae_x": "iae_x_mms",
    "mmo_x": "mmo_x_mm",
    "ise_F": "ise_F_N2s",
    "iae_F": "iae_F_Ns",
    "mmo_F": "mmo_F_N",
}

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Thresholds:
    """Table III, (lower, upper) per index, in report units (Table III prints them without *s)."""

    ise_x_mm2s: tuple[float, float] = field(
        default=(60.0, 80.0), metadata=spec(ge=0, doc="ISE_x thresholds, mm^2*s per window")
    )
    ise_F_N2s: tuple[float, float] = field(
        default=(16000.0, 26000.0), metadata=spec(ge=0, doc="ISE_F thresholds, N^2*s per window")
    )
    iae_x_mms: tuple[float, float] = field(
        default=(8.0, 10.0), metadata=spec(ge=0, doc="IAE_x thresholds, mm*s per window")
    )
    iae_F_Ns: tuple[float, float] = field(
        default=(140.0, 180.0), metadata=spec(ge=0, doc="IAE_F thresholds, N*s per window")
    )
    mmo_x_mm: tuple[float, float] = field(
        default=(1.0, 4.0), metadata=spec(ge=0, doc="MMO_x thresholds, mm")
    )
    mmo_F_N: tuple[float, float] = field(
        default=(10.0, 100.0), metadata=spec(ge=0, doc="MMO_F thresholds, N")
    )
    # Beside Table III: the energy the communication two-port produced (testbed/energy.py), per
    # window as the integrals are; null (the default) leaves the regions the paper's six indices'.
    produced_J: tuple[float, float] | None = field(
        default=None, metadata=spec(ge=0, doc="energy the channel produced per window, J; null: not judged")
    )

    def check(self, path: str) -> None:
        for f in fields(self):
            if getattr(self, f.name) is None:
                continue
            lower, upper = getattr(self, f.name)
            if lower > upper:
                key = f"{path}.{f.name}" if path else f.name
                raise ConfigError(key, [lower, upper], "lower threshold must be <= upper")

    def for_index(self, name: str) -> tuple[float, float]:
        """(lower, upper) for one of INDEX_NAMES."""
        return getattr(self, _THRESHOLD_FIELD[name])

    def as_dict(self) -> dict[str, tuple[float, float]]:
        return {name: self.for_index(name) for name in INDEX_NAMES}


@dataclass(frozen=True)
class IndexParams:
    """How the indices are computed; the defaults are the lead's decisions (docs/indices.md)."""

    start_s: float = field(
        default=0.0, metadata=spec(ge=0, doc="skip this long after the first sample (transient)")
    )
    normalise_to_s: float | None = field(
        default=10.0,
        metadata=spec(gt=0, doc="scale integrals to this window length; null = raw integral"),
    )
    mmo_deadband_x_m_per_s: float = field(
        default=1e-3, metadata=spec(ge=0, doc="|dx_m/dt| below this holds the direction")
    )
    mmo_deadband_F_N_per_s: float = field(
        default=50.0, metadata=spec(ge=0, doc="|dF_s/dt| below this holds the direction")
    )
    thresholds: Thresholds = field(default_factory=Thresholds)


@dataclass(frozen=True)
class Indices:
    """The six indices in report units (mm-based for position, N-based for force)."""

    ise_x: float
    iae_x: float
    mmo_x: float
    ise_F: float
    iae_F: float
    mmo_F: float

    def as_dict(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in INDEX_NAMES}

    def binding(self, thresholds: Thresholds) -> dict[str, list[str]]:
        """Which indices exceed (strictly) their lower and their upper threshold."""
        values = self.as_dict()
        return {
            "lower": [n for n in INDEX_NAMES if values[n] > thresholds.for_index(n)[0]],
            "upper": [n for n in INDEX_NAMES if values[n] > thresholds.for_index(n)[1]],
        }

    def region(self, thresholds: Thresholds) -> str:
        return region_of(self.binding(thresholds))


def region_of(binding: dict[str, list[str]]) -> str:
    """acceptable (nothing over its lower threshold), marginal (nothing over its upper), else
    unacceptable."""
    if binding["upper"]:
        return "unacceptable"
    return "marginal" if binding["lower"] else "acceptable"


MIN_TICKS = 2  # of each core: the indices interpolate the slave's samples onto the master's


def check_trial_length(traffic: TrafficParams, duration_s: float) -> None:
    """Refuse, in one line, a trial too short for its indices: fewer than MIN_TICKS ticks of the
    slave (the later of the two cores to tick)."""
    shortest = traffic.slave_t0_s + (MIN_TICKS - 1) * traffic.period_s + SIMULTANEOUS_S
    if duration_s <= shortest:
        raise ConfigError("duration_s", duration_s, f"too short for a trial: the indices need {MIN_TICKS} ticks of "
                          f"each core, more than {shortest:.4g} s at {traffic.rate_hz:g} Hz")


def short_trial_warning(duration_s: float, params: IndexParams) -> str | None:
    """A trial shorter than the window the indices are normalised to says little: its region must
    not read like a real one (Table III's thresholds are per 10 s of trial)."""
    window = params.normalise_to_s
    if window is None or duration_s - params.start_s >= window - 1e-9:
        return None
    return (f"a {duration_s:g} s trial is shorter than the {window:g} s window Table III's thresholds are "
            f"for: its indices and region do not judge the channel")


def classify(indices: Indices, thresholds: Thresholds) -> str:
    return indices.region(thresholds)


def overshoot(t_s: ArrayLike, ref: ArrayLike, act: ArrayLike, deadband_per_s: float) -> Array:
    """Per-sample amount by which ``act`` passes ``ref`` in the reference's direction of travel.

    overshoot_i = max(0, -dir_i * (ref_i - act_i)). dir_i is the sign of the backward difference
    (ref_i - ref_{i-1}) / (t_i - t_{i-1}) where its magnitude exceeds the deadband, held at its
    last such value otherwise, and 0 until the reference first moves. A backward difference is
    causal: the step's own sample already knows which way the reference went.
    """
    t_s, ref, act = (np.asarray(a, dtype=np.float64) for a in (t_s, ref, act))
    return np.maximum(0.0, -travel_direction(t_s, ref, deadband_per_s) * (ref - act)) + 0.0  # no -0.0


def travel_direction(t_s: Array, ref: Array, deadband_per_s: float,
                     before: tuple[float, float, float] | None = None) -> Array:
    """dir_i of `overshoot`. ``before``: the (t, ref, direction) of the sample just before this
    record, when it continues one (as `IndexAccumulator`'s pieces do): its first rate and held
    direction."""
    if before is None:
        rate = np.zeros_like(ref)
        rate[1:] = np.diff(ref) / np.diff(t_s)
        return _held_direction(rate, deadband_per_s, 0.0)  # index 0 never moves: 0 until the first move
    rate = np.diff(np.concatenate(([before[1]], ref))) / np.diff(np.concatenate(([before[0]], t_s)))
    return _held_direction(rate, deadband_per_s, before[2])


def _held_direction(rate: Array, deadband_per_s: float, seed: float) -> Array:
    """The sign of each rate where it passes the deadband, else the last such sign (``seed``
    before the first)."""
    moving = np.abs(rate) > deadband_per_s
    # Forward-fill the sign from the last moving sample (position 0 of the padded array: the seed);
    # only a moving sample's sign is ever picked, so the others' need no masking.
    last = np.arange(1, rate.size + 1)
    np.multiply(last, moving, out=last)
    np.maximum.accumulate(last, out=last)
    signs = np.empty(rate.size + 1)
    signs[0] = seed
    np.sign(rate, out=signs[1:])
    return signs[last]


def compute_indices(
    t_s: ArrayLike,
    xm_m: ArrayLike,
    xs_m: ArrayLike,
    fm_N: ArrayLike,
    fs_N: ArrayLike,
    H: float,
    params: IndexParams,
) -> Indices:
    """The six indices over the trial window [t_s[0] + start_s, t_s[-1]] (arrays in SI)."""
    t, signals = _prepare(t_s, xm_m, xs_m, fm_N, fs_N, H, params)
    a = t[0] + params.start_s
    if a >= t[-1]:
        raise InputFileError(
            f"indices: start_s = {params.start_s:g} s leaves no window in a record of "
            f"{t[-1] - t[0]:g} s"
        )
    scale = 1.0 if params.normalise_to_s is None else params.normalise_to_s / (t[-1] - a)
    first = int(np.searchsorted(t, a, side="right"))  # first sample strictly inside the window
    t_win = np.concatenate(([a], t[first:]))
    values = {}
    for name, g in signals.items():
        # The window's first point: the trapezoid's own interpolant of g, cut at a.
        g_win = np.concatenate(([np.interp(a, t, g)], g[first:]))
        raw = float(np.max(g_win)) if name.startswith("mmo") else float(np.trapezoid(g_win, t_win)) * scale
        values[name] = float(raw * _REPORT_SCALE[name])
    return Indices(**values)


class IndexAccumulator:
    """`compute_indices` over a record that arrives in pieces, in constant memory.

    The twin feeds it each segment of a long trial and forgets the segment (a 1-hour trial would
    otherwise hold ~0.5 GB of traces). Same definition, same numbers: the trapezoid across a
    segment boundary uses the previous segment's last sample, and the MMO direction of travel
    (held through the deadband) carries over. The window still starts at the first sample +
    ``start_s`` and the integrals are normalised by its final length at `result`.
    """

    def __init__(self, H: float, params: IndexParams) -> None:
        self.H = H
        self.params = params
        self._t0: float | None = None
        # the last sample, (t, x_m, x_s, f_m, f_s), and its MMOs
        self._last: tuple[tuple[float, ...], dict[str, float]] | None = None
        self._held: dict[str, float] = {}  # name -> the MMO's direction of travel at the last sample
        self._raw = dict.fromkeys(INDEX_NAMES, 0.0)
        self._t_end = -np.inf

    def add(self, t_s: ArrayLike, xm_m: ArrayLike, xs_m: ArrayLike, fm_N: ArrayLike, fs_N: ArrayLike) -> None:
        seg = [np.asarray(a, dtype=np.float64) for a in (t_s, xm_m, xs_m, fm_N, fs_N)]
        if all(a.ndim == 1 and a.size == 0 for a in seg):
            return
        # The previous segment's last sample closes the trapezoid across the boundary (and lets
        # _validated check that time still increases).
        rec = seg if self._last is None else [np.concatenate(([b], a)) for b, a in zip(self._last[0], seg, strict=True)]
        tt, xm, xs, fm, fs = _validated(*rec)
        act_f = fm / _scale(self.H)
        dt = np.diff(tt)  # shared by the rates of the MMO directions and every trapezoid
        mmo = {"mmo_x": self._overshoot("mmo_x", dt, xm, xs, self.params.mmo_deadband_x_m_per_s),
               "mmo_F": self._overshoot("mmo_F", dt, fs, act_f, self.params.mmo_deadband_F_N_per_s)}
        t = seg[0]
        if self._t0 is None:
            self._t0 = float(t[0])
        self._last = (tuple(float(a[-1]) for a in rec), {n: float(v[-1]) for n, v in mmo.items()})
        self._t_end = float(t[-1])
        a = self._t0 + self.params.start_s
        if tt[-1] <= a:
            return
        lo = max(int(np.searchsorted(tt, a, side="right")) - 1, 0)
        cut = tt[lo] < a  # the window starts inside this piece: cut the interpolant at a
        if cut:
            t_win = tt[lo:].copy()
            t_win[0] = a
            d_win = np.diff(t_win)
        else:
            d_win = dt[lo:]

        def fold(name: str, v: Array) -> None:  # each integrand folded as soon as it is made: few live at once
            v_win = v[lo:]
            if cut:
                v_win = v_win.copy()
                v_win[0] = np.interp(a, tt, v)
            if name.startswith("mmo"):
                self._raw[name] = max(self._raw[name], float(np.max(v_win)))
                return
            # np.trapezoid(v_win, t_win), its own expression, in one scratch array
            s = np.add(v_win[1:], v_win[:-1])
            np.multiply(d_win, s, out=s)
            np.divide(s, 2.0, out=s)
            self._raw[name] += float(s.sum())

        e = xm - xs
        fold("ise_x", e * e)
        fold("iae_x", np.abs(e))
        e = act_f - fs
        fold("ise_F", e * e)
        fold("iae_F", np.abs(e))
        for name, v in mmo.items():
            fold(name, v)

    def _overshoot(self, name: str, dt: Array, ref: Array, act: Array, band: float) -> Array:
        """`overshoot` over the record (the previous segment's last sample first, once there is
        one), the direction of travel carried over; ``dt``: the record's time steps."""
        if self._last is None:  # travel_direction's first record
            rate = np.zeros_like(ref)
            np.divide(np.diff(ref), dt, out=rate[1:])
            direction = _held_direction(rate, band, 0.0)
        else:  # the boundary sample's direction is held over; its MMO is the previous segment's
            held = self._held[name]
            direction = np.empty(len(ref))
            direction[0] = held
            direction[1:] = _held_direction(np.divide(np.diff(ref), dt), band, held)
        self._held[name] = float(direction[-1])
        # np.maximum(0.0, -direction * (ref - act)) + 0.0, in place
        ov = np.subtract(ref, act)
        np.multiply(np.negative(direction, out=direction), ov, out=ov)
        np.maximum(0.0, ov, out=ov)
        np.add(ov, 0.0, out=ov)
        if self._last is not None:
            ov[0] = self._last[1][name]
        return ov

    def result(self) -> Indices:
        if self._t0 is None or self._t_end <= self._t0 + self.params.start_s:
            span = 0.0 if self._t0 is None else self._t_end - self._t0
            raise InputFileError(
                f"indices: start_s = {self.params.start_s:g} s leaves no window in a record of {span:g} s")
        a = self._t0 + self.params.start_s
        norm = self.params.normalise_to_s
        scale = 1.0 if norm is None else norm / (self._t_end - a)
        return Indices(**{n: (v if n.startswith("mmo") else v * scale) * _REPORT_SCALE[n]
                          for n, v in self._raw.items()})


def sliding_indices(
    t_s: ArrayLike,
    xm_m: ArrayLike,
    xs_m: ArrayLike,
    fm_N: ArrayLike,
    fs_N: ArrayLike,
    H: float,
    params: IndexParams,
    window_s: float,
    step_s: float,
) -> tuple[Array, dict[str, Array]]:
    """The indices over windows of ``window_s`` ending every ``step_s``.

    Windows lie inside the trial window: the first ends at t_s[0] + start_s + window_s, the next
    ones every step_s after it, the last no later than t_s[-1]. Integrals are normalised by
    normalise_to_s / window_s. The direction of travel for MMO is carried over the whole record,
    exactly as in `compute_indices`, so each entry equals `compute_indices` on the record cut at
    that window's end (when the end is a sample) with start_s set to the window's start.

    Returns (window end stamps, name -> array in report units).
    """
    if not (np.isfinite(window_s) and window_s > 0 and np.isfinite(step_s) and step_s > 0):
        raise InputFileError(
            f"indices: window_s and step_s must be positive, got {window_s!r} and {step_s!r}"
        )
    t, signals = _prepare(t_s, xm_m, xs_m, fm_N, fs_N, H, params)
    lo = t[0] + params.start_s
    first_end = lo + window_s
    span = t[-1] - first_end
    # A relative slack so that a record of exactly start_s + window_s still holds its window.
    slack = 1e-9 * max(window_s, step_s)
    if span < -slack:
        raise InputFileError(
            f"indices: a {window_s:g} s window does not fit in a record of {t[-1] - t[0]:g} s "
            f"after start_s = {params.start_s:g} s"
        )
    n = int(np.floor(max(span, 0.0) / step_s + 1e-9)) + 1
    ends = np.minimum(first_end + step_s * np.arange(n), t[-1])
    starts = np.maximum(ends - window_s, lo)
    scale = 1.0 if params.normalise_to_s is None else params.normalise_to_s / window_s
    out = {}
    for name, g in signals.items():
        if name.startswith("mmo"):
            raw = _window_max(t, g, starts, ends)
        else:
            cum = np.concatenate(([0.0], np.cumsum(np.diff(t) * (g[1:] + g[:-1]) / 2.0)))
            raw = (_cumulative_at(t, g, cum, ends) - _cumulative_at(t, g, cum, starts)) * scale
        out[name] = raw * _REPORT_SCALE[name]
    return ends, out


def running_indices(
    t_s: ArrayLike,
    xm_m: ArrayLike,
    xs_m: ArrayLike,
    fm_N: ArrayLike,
    fs_N: ArrayLike,
    H: float,
    params: IndexParams,
) -> tuple[Array, dict[str, Array]]:
    """The indices evaluated *during* the trial (Fig. 8): at every sample, over [start, that sample].

    The window is cumulative from the trial window's start ``t_s[0] + start_s``, as the paper
    compares "the performance indices at each time" of one 10 s ramp trial. Integrals are scaled
    by ``normalise_to_s`` / (the whole trial window's length), one constant for the record, so
    each curve is non-decreasing and its last value equals `compute_indices` of the whole record;
    with a 10 s trial and the default 10 s normalisation the scale is 1 and the running value is
    the plain integral so far. (Normalising each prefix by its own length would divide the first
    milliseconds by almost nothing and put their transient over every threshold.) MMO is the
    running maximum of the overshoot. The direction of travel is carried over the whole record,
    as everywhere.

    Returns (the samples' stamps from the window's start on, name -> array in report units); the
    first entry is the window's start itself, where every index is 0 (MMO: the overshoot there).
    """
    t, signals = _prepare(t_s, xm_m, xs_m, fm_N, fs_N, H, params)
    lo = t[0] + params.start_s
    if lo >= t[-1]:
        raise InputFileError(
            f"indices: start_s = {params.start_s:g} s leaves no window in a record of "
            f"{t[-1] - t[0]:g} s"
        )
    first = int(np.searchsorted(t, lo, side="right"))
    t_win = np.concatenate(([lo], t[first:]))
    scale = 1.0 if params.normalise_to_s is None else params.normalise_to_s / (t[-1] - lo)
    out = {}
    for name, g in signals.items():
        g_win = np.concatenate(([np.interp(lo, t, g)], g[first:]))
        if name.startswith("mmo"):
            raw = np.maximum.accumulate(g_win)
        else:
            raw = np.concatenate(([0.0], np.cumsum(np.diff(t_win) * (g_win[1:] + g_win[:-1]) / 2.0))) * scale
        out[name] = raw * _REPORT_SCALE[name]
    return t_win, out


def _cumulative_at(t: Array, g: Array, cum: Array, tq: Array) -> Array:
    """Trapezoid integral of g from t[0] to each tq, cutting the last interval where tq falls."""
    j = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
    dt = tq - t[j]
    g_q = g[j] + (g[j + 1] - g[j]) * dt / (t[j + 1] - t[j])
    return cum[j] + dt * (g[j] + g_q) / 2.0


def _window_max(t: Array, g: Array, starts: Array, ends: Array) -> Array:
    """Max of g's piecewise-linear interpolant over each [start, end]: the two cut points and the
    samples strictly between them, the latter by one ``reduceat`` rather than a Python loop."""
    edge = np.maximum(np.interp(starts, t, g), np.interp(ends, t, g))
    lo = np.searchsorted(t, starts, side="right")
    hi = np.searchsorted(t, ends, side="left")
    # reduceat over (lo, hi) pairs reduces g[lo:hi] at the even positions; a trailing sentinel
    # keeps hi == len(t) a valid index. Empty ranges (lo >= hi) are masked out below.
    padded = np.append(g, 0.0)
    inner = np.maximum.reduceat(padded, np.column_stack((lo, hi)).ravel())[::2]
    return np.where(lo < hi, np.maximum(edge, inner), edge)


def _prepare(
    t_s: ArrayLike,
    xm_m: ArrayLike,
    xs_m: ArrayLike,
    fm_N: ArrayLike,
    fs_N: ArrayLike,
    H: float,
    params: IndexParams,
) -> tuple[Array, dict[str, Array]]:
    """Validate the record and return (t, name -> per-sample integrand or overshoot, SI)."""
    t, x_m, x_s, f_m, f_s = _validated(t_s, xm_m, xs_m, fm_N, fs_N)
    g = _integrands(x_m, x_s, f_m, f_s, H)
    f_act = f_m / float(H)
    signals = {
        "ise_x": g["ise_x"],
        "iae_x": g["iae_x"],
        "mmo_x": overshoot(t, x_m, x_s, params.mmo_deadband_x_m_per_s),
        "ise_F": g["ise_F"],
        "iae_F": g["iae_F"],
        "mmo_F": overshoot(t, f_s, f_act, params.mmo_deadband_F_N_per_s),
    }
    return t, signals


def _validated(t_s: ArrayLike, xm_m: ArrayLike, xs_m: ArrayLike, fm_N: ArrayLike, fs_N: ArrayLike,
               ) -> tuple[Array, Array, Array, Array, Array]:
    """The record as float arrays, once checked: 1-D, finite, of one length (at least 2), and
    strictly increasing in time."""
    arrays = {"t_s": t_s, "x_m": xm_m, "x_s": xs_m, "f_m": fm_N, "f_s": fs_N}
    arr = {}
    for name, value in arrays.items():
        a = np.asarray(value, dtype=np.float64)
        if a.ndim != 1:
            raise InputFileError(f"indices: {name} must be 1-D, got shape {a.shape}")
        if not np.isfinite(a).all():  # the one pass a good record pays; the search only for the message
            bad = np.flatnonzero(~np.isfinite(a))
            raise InputFileError(
                f"indices: {name} has a non-finite value ({a[bad[0]]}) at sample {bad[0]}"
            )
        arr[name] = a
    n = arr["t_s"].size
    for name, a in arr.items():
        if a.size != n:
            raise InputFileError(f"indices: {name} has {a.size} samples, t_s has {n}")
    if n < 2:
        raise InputFileError(f"indices: need at least 2 samples, got {n}")
    t = arr["t_s"]
    if not (t[1:] > t[:-1]).all():
        i = np.flatnonzero(np.diff(t) <= 0)[0] + 1
        raise InputFileError(
            f"indices: t_s is not strictly increasing at sample {i} ({t[i]!r} after {t[i - 1]!r})"
        )
    return t, arr["x_m"], arr["x_s"], arr["f_m"], arr["f_s"]


def _integrands(x_m: Array, x_s: Array, f_m: Array, f_s: Array, H: float) -> dict[str, Array]:
    """The integrals' per-sample integrands (SI): e_x^2, |e_x|, e_F^2, |e_F|."""
    H = _scale(H)
    e_x = x_m - x_s
    e_F = f_m / H - f_s
    return {"ise_x": e_x * e_x, "iae_x": np.abs(e_x), "ise_F": e_F * e_F, "iae_F": np.abs(e_F)}


def _scale(H: float) -> float:
    """H as a float, once checked positive and finite."""
    try:
        H = float(H)
    except (TypeError, ValueError):
        raise InputFileError(f"indices: H must be a positive finite scale, got {H!r}") from None
    if not (np.isfinite(H) and H > 0):
        raise InputFileError(f"indices: H must be a positive finite scale, got {H!r}")
    return H


__all__ = [
    "IndexAccumulator",
    "INDEX_NAMES",
    "Indices",
    "IndexParams",
    "Thresholds",
    "classify",
    "compute_indices",
    "overshoot",
    "running_indices",
    "sliding_indices",
]
