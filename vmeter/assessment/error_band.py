"""The band of a design that carries its vibration error, and the resolution it needs.

For a flat floor the Eq 16 integrand is |T_Δφ,a0(f)|² (demodulated, Eq 14); the band that holds
the central 99 % of its integral is where a floor log must have data.  Within it, the narrowest
mode (half-power width 2·ζ_i·f_i) sets the frequency resolution a Welch PSD needs: a bin no
wider than that mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vmeter.frequency import transfer
from vmeter.model.modal import ReducedModel

__all__ = ["ErrorBand", "error_band", "FRACTION"]

#: The share of the flat-floor Eq 16 integral the band holds.
FRACTION = 0.99


@dataclass(frozen=True)
class ErrorBand:
    """Where a design's error comes from, for one casing axis.

    Attributes
    ----------
    f_lo_hz, f_hi_hz : float
        The band holding the central :data:`FRACTION` of the flat-floor Eq 16 integral.
    resolution_hz : float
        The widest Welch bin that resolves every mode in the band (its narrowest half-power
        width, or the low-pass cut-off when no mode lies inside).
    narrowest_mode_hz : float or None
        That mode's frequency.
    """

    axis: str
    f_lo_hz: float
    f_hi_hz: float
    resolution_hz: float
    narrowest_mode_hz: float | None

    @property
    def segment_s(self) -> float:
        """The Welch segment that resolves the band: 1 / :attr:`resolution_hz`, s."""
        return 1.0 / self.resolution_hz

    def text(self) -> str:
        """``80.1–94.8 Hz``."""
        return f"{self.f_lo_hz:.1f}–{self.f_hi_hz:.1f} Hz"


_CACHE: dict = {}


def error_band(model: ReducedModel, axis: str = "ay", fraction: float = FRACTION) -> ErrorBand:
    """The band holding ``fraction`` of σ²_Δφ for a flat floor along ``axis`` (Eq 14, 16)."""
    key = (id(model), axis, fraction)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is model:
        return hit[1]
    e = model.design.electronics
    f_top = 0.5 * e.fs_hz
    f = np.geomspace(0.1, f_top, 8000)
    cum2 = transfer.cumulative_sigma_dphi(model, f, np.ones_like(f), axis, demod=True) ** 2
    if not cum2[-1] > 0:
        lo, hi = 0.1, f_top
    else:
        q = cum2 / cum2[-1]
        tail = 0.5 * (1.0 - fraction)
        lo, hi = (float(np.interp(x, q, f)) for x in (tail, 1.0 - tail))
    fm = np.asarray(model.frequencies_hz, dtype=float)
    width = 2.0 * np.asarray(model.zeta, dtype=float) * fm
    inside = (fm >= lo) & (fm <= hi)
    if np.any(inside):
        i = int(np.flatnonzero(inside)[np.argmin(width[inside])])
        res, mode = float(width[i]), float(fm[i])
    else:
        res, mode = float(e.lpf_cutoff_hz), None
    out = ErrorBand(axis, lo, hi, res if math.isfinite(res) and res > 0 else 1.0, mode)
    if len(_CACHE) > 64:
        _CACHE.clear()
    _CACHE[key] = (model, out)
    return out
