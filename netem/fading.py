"""Correlated shadowing and small-scale fading of the master-slave link, as functions of time.

NS2's shadowing draws every frame's X ~ N(0, sigma) independently (``channel.fading.shadowing:
iid``, the default: nothing here runs). A site where someone moves has memory instead; this module
is the one implementation of it, used by ``phy``, ``retry`` and ``dcf`` alike (the twin and the
real-time testbed build the same model objects):

- **Gudmundson shadowing** (``shadowing: gudmundson``): X(s) is a Gaussian process over the distance
  travelled s with autocorrelation sigma^2 exp(-|ds| / d_c). It is generated as a first-order
  autoregression on a grid of step d_c / `GRID_PER_DC` (rho = exp(-step / d_c) per step: exact at
  the grid points) and read between them by linear interpolation. It replaces the iid draw (the
  models keep drawing that normal, with sigma 0, so the other random streams do not shift).
- **Small-scale fading** (``small_scale: rayleigh | rician``): a complex gain h(s) with E|h|^2 = 1,
  a sum of sinusoids over distance (Zheng and Xiao's model with random phases per sinusoid:
  I = sqrt(1/M) sum cos(k s cos a_n + phi_n), Q the same with sin a_n and phases psi_n,
  a_n = (2 pi n - pi + theta) / (4 M), k = 2 pi / lambda), so the Doppler spread f_D = v / lambda
  follows from the speed; Rician adds a line-of-sight phasor of power K / (K + 1). The power gets
  10 log10 |h|^2 dB on top of Eq. 4's mean (its linear mean is unchanged; its dB mean is -2.5 dB
  for Rayleigh).

The distance travelled is ``speed_mps * t``, or, with speed 0, the path length of the
``radio.d_m`` schedule up to t (sum of |d(t_i+1) - d(t_i)|: a receding operator walks that far).
The link is reciprocal: both directions (DATA and ACK alike) read the same process at their instant.
Everything is a pure function of time and of the seed (the process's own streams, derived from the
master->slave generator's seed with `LINK_KEY`), so the same seed gives the same fates whatever
order or batching the model is read in.
"""

from __future__ import annotations

import math

import numpy as np

from netem.config import FadingParams, RadioParams
from netem.propagation import C_M_PER_S
from netem.schedule import Schedule

GRID_PER_DC = 32  # shadowing grid points per decorrelation distance
SINUSOIDS = 32  # per quadrature component (64 in all)
_BLOCK = 4096  # shadowing grid points drawn at a time
LINK_KEY = 0x1F4D  # spawn key of the link process's streams (far from Generator.spawn's 0, 1, ...)


def derived_seed(rng: np.random.Generator, *key: int) -> np.random.SeedSequence:
    """A stream of its own from ``rng``'s seed: the same for the same seed, whatever else spawned."""
    ss = rng.bit_generator.seed_seq
    assert isinstance(ss, np.random.SeedSequence)  # what every Generator made from a seed has
    return np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, *key))


