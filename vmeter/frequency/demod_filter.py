"""The demodulation filter of a design: its sections, its response and where modes leak.

The demodulator (:class:`dsp.demod.PhaseDemodulator`) mixes both sensor channels down with
the drive phase θ = ω₃·t, so a component at f reaches the baseband at f − f₃, and filters the
baseband with the design's low-pass followed by its notches (``[electronics]``
``lpf_cutoff_hz``, ``lpf_order``, ``lpf_notches_hz``, ``lpf_notch_q``).  The same filter weighs
T_Δφ,a0 in Eq 16 (:func:`vmeter.frequency.transfer.transmissibility`).

* :func:`demod_sos` — the filter's second-order sections at the full rate.
* :func:`demod_response` — its complex response at baseband frequencies.
* :func:`leak_offsets_hz` — the baseband frequencies |f_i − f₃| at which the design's other
  modes reach the reading: where a notch helps.
"""

from __future__ import annotations

import numpy as np

from dsp.filters import chain_response, chain_sos

__all__ = ["demod_sos", "demod_response", "leak_offsets_hz"]


def demod_sos(electronics) -> np.ndarray:
    """Second-order sections of the demodulation filter (low-pass, then the notches).

    Parameters
    ----------
    electronics : vmeter.model.design.Electronics

    Returns
    -------
    sos : ndarray, shape (n_sections, 6)
    """
    e = electronics
    return chain_sos(e.lpf_cutoff_hz, e.lpf_order, e.fs_hz, e.lpf_notches_hz, e.lpf_notch_q)


def demod_response(electronics, f_hz) -> np.ndarray:
    """Complex response of :func:`demod_sos` at baseband frequencies ``f_hz`` (negative
    frequencies give the conjugate); a disturbance at f is weighed by ``demod_response(e, f − f₃)``
    (Fig 6)."""
    e = electronics
    return chain_response(f_hz, e.lpf_cutoff_hz, e.lpf_order, e.fs_hz, e.lpf_notches_hz,
                          e.lpf_notch_q)


def leak_offsets_hz(model, max_offset_hz: float | None = None) -> tuple[float, ...]:
    """Baseband frequencies |f_i − f₃| of the model's modes other than the actuation mode,
    nearest first: a vibration that excites mode i shows in the Coriolis channel at f_i and
    the demodulator moves it to |f_i − f₃|.

    Parameters
    ----------
    model : vmeter.model.modal.ReducedModel
    max_offset_hz : float, optional
        Keep only offsets below this (default: below half the sample rate, where a notch can
        be placed).

    Returns
    -------
    tuple of float
        Hz, increasing.
    """
    f3 = float(model.f_act_hz)
    lim = model.design.electronics.fs_hz / 2 if max_offset_hz is None else float(max_offset_hz)
    offs = sorted(abs(m.frequency_hz - f3) for m in model.modes if m.role != "actuation")
    return tuple(float(f) for f in offs if 0 < f < lim)
