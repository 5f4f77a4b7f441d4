"""Frequency-domain estimate of what vibration compensation leaves (Eq 14 and 16 with a casing
accelerometer).  Layer: frequency-domain analysis (imports model, dsp, and :mod:`vmeter.frequency.transfer`).

The compensation subtracts the model's prediction of y_cor, made from the measured casing
acceleration, before demodulation.  Per casing axis the transmissibility of what remains is

    T_res(f) = 2/|y_act| · (H_true(f) − H_model(f)·H_acc(f)) · H_LPF(f − f₃)       (Eq 14)

with H_true and H_model the casing → y_cor responses of the meter's and the filter's model and
H_acc = (1 + gain error)·LPF_acc the accelerometer; an axis the accelerometer does not measure
keeps its T.  The accelerometer's white noise (density n_a on each measured axis) goes through the
filter alone:

    σ²_noise = Σ_axes n_a² ∫ |2/|y_act| · H_model(f) · H_LPF(f − f₃)|² df,

and σ_Δφ² = ∫ |T_res|²·PSD df + σ²_noise (Eq 16).
"""

from __future__ import annotations

import numpy as np
import scipy.integrate
import scipy.signal

from vmeter.frequency import transfer
from vmeter.frequency.demod_filter import demod_response
from vmeter.model.design import Accelerometer
from vmeter.model.modal import ReducedModel

#: Half-width of the band around f₃ over which the accelerometer noise is integrated (Hz):
#: the demodulator's low-pass is far down beyond it.
NOISE_BAND_HZ = 200.0


def accelerometer_response(acc: Accelerometer, f_hz, fs_hz: float) -> np.ndarray:
    """H_acc(f): (1 + gain error) × the accelerometer's digital low-pass (1 at full bandwidth)."""
    f = np.asarray(f_hz, dtype=float)
    h = np.full(f.shape, 1.0 + acc.gain_error, dtype=complex)
    if acc.bandwidth_hz is not None:
        sos = scipy.signal.butter(acc.bandwidth_order, acc.bandwidth_hz, fs=fs_hz, output="sos")
        _, hl = scipy.signal.sosfreqz(sos, worN=np.abs(f).ravel(), fs=fs_hz)
        h = h * hl.reshape(f.shape)
    return h


def _demod_weight(model: ReducedModel, f, mass_flow_kg_s: float) -> np.ndarray:
    e = model.design.electronics
    f3 = transfer.actuation_frequency_hz(model, mass_flow_kg_s)
    return demod_response(e, f - f3)


def check_rigid_mount(model: ReducedModel) -> None:
    """:class:`~vmeter.errors.DesignError` when the design's casing sits on a compliant mount:
    the accelerometer then measures the casing, not the floor, which this estimate does not model."""
    from vmeter.errors import DesignError
    from vmeter.model.mount import has_mount

    if has_mount(model.design):
        raise DesignError(f"design {model.design.name!r}: compensation is estimated for a rigidly "
                          "mounted casing only (drop [mount])")


def residual_transmissibility(model: ReducedModel, comp_model: ReducedModel, acc: Accelerometer,
                              f_hz, axis: str = "ay", mass_flow_kg_s: float = 0.0,
                              demod: bool = True) -> np.ndarray:
    """T_res of one casing axis after compensation, rad per unit acceleration (see the module);
    a rigidly mounted casing only (:func:`check_rigid_mount`)."""
    check_rigid_mount(model)
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    h = transfer.frequency_response(model, f, mass_flow_kg_s, "y_cor", axis)
    if axis in acc.axes:
        hm = transfer.frequency_response(comp_model, f, mass_flow_kg_s, "y_cor", axis)
        h = h - hm * accelerometer_response(acc, f, model.design.electronics.fs_hz)
    t = 2.0 / model.design.actuator.amplitude_m * h
    if demod:
        t = t * _demod_weight(model, f, mass_flow_kg_s)
    return t


def noise_sigma_dphi(model: ReducedModel, comp_model: ReducedModel, acc: Accelerometer,
                     mass_flow_kg_s: float = 0.0) -> float:
    """σ_Δφ from the accelerometer's white noise through the compensation filter, rad."""
    n_a = acc.noise_density_m_s2_rthz
    if n_a == 0:
        return 0.0
    f3 = transfer.actuation_frequency_hz(model, mass_flow_kg_s)
    fs = model.design.electronics.fs_hz
    f = np.linspace(max(f3 - NOISE_BAND_HZ, 0.0), min(f3 + NOISE_BAND_HZ, fs / 2), 4001)
    grid = transfer.integration_grid(comp_model, f, demod=True)
    w = _demod_weight(model, grid, mass_flow_kg_s)
    total = 0.0
    for axis in acc.axes:
        hm = transfer.frequency_response(comp_model, grid, mass_flow_kg_s, "y_cor", axis)
        g = np.abs(2.0 / model.design.actuator.amplitude_m * hm * w) ** 2
        total += n_a**2 * float(np.trapezoid(g, grid))
    return float(np.sqrt(total))