class Travelled:
    """Distance travelled by time t (m): v t, or the path length of the ``radio.d_m`` schedule."""

    def __init__(self, speed_mps: float, schedule: Schedule) -> None:
        self.speed = speed_mps
        ramp = schedule.section("radio").get("d_m") if speed_mps == 0 else None
        self._ramp = ramp
        if ramp is not None:
            v = np.asarray(ramp.values, dtype=float)
            self._ts = np.asarray(ramp.t_s, dtype=float)
            self._cum = np.concatenate(([0.0], np.cumsum(np.abs(np.diff(v)))))

    def at(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if self._ramp is None:
            return self.speed * t
        rep = self._ramp.repeat_s
        if rep is None:
            return np.interp(t, self._ts, self._cum)
        n = np.floor(t / rep)
        per = np.interp(rep, self._ts, self._cum)
        return n * per + np.interp(t - n * rep, self._ts, self._cum)


class LinkProcess:
    """The master-slave link's correlated shadowing (dB) and fading gain (I, Q) at given instants."""

    def __init__(self, radio: RadioParams, fading: FadingParams, schedule: Schedule,
                 rng: np.random.Generator) -> None:
        self.fading = fading
        self.corr_shadow = fading.shadowing == "gudmundson"
        self.small = fading.small_scale != "none"
        self.travelled = Travelled(fading.speed_mps, schedule)
        self._sigma_ramp = schedule.section("radio").get("sigma_dB")
        self._sigma = radio.sigma_dB
        self.wavelength_m = C_M_PER_S / radio.freq_Hz
        g = np.random.Generator(np.random.PCG64(derived_seed(rng, LINK_KEY, 0)))
        m = SINUSOIDS
        theta = g.uniform(-math.pi, math.pi)
        a = (2 * math.pi * np.arange(1, m + 1) - math.pi + theta) / (4 * m)
        k = 2 * math.pi / self.wavelength_m
        self._ki = k * np.cos(a)
        self._kq = k * np.sin(a)
        self._phi = g.uniform(-math.pi, math.pi, m)
        self._psi = g.uniform(-math.pi, math.pi, m)
        K = fading.rician_K if fading.small_scale == "rician" else 0.0
        self._diffuse = math.sqrt(1.0 / (m * (K + 1.0)))
        self._los = math.sqrt(K / (K + 1.0))
        self._k_los = k * math.cos(g.uniform(-math.pi, math.pi))
        self._phi_los = g.uniform(-math.pi, math.pi)
        # shadowing: unit AR(1) on the grid, extended on demand from a stream of its own
        self.step_m = fading.decorrelation_m / GRID_PER_DC
        self._rho = math.exp(-1.0 / GRID_PER_DC)
        self._gen_sh = np.random.Generator(np.random.PCG64(derived_seed(rng, LINK_KEY, 1)))
        self._grid = np.zeros(0)

    # -- the parts ---------------------------------------------------------------------------------

    def unit_shadow(self, s_m: np.ndarray) -> np.ndarray:
        """The unit-variance shadowing process at distances travelled ``s_m`` (interpolated)."""
        u = np.asarray(s_m, dtype=float) / self.step_m
        need = int(np.max(u, initial=0.0)) + 2
        while len(self._grid) < need:
            self._extend()
        k = np.floor(u).astype(np.int64)
        fr = u - k
        return self._grid[k] + fr * (self._grid[k + 1] - self._grid[k])

    def _extend(self) -> None:
        from scipy.signal import lfilter  # here: importing SciPy costs ~0.4 s of every command's start-up

        z = self._gen_sh.standard_normal(_BLOCK)
        rho, c = self._rho, math.sqrt(1.0 - self._rho ** 2)
        if len(self._grid) == 0:
            x0 = z[0]  # stationary start: X_0 ~ N(0, 1)
            block = lfilter([c], [1.0, -rho], z[1:], zi=[rho * x0])[0]
            self._grid = np.concatenate(([x0], block))
        else:
            block = lfilter([c], [1.0, -rho], z, zi=[rho * self._grid[-1]])[0]
            self._grid = np.concatenate((self._grid, block))

    def gain(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The fading gain's in-phase and quadrature parts at distances ``s_m`` (E[I^2 + Q^2] = 1)."""
        s = np.asarray(s_m, dtype=float)
        if not self.small:
            return np.ones_like(s), np.zeros_like(s)
        gi = np.empty_like(s)
        gq = np.empty_like(s)
        flat_s, flat_i, flat_q = s.reshape(-1), gi.reshape(-1), gq.reshape(-1)
        for j in range(0, len(flat_s), 2048):  # bounded temporaries: (block, M) cosines at a time
            sj = flat_s[j:j + 2048, None]
            flat_i[j:j + 2048] = self._diffuse * np.cos(sj * self._ki + self._phi).sum(axis=1)
            flat_q[j:j + 2048] = self._diffuse * np.cos(sj * self._kq + self._psi).sum(axis=1)
        if self._los:
            ph = s * self._k_los + self._phi_los
            gi += self._los * np.cos(ph)
            gq += self._los * np.sin(ph)
        return gi, gq

    def sigma_at(self, t: np.ndarray) -> np.ndarray | float:
        return self._sigma if self._sigma_ramp is None else self._sigma_ramp.at_many(t)

    # -- what the models read ----------------------------------------------------------------------

    def iid_sigma(self, sigma_dB: float) -> float:
        """The sigma of the per-frame independent draw that remains (0 under correlated shadowing)."""
        return 0.0 if self.corr_shadow else sigma_dB

    def samples(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(shadowing dB, I, Q) at instants ``t``: what the dcf kernel interpolates between."""
        t = np.asarray(t, dtype=float)
        s = self.travelled.at(t)
        sh = self.sigma_at(t) * self.unit_shadow(s) if self.corr_shadow else np.zeros_like(t)
        gi, gq = self.gain(s)
        return sh, gi, gq

    def offsets_db(self, t: np.ndarray) -> np.ndarray:
        """What the process adds to the power of frames at instants ``t`` (dB)."""
        sh, gi, gq = self.samples(np.asarray(t, dtype=float))
        return sh + 10.0 * np.log10(gi * gi + gq * gq + 1e-30)

    def offset_db(self, t_s: float) -> float:
        """What it adds to the power of a frame at instant ``t_s`` (dB)."""
        return float(self.offsets_db(np.array([t_s]))[0])


def link_process(cfg_radio: RadioParams, fading: FadingParams, schedule: Schedule,
                 rng: np.random.Generator) -> LinkProcess | None:
    """The process, or None with both options off (then nothing changes: NS2's iid draw)."""
    return LinkProcess(cfg_radio, fading, schedule, rng) if fading.active else None
