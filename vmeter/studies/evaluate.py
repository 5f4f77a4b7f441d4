"""One study point: design overrides → model → modes, S (Eq 12), σ_Δφ (Eq 16) per spectrum.

This is the function that runs on the Dask workers; it is pure (same inputs, same row).

Validity (column ``valid``, reason in ``reason``):

* the overrides give a valid design (:func:`vmeter.model.design.validate`);
* the model has an actuation mode, it is the lowest out-of-plane antisymmetric (twist) mode —
  mode 3 of the paper's meter — and there is at least one Coriolis mode;
* a dual-tube design's in-phase modes (both tubes moving together,
  :attr:`~vmeter.model.modal.ModeInfo.tubes`) take no part in the two rules that follow: the
  actuator between the tubes and the relative sensors see them only through a mismatch, whose
  leak σ_Δφ (Eq 16) holds;
* **separation**: no other mode lies within ``f_act ± max(min_separation_hz, 2·lpf_cutoff_hz)``.
  The demodulator passes disturbances within ±lpf_cutoff of f_act straight into the reading
  (Fig 6), and a neighbouring mode inside twice that band would also pull the drive loop's lock;
  ``min_separation_hz`` (default 10 Hz) keeps the prediction away from near-degenerate designs
  whose modal ordering is fragile;
* S > 0.

Invalid points still carry whatever could be computed (modes, S, σ) so the table shows why.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

from vmeter.errors import DesignError
from vmeter.studies.spec import apply_overrides

#: Number of mode frequencies kept as columns f1_hz … fN_hz.
N_MODE_COLUMNS = 6


def result_columns(param_keys, spectrum_names) -> list[str]:
    """Column order of the results table."""
    cols = ["key", "run_id", *param_keys, "valid", "reason", "f_act_hz", "separation_hz",
            "nearest_mode", "sensitivity_rad_s_kg"]
    cols += [f"f{i}_hz" for i in range(1, N_MODE_COLUMNS + 1)]
    for name in spectrum_names:
        cols += [f"sigma_dphi_rad:{name}", f"sigma_dphi_ci95_lo_rad:{name}",
                 f"sigma_dphi_ci95_hi_rad:{name}", f"flow_error_kg_s:{name}",
                 f"warnings:{name}"]
    cols += ["compute_s", "pid"]
    return cols


def evaluate_design(design, spectra, axis: str = "ay", min_separation_hz: float = 10.0,
                    compensate: str = "off", youngs_error_rel: float = 0.0,
                    model=None) -> dict:
    """Modes, S, σ_Δφ and σ_Δφ/S for one design (no overrides, no bookkeeping).

    Parameters
    ----------
    design : Design
    spectra : sequence of (name, f_hz, psd) or (name, f_hz, psd, log)
        Acceleration PSDs along ``axis``; ``log`` (a
        :class:`~vmeter.assessment.floor_log.LogSpectrum`, or None) for a recording's, which
        then goes through the one floor-log assessment (σ_Δφ with its 95 % interval, or NaN
        when the log cannot tell; the codes in ``warnings:<name>``).
    compensate : str
        ``"model"``: σ_Δφ is what the model compensation filter leaves with the design's casing
        accelerometer (:func:`vmeter.frequency.compensated.sigma_dphi_with`), its model off by
        ``youngs_error_rel`` in Young's modulus.
    model : ReducedModel, optional
        The model of ``design`` (its ``design`` is ``design``) when the caller has it; built
        here otherwise.

    Returns
    -------
    dict
        ``valid``, ``reason``, ``f_act_hz``, ``separation_hz``, ``nearest_mode``,
        ``sensitivity_rad_s_kg``, ``f1_hz``…, ``sigma_dphi_rad:<name>``, its interval
        ``sigma_dphi_ci95_lo_rad:<name>``/``…_hi_rad:<name>``, ``flow_error_kg_s:<name>``
        and ``warnings:<name>`` (finding codes, ``;``-separated).
    """
    from vmeter.frequency.compensated import sigma_dphi_with
    from vmeter.frequency.transfer import sensitivity
    from vmeter.model import build_model

    row: dict = {}
    model = build_model(design) if model is None else model
    freqs = [m.frequency_hz for m in model.modes]
    for i in range(N_MODE_COLUMNS):
        row[f"f{i + 1}_hz"] = float(freqs[i]) if i < len(freqs) else math.nan
    reasons = []
    seen = [m for m in model.modes if m.tubes != "in-phase"]
    act = [m for m in model.modes if m.role == "actuation"]
    if not act:
        reasons.append("no actuation mode")
    if not any(m.role == "coriolis" for m in model.modes):
        reasons.append("no Coriolis mode")
    else:
        twist = [m for m in seen if m.plane == "out-of-plane" and m.symmetry == "antisymmetric"]
        if twist and twist[0].index != act[0].index:
            reasons.append(f"actuation mode is mode {act[0].index}, not the lowest twist mode {twist[0].index}")
    f_act = float(model.f_act_hz)
    row["f_act_hz"] = f_act
    others = [m for m in seen if m.role != "actuation"]
    if others:
        nearest = min(others, key=lambda m: abs(m.frequency_hz - f_act))
        sep = abs(nearest.frequency_hz - f_act)
        row["separation_hz"], row["nearest_mode"] = float(sep), int(nearest.index)
        need = max(min_separation_hz, 2.0 * design.electronics.lpf_cutoff_hz)
        if sep < need:
            reasons.append(f"mode {nearest.index} at {nearest.frequency_hz:.1f} Hz is within {need:g} Hz of f_act")
    else:
        row["separation_hz"], row["nearest_mode"] = math.inf, 0
    s = float(sensitivity(model))
    row["sensitivity_rad_s_kg"] = s
    if not s > 0:
        reasons.append(f"sensitivity {s:.3g} rad·s/kg is not > 0")
    for name, f, psd, *rest in spectra:
        log = rest[0] if rest else None
        lo = hi = math.nan
        codes: list[str] = []
        if compensate == "off":
            from vmeter.assessment.floor_log import assess_design, assess_psd

            r = (assess_design(log, model) if log is not None else
                 assess_psd(f, psd, axis, model, source=f"the spectrum {name}"))
            codes = sorted({w.code for w in r["warnings"]})
            sig = math.nan if r["sigma_dphi_rad"] is None else r["sigma_dphi_rad"]
            if r["sigma_dphi_ci95_rad"] is not None:
                lo, hi = r["sigma_dphi_ci95_rad"]
        else:
            sig = float(sigma_dphi_with(model, f, psd, axis, compensate, youngs_error_rel))
        row[f"sigma_dphi_rad:{name}"] = sig
        row[f"sigma_dphi_ci95_lo_rad:{name}"] = lo
        row[f"sigma_dphi_ci95_hi_rad:{name}"] = hi
        row[f"flow_error_kg_s:{name}"] = sig / abs(s) if s != 0 else math.inf
        row[f"warnings:{name}"] = ";".join(codes)
    row["valid"] = not reasons
    row["reason"] = "; ".join(reasons)
    return row


def evaluate_point(base, overrides: dict, spectra, axis: str = "ay",
                   min_separation_hz: float = 10.0, key: str = "", run_id: str = "",
                   log_path: str | None = None, compensate: str = "off",
                   youngs_error_rel: float = 0.0) -> dict:
    """One row of a study: :func:`evaluate_design` of the base design with ``overrides``.

    A design the overrides make invalid gives a row with ``valid=False`` and the reason.
    With ``log_path`` each call appends ``key run_id pid`` to that file (the compute log the
    resume tests read; workers on one machine share it).
    """
    t0 = time.perf_counter()
    if log_path:
        with open(log_path, "a") as fh:
            fh.write(f"{key} {run_id} {os.getpid()}\n")
    row = {"key": key, "run_id": run_id, **{k: float(v) for k, v in overrides.items()}}
    try:
        design = apply_overrides(base, overrides)
    except DesignError as exc:
        row.update(valid=False, reason=f"design: {exc}")
    else:
        try:
            row.update(evaluate_design(design, spectra, axis, min_separation_hz, compensate,
                                       youngs_error_rel))
        except (ValueError, np.linalg.LinAlgError, DesignError) as exc:
            row.update(valid=False, reason=f"model: {exc}")
    row["compute_s"] = time.perf_counter() - t0
    row["pid"] = os.getpid()
    return row
