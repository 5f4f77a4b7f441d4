"""``vmeter modes``: natural frequencies and roles of the modes (Fig 4) and the sensitivity S
(Eq 12).  For a dual-tube design also how the tubes move in each mode (in-phase, anti-phase),
what the relative sensors reject of each casing axis against the single tube, and how fast a
wall mismatch between the tubes lets a_y back in."""

from __future__ import annotations

from vmeter.cli import _model


def register(subparsers) -> None:
    """Add ``vmeter modes`` to the command parsers."""
    p = subparsers.add_parser("modes", help="natural frequencies, mode roles and the sensitivity S (Eq 12)")
    _model.common_flags(p)
    p.set_defaults(func=cmd_modes)


def cmd_modes(args) -> int:
    """``vmeter modes``: natural frequencies, mode roles and S (Eq 12)."""
    from vmeter.frequency import transfer
    model, flow = _model.model_from_args(args)
    at = transfer.modes_at_flow(model, flow)  # eigenvalues of Eq 10 at Φ, followed from Φ = 0
    onset = at.onset
    s = None if onset is not None else _model.sensitivity(model, flow)
    f_act = None if onset is not None else transfer.actuation_frequency_hz(model, flow)
    modes = []
    for m, f, f0, z in zip(model.modes, at.frequency_hz, at.frequency_zero_flow_hz, at.damping_ratio):
        modes.append(m.as_dict() | {"frequency_hz": float(f), "frequency_zero_flow_hz": float(f0),
                                    "damping_ratio": float(z)})
    stability = None
    if onset is not None:
        stability = {"kind": onset.kind, "onset_mass_flow_kg_s": abs(onset.mass_flow_kg_s),
                     "mode": onset.mode, "onset_velocity_u": onset.velocity_u}
    out = _model.header(model, flow) | {
        "modes": modes,
        "actuation_mode": model.act_mode + 1,
        "actuation_frequency_hz": f_act,
        "sensitivity_rad_s_kg": s,
        "stability": stability,
    }
    if model.design.pair is not None and onset is None:
        out["pair"] = _pair_report(model, flow)
    if args.json:
        _model.print_json(out)
        return 0
    print(f"design: {out['design']}   fluid: {out['fluid']} ({out['fluid_density_kg_m3']:g} kg/m3)   "
          f"flow: {flow:g} kg/s")
    pair = model.design.pair is not None
    print(f"{'mode':>4}  {'f [Hz]':>10}  {'f(0) [Hz]':>10}  {'shift':>9}  {'zeta':>9}  "
          f"{'plane':<13} {'symmetry':<14} " + (f"{'tubes':<11} " if pair else "") + "role")
    for m in modes:
        shift = m["frequency_hz"] / m["frequency_zero_flow_hz"] - 1
        tubes = f"{m.get('tubes', ''):<11} " if pair else ""
        print(f"{m['index']:>4}  {m['frequency_hz']:10.4f}  {m['frequency_zero_flow_hz']:10.4f}  "
              f"{shift:9.2e}  {m['damping_ratio']:9.2e}  {m['plane']:<13} {m['symmetry']:<14} "
              f"{tubes}{m['role']}")
    if onset is not None:
        verb = "diverges (static buckling)" if onset.kind == "divergence" else "flutters"
        print(f"unstable: the tube {verb} at {abs(onset.mass_flow_kg_s):.6g} kg/s "
              f"(u = v·L·sqrt(m_f/EI) = {onset.velocity_u:.4f}, mode {onset.mode}), below the "
              f"{abs(flow):g} kg/s asked for; no drive frequency or sensitivity there")
        return 0
    print(f"actuation frequency: {f_act:.3f} Hz")
    print("sensitivity S (Eq 12): " + ("n/a (no fluid)" if s is None else f"{s:.4g} rad·s/kg"))
    if pair:
        _print_pair(out["pair"])
    return 0


def _pair_report(model, flow) -> dict:
    """The dual-tube lines: S against the single tube, each axis's rejection, the mismatch
    slope."""
    from vmeter.experiments import dual_tube
    from vmeter.model.design import single_tube_of

    d = model.design
    single = _model.cached(single_tube_of(d))
    s_single = _model.sensitivity(single, flow)
    rows = dual_tube.axis_rejection(d, model=model, single_model=single, mass_flow_kg_s=flow)
    return {
        "single_tube_sensitivity_rad_s_kg": s_single,
        "axes": [r.as_dict() for r in rows],
        "wall_mismatch": dual_tube.SLOPE_WALL_REL,
        "wall_mismatch_slope_rad": dual_tube.wall_mismatch_slope(d.with_flow(flow)),
    }


def _print_pair(p: dict) -> None:
    if p["single_tube_sensitivity_rad_s_kg"] is not None:
        print(f"single tube (tube A alone, all the flow): S = "
              f"{p['single_tube_sensitivity_rad_s_kg']:.4g} rad·s/kg")
    print("casing axes, Eq 16 under Table 1 exp 4's spectrum (rad/s² for rotations); the last "
          "column against the single tube's a_y:")
    ay = next(r["single_rad"] for r in p["axes"] if r["axis"] == "ay")
    print(f"  {'axis':<4}  {'pair [rad]':>11}  {'single [rad]':>12}  {'pair/single':>11}  "
          f"{'pair/single ay':>14}")
    for r in p["axes"]:
        rel = r["pair_rad"] / ay if ay > 0 else float("nan")
        print(f"  {r['axis']:<4}  {r['pair_rad']:11.3e}  {r['single_rad']:12.3e}  "
              f"{r['ratio']:11.3e}  {rel:14.3e}")
    print(f"wall mismatch: tube B's wall +{100 * p['wall_mismatch']:g} % raises σΔφ under "
          f"exp 4 (a_y) at {p['wall_mismatch_slope_rad']:.4g} rad per unit mismatch")
