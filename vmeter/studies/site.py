"""Site assessment: how much would this floor corrupt the reading of these designs?

For a measured floor spectrum (a recording or a PSD CSV) and one or more designs:
the floor's VC class, and per design S, σ_Δφ (Eq 16), the flow error σ_Δφ/S and the
frequencies that dominate it, read off the cumulative mean square
``σ²(f) = ∫₀^f |T_Δφ,a0|²·Φ dν``: the frequencies where it reaches 5 %, 50 % and 95 % of its
total, the frequency of the largest contribution density, and the one-third-octave bands with
the largest shares.  With an isolator (``mount``) each design is also assessed on it.
"""

from __future__ import annotations

import numpy as np

from dsp.octave import third_octave_bands
from vmeter.assessment.findings import Finding
from vmeter.errors import InputDataError
from vmeter.floor import classify_psd
from vmeter.studies.floor_spectra import Spectrum


def dominant_frequencies(f_hz, cumulative_rms, n_bands: int = 3) -> dict:
    """Where the error builds up, from a cumulative RMS curve on ``f_hz``.

    Returns
    -------
    dict
        ``f05_hz``, ``f50_hz``, ``f95_hz`` (quantiles of the mean square), ``peak_hz`` (largest
        d(σ²)/df) and ``bands``: the ``n_bands`` one-third-octave bands with the largest share,
        as ``[{"centre_hz", "share"}]``.
    """
    f = np.asarray(f_hz, dtype=float)
    c2 = np.asarray(cumulative_rms, dtype=float) ** 2
    total = c2[-1]
    out = {"f05_hz": np.nan, "f50_hz": np.nan, "f95_hz": np.nan, "peak_hz": np.nan, "bands": []}
    if not total > 0:
        return out
    q = c2 / total
    for name, level in (("f05_hz", 0.05), ("f50_hz", 0.5), ("f95_hz", 0.95)):
        i = int(np.searchsorted(q, level))
        i = min(max(i, 1), f.size - 1)
        # linear interpolation of the crossing within the segment
        a, b = q[i - 1], q[i]
        out[name] = float(f[i - 1] + (level - a) / (b - a) * (f[i] - f[i - 1])) if b > a else float(f[i])
    dens = np.diff(c2) / np.diff(f)
    k = int(np.argmax(dens))
    out["peak_hz"] = float(0.5 * (f[k] + f[k + 1]))
    fpos = f[f > 0]
    bands = third_octave_bands(max(fpos.min(), 0.1), f.max())
    share = np.interp(bands.upper_hz, f, c2) - np.interp(bands.lower_hz, f, c2)
    order = np.argsort(share)[::-1][:n_bands]
    out["bands"] = [{"centre_hz": float(bands.nominal_hz[i]), "share": float(share[i] / total)}
                    for i in order if share[i] > 0]
    return out


def isolated(design, mount):
    """``design`` with its casing on ``mount`` in place of its own mount (its own ``[casing]``,
    else the default :class:`~vmeter.model.design.Casing`)."""
    import dataclasses

    from vmeter.model.design import Casing, validate

    d = dataclasses.replace(design, casing=design.casing or Casing(), mount=mount)
    validate(d)
    return d


