"""Filter design and a streaming second-order-section filter.

Examples
--------
>>> sos = lowpass_sos(5.0, 4, 10_000.0)
>>> f = SosFilter(sos)
>>> y = np.concatenate([f.process(x[:1000]), f.process(x[1000:])])  # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np

from dsp import _kernels
from dsp.scipy_subset import butter_lowpass_sos, iirnotch_sos, sosfreqz

__all__ = ["lowpass_sos", "lowpass_response", "sos_response", "SosFilter", "step_rise_time_10_90",
           "check_sos", "notch_sos", "chain_sos", "chain_response"]


def _check_lowpass(cutoff_hz, order, fs_hz):
    if not np.isfinite(fs_hz) or fs_hz <= 0:
        raise ValueError(f"fs_hz must be positive and finite, got {fs_hz}")
    if not (0 < cutoff_hz < fs_hz / 2):
        raise ValueError(f"cutoff_hz must be in (0, fs_hz/2) = (0, {fs_hz / 2:g}), got {cutoff_hz}")
    if int(order) != order or order < 1:
        raise ValueError(f"order must be a positive integer, got {order}")


def lowpass_sos(cutoff_hz: float, order: int, fs_hz: float) -> np.ndarray:
    """Digital Butterworth low-pass as second-order sections (scipy.signal.butter's, computed
    by :func:`dsp.scipy_subset.butter_lowpass_sos`).

    Parameters
    ----------
    cutoff_hz : float
        −3 dB frequency.
    order : int
    fs_hz : float
        Sample rate.

    Returns
    -------
    sos : ndarray, shape (ceil(order/2), 6)
        scipy's layout, ``a0 == 1`` in every section.
    """
    _check_lowpass(cutoff_hz, order, fs_hz)
    return butter_lowpass_sos(int(order), float(cutoff_hz), float(fs_hz))


def lowpass_response(f_hz, cutoff_hz: float, order: int, fs_hz: float) -> np.ndarray:
    """Complex frequency response of :func:`lowpass_sos` (the digital filter) at ``f_hz``.

    ``f_hz`` may be negative (the response is Hermitian); for the frequency-domain model of the
    demodulation use ``|lowpass_response(abs(f - f3), ...)|``.

    Evaluated by :func:`sos_response`.
    """
    return sos_response(lowpass_sos(cutoff_hz, order, fs_hz), f_hz, fs_hz)


def notch_sos(f0_hz: float, q: float, fs_hz: float) -> np.ndarray:
    """Second-order notch at ``f0_hz`` with quality factor ``q`` (−3 dB bandwidth ``f0/q``),
    unity gain at DC (scipy.signal.iirnotch's, computed by :func:`dsp.scipy_subset.iirnotch_sos`).

    Returns
    -------
    sos : ndarray, shape (1, 6)
    """
    if not np.isfinite(fs_hz) or fs_hz <= 0:
        raise ValueError(f"fs_hz must be positive and finite, got {fs_hz}")
    if not (0 < f0_hz < fs_hz / 2):
        raise ValueError(f"notch frequency must be in (0, fs_hz/2) = (0, {fs_hz / 2:g}), got {f0_hz}")
    if not (np.isfinite(q) and q > 0):
        raise ValueError(f"notch q must be positive and finite, got {q}")
    return iirnotch_sos(float(f0_hz), float(q), float(fs_hz))


def chain_sos(cutoff_hz: float, order: int, fs_hz: float, notches_hz=(),
              notch_q: float = 10.0) -> np.ndarray:
    """The demodulation chain's filter: :func:`lowpass_sos` followed by a :func:`notch_sos` at
    each of ``notches_hz`` (all with ``notch_q``).

    Without notches this is :func:`lowpass_sos`'s array itself.
    """
    sos = lowpass_sos(cutoff_hz, order, fs_hz)
    if len(notches_hz) == 0:
        return sos
    return np.vstack([sos, *(notch_sos(f, notch_q, fs_hz) for f in notches_hz)])


def chain_response(f_hz, cutoff_hz: float, order: int, fs_hz: float, notches_hz=(),
                   notch_q: float = 10.0) -> np.ndarray:
    """Complex frequency response of :func:`chain_sos` at ``f_hz`` (negative: the conjugate).

    Without notches this is :func:`lowpass_response`; with them, that times each notch's
    response.
    """
    h = lowpass_response(f_hz, cutoff_hz, order, fs_hz)
    for f0 in notches_hz:
        h = h * sos_response(notch_sos(f0, notch_q, fs_hz), f_hz, fs_hz)
    return h


def sos_response(sos, f_hz, fs_hz: float) -> np.ndarray:
    """Complex frequency response of second-order sections at ``f_hz`` (any shape; negative
    frequencies give the conjugate): ``scipy.signal.sosfreqz``'s, computed by
    :func:`dsp.scipy_subset.sosfreqz`."""
    return sosfreqz(check_sos(sos), f_hz, fs_hz)


def check_sos(sos) -> np.ndarray:
    """Validate and normalise an SOS array to float64 (n_sections, 6) with ``a0 == 1``."""
    sos = np.array(sos, dtype=np.float64, ndmin=2)
    if sos.ndim != 2 or sos.shape[1] != 6 or sos.shape[0] < 1:
        raise ValueError(f"sos must have shape (n_sections, 6), got {sos.shape}")
    if not np.all(np.isfinite(sos)):
        raise ValueError("sos has non-finite coefficients")
    a0 = sos[:, 3]
    if np.any(a0 == 0):
        raise ValueError("sos has a section with a0 == 0")
    if np.any(a0 != 1.0):
        sos = sos / a0[:, None]
    return np.ascontiguousarray(sos)


class SosFilter:
    """Streaming cascade of second-order sections (direct form II transposed, float64).

    The state is carried between calls of :meth:`process`, so any split of the input into chunks
    gives bit-identical output.

    Parameters
    ----------
    sos : array_like, shape (n_sections, 6)
    n_channels : int
        Number of independent channels filtered with the same sections.  Input to
        :meth:`process` is (n,) for one channel or (n, n_channels).
    """

    def __init__(self, sos, n_channels: int = 1):
        if int(n_channels) != n_channels or n_channels < 1:
            raise ValueError(f"n_channels must be a positive integer, got {n_channels}")
        self.sos = check_sos(sos)
        self.n_channels = int(n_channels)
        self.zi = np.zeros((self.n_channels, self.sos.shape[0], 2))

    def reset(self) -> None:
        """Zero the state."""
        self.zi[...] = 0.0

    def process(self, x) -> np.ndarray:
        """Filter the next chunk.

        Parameters
        ----------
        x : array_like, shape (n,) or (n, n_channels)

        Returns
        -------
        y : ndarray, same shape as ``x``, float64
        """
        x = np.asarray(x, dtype=np.float64)
        one_d = x.ndim == 1
        if one_d:
            x2 = x.reshape(-1, 1)
        elif x.ndim == 2:
            x2 = x
        else:
            raise ValueError(f"x must be 1-D or 2-D, got shape {x.shape}")
        if x2.shape[1] != self.n_channels:
            raise ValueError(f"x has {x2.shape[1]} channels, the filter has {self.n_channels}")
        y = np.empty_like(x2)
        _kernels.sosfilt_chunk(self.sos, self.zi, x2, y)
        return y.reshape(x.shape) if one_d else y


def step_rise_time_10_90(sos, fs_hz: float) -> float:
    """10–90 % rise time of the step response of ``sos`` (seconds).

    The step response is simulated until it has settled (or 2²² samples), and the two crossings
    are located by linear interpolation between samples.
    """
    import scipy.signal as ss

    sos = check_sos(sos)
    dc = float(np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1)))
    if not np.isfinite(dc) or dc == 0:
        raise ValueError("the filter has no finite non-zero DC gain")
    n = 1024
    while True:
        y = ss.sosfilt(sos, np.ones(n)) / dc
        above90 = np.nonzero(y >= 0.9)[0]
        settled = above90.size and np.all(np.abs(y[-n // 4:] - 1.0) < 0.02)
        if settled or n >= 2**22:
            break
        n *= 4
    above10 = np.nonzero(y >= 0.1)[0]
    if not above90.size:
        raise ValueError("the step response never reaches 90 %")

    def crossing(level, idx):
        k = int(idx[0])
        if k == 0:
            return 0.0
        return (k - 1) + (level - y[k - 1]) / (y[k] - y[k - 1])

    return (crossing(0.9, above90) - crossing(0.1, above10)) / fs_hz
