"""What ``vmeter modes``, ``response`` and ``estimate`` share: the flags that pick a model
(``--design``, ``--fluid``, ``--flow``, ``--json``), the model they build, its sensitivity S
(Eq 12), the JSON header and output-path checks."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from vmeter.errors import InputDataError, VmeterError


def common_flags(p) -> None:
    """Add ``--design``, ``--fluid``, ``--flow`` and ``--json`` to the parser ``p``."""
    p.add_argument("--design", metavar="FILE", help="design TOML (default: the paper-like meter)")
    p.add_argument("--fluid", metavar="NAME|DENSITY", help="air, water, none or a density in kg/m3")
    p.add_argument("--flow", type=float, metavar="KG_S", help="mass flow, kg/s")
    p.add_argument("--json", action="store_true", help="machine-readable output")



def model_from_args(args):
    """(model, mass flow in kg/s) of the parsed ``--design``, ``--fluid`` and ``--flow``."""
    from vmeter.model import load_design  # (heavy: only when run)
    from vmeter.model.cache import cached_model
    design = load_design(args.design)
    if args.fluid is not None:
        design = design.with_fluid(args.fluid)
    if args.flow is not None:
        if not math.isfinite(args.flow):
            raise VmeterError(f"--flow: must be finite, got {args.flow}")
        design = design.with_flow(args.flow)
    flow = design.flow.mass_flow_kg_s
    if flow != 0 and design.fluid.density_kg_m3 <= 0:
        raise VmeterError(f"--flow: a mass flow of {flow:g} kg/s needs a fluid with density > 0 (fluid is {design.fluid.name})")
    try:
        model = cached_model(design)  # (bit for bit a fresh build; built and stored on a miss)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise VmeterError(f"{args.design or 'default design'}: cannot build the model ({exc})") from None
    from vmeter.frequency.design_check import check_design

    check_design(design, model)  # the check every command makes (as the meter does)
    return model, flow



def cached(design):
    """The model of another design (a pair's single tube), from the on-disk cache."""
    from vmeter.model.cache import cached_model

    try:
        return cached_model(design)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise VmeterError(f"{design.name}: cannot build the model ({exc})") from None


def sensitivity(model, flow):
    """S at the given flow (or 1 % of full scale); None when the tube holds no fluid."""
    from vmeter.frequency import transfer
    if model.fe.fluid_mass_per_m <= 0:
        return None
    try:
        return transfer.sensitivity(model, flow if flow else None)
    except ValueError as exc:
        raise VmeterError(f"sensitivity: {exc}") from None



def header(model, flow) -> dict:
    """The JSON fields every model command starts with."""
    d = model.design
    return {
        "design": d.name,
        "fluid": d.fluid.name,
        "fluid_density_kg_m3": d.fluid.density_kg_m3,
        "mass_flow_kg_s": flow,
    }



def print_json(obj) -> None:
    """``obj`` as indented JSON on stdout (no NaN: :func:`vmeter.files.dumps_json`)."""
    from vmeter.files import dumps_json

    sys.stdout.write(dumps_json(obj) + "\n")



def unit(axis: str) -> str:
    """The acceleration unit of a casing axis: m/s2 for a translation, rad/s2 for a rotation."""
    return "m/s2" if axis.startswith("a") else "rad/s2"



def check_output(path: str | None, flag: str, inputs) -> Path | None:
    """An output path whose directory exists and that is none of the input files."""
    if path is None:
        return None
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputDataError(f"{flag} {p}: directory {parent} does not exist")
    if p.is_dir():
        raise InputDataError(f"{flag} {p}: is a directory")
    for other in inputs:
        if other is not None and Path(other).exists() and p.exists() and p.resolve() == Path(other).resolve():
            raise InputDataError(f"{flag} {p}: would overwrite an input file")
    return p

