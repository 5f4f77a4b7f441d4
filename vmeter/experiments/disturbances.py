"""The five Table 1 disturbances: multisines on a_y, 10–500 Hz, shaped like Fig 9 as far as the
paper tells.

What the paper gives: the RMS of each disturbance (the integral of its measured PSD), that they
are multisines between 10 and 500 Hz, and the model's σ_Δφ for each.  For a spectrum of fixed
shape σ_Δφ (Eq 16) is proportional to the RMS; the paper's ratio model/RMS is ≈ 23.6 mrad per
m/s² for experiments 4 and 5 (and 21.9 for 3: flat within the spread), but only 17.2 for
experiment 2 and 3.1 for experiment 1.  Only disturbances near the 88 Hz actuation mode reach
the reading (Fig 6), so experiments 1 and 2 carried a smaller share of their RMS near 88 Hz.

How we shape them: experiments 3–5 are flat over 10–500 Hz.  Experiments 1 and 2 are a flat
multisine holding the fraction ``r_i / r_flat`` of the RMS (``r`` the paper's model/RMS ratio;
0.13 and 0.73), and the rest of the RMS in a narrow peak at the shaker platform's 25 Hz
suspension mode (Fig 7).  The story behind it: at low drive levels the platform's own
suspension mode, excited by the ambient floor, dominates the measured acceleration; the
residual RMS is about the same, 7–8 mm/s², in both experiments, as ambient motion would be.
The peak is far from 88 Hz, so it adds RMS but (almost) no flow error.

The tone grid.  The reading is real: a tone at f₃ + ν and one at f₃ − ν both land at |ν| after
demodulation and, on a symmetric grid, beat against each other, so a short run's RMS would
depend on the random tone phases (±7 % here).  The tone spacing is therefore chosen so that f₃
sits a quarter of a spacing off the grid: every tone then has its own baseband frequency, and
over ``2 / df`` seconds (≈ 20 s) the reading's mean square is exactly the sum of the tones'
(Eq 16 for the tone spectrum).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsp.generators import Multisine, tone_grid
from vmeter.paper import (
    PLATFORM_MODE_HZ,
    TABLE1,
    TABLE1_BAND_HZ,
    paper_flat_ratio_rad_per_m_s2,
)

#: Nominal tone spacing of the multisines (Hz).
TONE_SPACING_HZ = 0.1
#: Relative width (σ of ln f) of the platform-mode peak.
PEAK_WIDTH_REL = 0.06
#: Step of the PSD grid (Hz).
PSD_STEP_HZ = 0.05


@dataclass(frozen=True)
class Disturbance:
    """One Table 1 disturbance: a multisine on a_y with a flat band and an optional peak.

    Attributes
    ----------
    experiment : int
        1 … 5.
    rms_m_s2 : float
        Total RMS (the integral of the PSD).
    band_fraction : float
        Fraction of the RMS in the flat band (the rest is in the platform-mode peak).
    f_lo_hz, f_hi_hz : float
        The flat band.
    peak_hz, peak_width_rel : float
        Centre and relative width of the peak (a log-normal bump).
    """

    experiment: int
    rms_m_s2: float
    band_fraction: float = 1.0
    f_lo_hz: float = TABLE1_BAND_HZ[0]
    f_hi_hz: float = TABLE1_BAND_HZ[1]
    peak_hz: float = PLATFORM_MODE_HZ
    peak_width_rel: float = PEAK_WIDTH_REL

    @property
    def shape(self) -> str:
        """The spectrum's shape in words (says when it is fitted to the paper)."""
        if self.band_fraction >= 1.0:
            return "flat 10-500 Hz"
        return (f"flat 10-500 Hz with {100 * self.band_fraction:.0f} % of the RMS, "
                f"the rest in a {self.peak_hz:g} Hz peak")

    def psd(self, f_hz=None) -> tuple[np.ndarray, np.ndarray]:
        """The one-sided a_y PSD, (m/s²)²/Hz, on ``f_hz`` (default a 0.05 Hz grid over the band).

        It integrates (trapezoid on the default grid) to ``rms_m_s2²`` and is zero outside the band.
        """
        grid = np.arange(self.f_lo_hz, self.f_hi_hz + 0.5 * PSD_STEP_HZ, PSD_STEP_HZ)
        width = self.f_hi_hz - self.f_lo_hz
        flat = np.full(grid.shape, (self.rms_m_s2 * self.band_fraction) ** 2 / width)
        p = flat
        rest = self.rms_m_s2**2 * (1.0 - self.band_fraction**2)
        if rest > 0:
            bump = np.exp(-0.5 * (np.log(grid / self.peak_hz) / self.peak_width_rel) ** 2)
            bump *= rest / np.trapezoid(bump, grid)
            p = flat + bump
        flat_int = np.trapezoid(p, grid)
        p = p * (self.rms_m_s2**2 / flat_int)  # exact RMS on the grid
        if f_hz is None:
            return grid, p
        f = np.asarray(f_hz, dtype=float)
        return f, np.where((f >= self.f_lo_hz) & (f <= self.f_hi_hz), np.interp(f, grid, p), 0.0)

    def multisine(self, fs_hz: float, f_drive_hz: float, seed: int | None = None) -> Multisine:
        """The multisine generator at ``fs_hz`` with the tone grid a quarter spacing off f₃.

        Its phases (40 crest-factor iterations, two FFTs of a period each, slow ones: the
        period's length is a prime's multiple) are made once per process and kept in the
        on-disk cache (:mod:`vmeter.model.cache`); the generator from them is the same, bit for
        bit (:func:`_phases`)."""
        seed = self.experiment if seed is None else int(seed)
        ph = _phases(self, float(fs_hz), float(f_drive_hz), seed)
        return self._multisine(fs_hz, f_drive_hz, seed, phases=ph, crest_iterations=0)

    def _multisine(self, fs_hz, f_drive_hz, seed, **kw) -> Multisine:
        f, p = self.psd()
        return Multisine(self.f_lo_hz, self.f_hi_hz, self.rms_m_s2, fs_hz, seed=seed,
                         df_hz=tone_spacing_hz(fs_hz, f_drive_hz), psd=(f, p), **kw)


