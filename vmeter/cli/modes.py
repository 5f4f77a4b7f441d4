"""``vmeter modes``: natural frequencies and roles of the modes (Fig 4) and the sensitivity S
(Eq 12)."""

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
    if args.json:
        _model.print_json(out)
        return 0
    print(f"design: {out['design']}   fluid: {out['fluid']} ({out['fluid_density_kg_m3']:g} kg/m3)   "
          f"flow: {flow:g} kg/s")
    print(f"{'mode':>4}  {'f [Hz]':>10}  {'f(0) [Hz]':>10}  {'shift':>9}  {'zeta':>9}  "
          f"{'plane':<13} {'symmetry':<14} role")
    for m in modes:
        shift = m["frequency_hz"] / m["frequency_zero_flow_hz"] - 1
        print(f"{m['index']:>4}  {m['frequency_hz']:10.4f}  {m['frequency_zero_flow_hz']:10.4f}  "
              f"{shift:9.2e}  {m['damping_ratio']:9.2e}  {m['plane']:<13} {m['symmetry']:<14} {m['role']}")
    if onset is not None:
        verb = "diverges (static buckling)" if onset.kind == "divergence" else "flutters"
        print(f"unstable: the tube {verb} at {abs(onset.mass_flow_kg_s):.6g} kg/s "
              f"(u = v·L·sqrt(m_f/EI) = {onset.velocity_u:.4f}, mode {onset.mode}), below the "
              f"{abs(flow):g} kg/s asked for; no drive frequency or sensitivity there")
        return 0
    print(f"actuation frequency: {f_act:.3f} Hz")
    print("sensitivity S (Eq 12): " + ("n/a (no fluid)" if s is None else f"{s:.4g} rad·s/kg"))
    return 0