def assess_site(spectrum: Spectrum, designs, axis: str = "ay", compensate: str = "off",
                youngs_error_rel: float = 0.0, mount=None) -> dict:
    """The floor's class and, per design, the predicted flow error and its dominant frequencies.

    A recording's spectrum (``spectrum.log``) goes through the one floor-log assessment
    (:func:`vmeter.assessment.floor_log.assess_design`): σ_Δφ and the flow error with their
    95 % intervals, or None with the reason when the log cannot tell; a PSD file or a
    criterion curve is taken as exact (no interval) but must cover each design's error band.

    Parameters
    ----------
    spectrum : Spectrum
        Acceleration PSD of the floor along ``axis``.
    designs : sequence of (label, Design)
    compensate : str
        ``"model"``: what the model compensation filter leaves (each design's own casing
        accelerometer, its model off by ``youngs_error_rel`` in Young's modulus); the dominant
        frequencies are then those of the disturbance's part (the accelerometer noise is white).
    mount : Mount, optional
        An isolator to weigh: each design's result then also holds ``isolated``, the same
        assessment of the design on this mount (:func:`isolated`), with its own warnings, and
        ``isolator`` (its corner frequency, damping ratio and the casing's mass).  Not with
        ``compensate``.

    Returns
    -------
    dict
        ``spectrum``, ``rms_m_s2`` (about the mean) and ``rms_ci95_m_s2``, ``mean_m_s2``,
        ``vc_class``, ``vc_margin``, ``designs`` (one dict each) and ``warnings`` (of the
        floor; each design has its own), findings as :class:`~vmeter.assessment.findings.Finding`.
    """
    from vmeter.assessment.floor_log import assess_design, assess_psd, floor_summary
    from vmeter.model import build_model

    warnings: list = []
    if spectrum.log is not None:
        fl = floor_summary(spectrum.log)
        warnings += fl["warnings"]
        vc, margin = fl["vc_class"], fl["vc_margin"]
        rms_ci, mean = fl["rms_ci95_m_s2"], fl["mean_m_s2"]
    else:
        rms_ci, mean = None, None
        try:
            vc, margin = classify_psd(spectrum.f_hz, spectrum.psd)
        except InputDataError as exc:  # a spectrum covering no whole 1–80 Hz band
            vc, margin = None, None
            warnings.append(Finding("bandwidth", f"no VC class: {exc}", ("vc_class",)))
    out = {"spectrum": spectrum.name, "axis": axis, "rms_m_s2": spectrum.rms,
           "rms_ci95_m_s2": rms_ci, "mean_m_s2": mean, "vc_class": vc,
           "vc_margin": margin if margin is None or np.isfinite(margin) else None,
           "compensate": compensate, "compensate_youngs_error": youngs_error_rel,
           "designs": [], "warnings": warnings}
    if mount is not None and compensate != "off":
        raise ValueError("an isolator (mount) is weighed without compensation")

    def one(model, label):
        if spectrum.log is not None:
            r = assess_design(spectrum.log, model, label=label)
        else:
            r = assess_psd(spectrum.f_hz, spectrum.psd, axis, model, label=label,
                           source=f"the spectrum {spectrum.name}")
        r.pop("cumulative")
        return r, r.pop("cumulative_grid")

    for label, design in designs:
        model = build_model(design)
        r, grid_cum = one(model, label)
        if mount is not None:
            d_iso = isolated(design, mount)
            iso, iso_grid = one(build_model(d_iso), label)
            if iso_grid is not None:
                iso.update(dominant_frequencies(*iso_grid))
            r["isolated"] = iso
            r["isolator"] = {"corner_hz": mount.corner_hz, "damping_ratio": mount.damping_ratio,
                             "casing_mass_kg": d_iso.casing.mass_kg,
                             "casing_inertia_kg_m2": list(d_iso.casing.inertia_kg_m2)}
        if compensate != "off" and r["sigma_dphi_rad"] is not None:
            from vmeter.frequency.compensated import compensated_cumulative_rms_on_grid

            grid, cum, noise = compensated_cumulative_rms_on_grid(
                model, spectrum.f_hz, spectrum.psd, axis, youngs_error_rel)
            grid_cum = (grid, cum)
            sig = float(np.hypot(cum[-1], noise))
            s = r["sensitivity_rad_s_kg"]
            r.update(sigma_dphi_rad=sig, sigma_dphi_ci95_rad=None, flow_error_kg_s=sig / s,
                     flow_error_g_h=sig / s * 3.6e6, flow_error_kg_s_ci95=None,
                     flow_error_g_h_ci95=None)
        r["f_act_hz"] = float(model.f_act_hz)
        fe = r["flow_error_kg_s"]
        r["full_scale_fraction"] = None if fe is None else fe / design.flow.nominal_max_kg_s
        if grid_cum is not None:
            # read off Eq 16's fine grid: where the error builds up does not depend on how
            # many points the PSD was given
            r.update(dominant_frequencies(*grid_cum))
        else:
            r.update({"f05_hz": None, "f50_hz": None, "f95_hz": None, "peak_hz": None,
                      "bands": []})
        out["designs"].append(r)
    return out