def prepare_multisines(disturbances, fs_hz: float, f_drive_hz: float, seeds=None) -> None:
    """Make the phases of several disturbances' multisines at once, one per core (their FFTs
    release the GIL), so that the ``multisine`` calls after it find them made.

    ``seeds`` gives each disturbance's seed (default: its experiment number, as
    :meth:`Disturbance.multisine`).  The phases are the same as made one by one."""
    import concurrent.futures

    from vmeter.instrument.pool import default_workers

    dists = tuple(disturbances)
    seeds = [d.experiment for d in dists] if seeds is None else [int(s) for s in seeds]
    todo = [(d, float(fs_hz), float(f_drive_hz), s) for d, s in zip(dists, seeds, strict=True)]
    n = min(default_workers(), len(todo))
    if n <= 1:
        for args in todo:
            _phases(*args)
        return
    with concurrent.futures.ThreadPoolExecutor(n, thread_name_prefix="vmeter-multisine") as ex:
        for f in [ex.submit(_phases, *args) for args in todo]:
            f.result()


@functools.lru_cache(maxsize=32)
def _phases(dist: Disturbance, fs_hz: float, f_drive_hz: float, seed: int) -> np.ndarray:
    """The crest-factor-optimised phases of ``dist.multisine(fs_hz, f_drive_hz, seed)``: kept
    in this process and in the on-disk cache, keyed by the disturbance, the arguments (exact
    floats), numpy's and scipy's versions, the CPU's features (:func:`vmeter.model.cache.keyed`:
    a cache shared by two kinds of machine keeps an entry for each) and the source of the
    generator and of this module; read-only."""
    import scipy

    from dsp import generators
    from vmeter.model import cache

    text = repr((dist, fs_hz, f_drive_hz, seed, scipy.__version__))
    key = cache.keyed("multisine_phases", text, (Path(generators.__file__), Path(__file__)))
    a = cache.load_entry(key)
    if a is not None and set(a) == {"phases"}:
        ph = a["phases"]
        n_tones = tone_grid(dist.f_lo_hz, dist.f_hi_hz, fs_hz,
                            tone_spacing_hz(fs_hz, f_drive_hz))[2].size
        if ph.dtype == np.float64 and ph.shape == (n_tones,) and np.all(np.isfinite(ph)):
            ph.flags.writeable = False
            return ph
    ph = np.array(dist._multisine(fs_hz, f_drive_hz, seed).phases, dtype=np.float64)
    cache.store_entry(key, {"phases": ph})
    ph.flags.writeable = False
    return ph


def tone_spacing_hz(fs_hz: float, f_drive_hz: float, nominal_hz: float = TONE_SPACING_HZ) -> float:
    """A tone spacing near ``nominal_hz`` with a whole number of samples per period and
    ``f_drive / df`` a quarter off a whole number (see the module notes)."""
    m = round(f_drive_hz / nominal_hz)
    n = round((m + 0.25) * fs_hz / f_drive_hz)
    return fs_hz / n


def measurement_period_s(fs_hz: float, f_drive_hz: float) -> float:
    """The time over which the reading's mean square is exactly the sum over the tones: 2 / df."""
    return 2.0 / tone_spacing_hz(fs_hz, f_drive_hz)


def table1_disturbances() -> tuple[Disturbance, ...]:
    """The five disturbances (see the module notes for the shapes)."""
    r_flat = paper_flat_ratio_rad_per_m_s2()
    out = []
    for row in TABLE1:
        frac = 1.0
        if row.experiment <= 2:
            frac = min(1.0, row.model_rad / row.disturbance_rms_m_s2 / r_flat)
        out.append(Disturbance(row.experiment, row.disturbance_rms_m_s2, band_fraction=frac))
    return tuple(out)