def compensated_sigma_dphi(model: ReducedModel, comp_model: ReducedModel, acc: Accelerometer,
                           f_hz, psd, axis: str = "ay", mass_flow_kg_s: float = 0.0) -> dict:
    """Eq 16 with compensation: what remains of σ_Δφ for an acceleration PSD along ``axis``.

    Returns
    -------
    dict
        ``sigma_uncompensated_rad`` (Eq 16 without compensation), ``sigma_path_rad`` (the
        disturbance through T_res), ``sigma_noise_rad`` (accelerometer noise),
        ``sigma_compensated_rad`` (both, in quadrature) and ``reduction_db``.
    """
    f = np.asarray(f_hz, dtype=float)
    p = np.asarray(psd, dtype=float)
    grid = transfer.integration_grid(model, f, demod=True)
    pg = np.interp(grid, f, p)
    t_res = residual_transmissibility(model, comp_model, acc, grid, axis, mass_flow_kg_s)
    path = float(np.sqrt(np.trapezoid(np.abs(t_res) ** 2 * pg, grid)))
    noise = noise_sigma_dphi(model, comp_model, acc, mass_flow_kg_s)
    unc = transfer.sigma_dphi(model, f, p, axis, True, mass_flow_kg_s)
    total = float(np.hypot(path, noise))
    return {"sigma_uncompensated_rad": unc, "sigma_path_rad": path, "sigma_noise_rad": noise,
            "sigma_compensated_rad": total,
            "reduction_db": (20 * np.log10(unc / total) if total > 0 else float("inf"))}


def compensation_models(model: ReducedModel, youngs_error_rel: float = 0.0):
    """(filter model, accelerometer) of a design's model compensation: its own model, or one
    built from the design with Young's modulus off by ``youngs_error_rel`` (a stated mismatch)."""
    import dataclasses

    from vmeter.errors import DesignError
    from vmeter.model.modal import build_model

    d = model.design
    if d.accelerometer is None:
        raise DesignError(f"design {d.name!r} has no [accelerometer]: compensation needs one")
    check_rigid_mount(model)
    if not youngs_error_rel:
        return model, d.accelerometer
    m = d.material
    wrong = dataclasses.replace(d, material=dataclasses.replace(
        m, youngs_modulus_pa=m.youngs_modulus_pa * (1.0 + youngs_error_rel)))
    return build_model(wrong), d.accelerometer


def compensated_cumulative_rms(model: ReducedModel, f_hz, psd, axis: str = "ay",
                               youngs_error_rel: float = 0.0,
                               mass_flow_kg_s: float = 0.0) -> tuple[np.ndarray, float]:
    """With model compensation: the running σ_Δφ(f) of the disturbance through T_res at the
    PSD's frequencies (as :func:`vmeter.frequency.transfer.cumulative_sigma_dphi`), and the accelerometer
    noise's σ_Δφ (white: not a function of the disturbance's frequency), rad."""
    grid, cum, noise = compensated_cumulative_rms_on_grid(model, f_hz, psd, axis,
                                                          youngs_error_rel, mass_flow_kg_s)
    return cum[np.searchsorted(grid, np.asarray(f_hz, dtype=float))], noise


def compensated_cumulative_rms_on_grid(model: ReducedModel, f_hz, psd, axis: str = "ay",
                                       youngs_error_rel: float = 0.0,
                                       mass_flow_kg_s: float = 0.0):
    """:func:`compensated_cumulative_rms` on the fine grid it is integrated on
    (:func:`vmeter.frequency.transfer.integration_grid`): ``(grid_hz, cumulative_rad,
    noise_rad)``."""
    comp_model, acc = compensation_models(model, youngs_error_rel)
    f = np.asarray(f_hz, dtype=float)
    p = np.asarray(psd, dtype=float)
    grid = transfer.integration_grid(model, f, demod=True)
    t2 = np.abs(residual_transmissibility(model, comp_model, acc, grid, axis, mass_flow_kg_s)) ** 2
    g = t2 * np.interp(grid, f, p)
    cum = scipy.integrate.cumulative_trapezoid(g, grid, initial=0.0)
    return grid, np.sqrt(cum), noise_sigma_dphi(model, comp_model, acc, mass_flow_kg_s)


def sigma_dphi_with(model: ReducedModel, f_hz, psd, axis: str = "ay", compensate: str = "off",
                    youngs_error_rel: float = 0.0, mass_flow_kg_s: float = 0.0) -> float:
    """σ_Δφ (Eq 16) of a design, without (``"off"``) or with ``"model"`` compensation: the one
    call the studies rank designs with."""
    if compensate == "off":
        return transfer.sigma_dphi(model, f_hz, psd, axis, True, mass_flow_kg_s)
    if compensate != "model":
        raise ValueError(f"compensate must be 'off' or 'model' in the frequency domain, got {compensate!r}")
    cum, noise = compensated_cumulative_rms(model, f_hz, psd, axis, youngs_error_rel, mass_flow_kg_s)
    return float(np.hypot(cum[-1], noise))
