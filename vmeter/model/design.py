"""Meter designs: frozen dataclasses loaded from TOML, validated with one clear line per error.

A design is everything that makes one meter: the tube (its path, size, material), the fluid and
flow, damping, where the actuator and sensors sit, the actuation amplitude, the model size and
the electronics (sample rate, demodulation low-pass).  SI units throughout.

The tube path is either an explicit polyline (``[tube] path_m = [[x, y, z], ...]``) or the
paper's tube-window (``[tube.window]``), built by :func:`window_path`.  Coordinates: the window
lies in the x–z plane, z up, the sensors measure along y (the casing direction a_y of the paper),
the twist axis is the z axis through the middle of the window.

A design may hold two tubes side by side (:class:`Pair`, ``[pair]``; or ``tube.count = 2`` with
``tube.spacing_m``; or two ``[[tubes]]`` tables for two different tubes): each tube's path is
the one given, shifted by half the spacing along ``actuator.direction`` (tube A forward, tube B
back), and the actuator and sensor points are given once, in the tube's own coordinates.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from vmeter.errors import DesignError

#: Fluids known by name: density in kg/m³.
FLUIDS = {"air": 1.2, "water": 998.0, "none": 0.0}
#: The densest fluid a design may name (mercury is 13 534 kg/m³).
MAX_FLUID_DENSITY_KG_M3 = 15_000.0
#: Sane magnitudes (a design outside them is a typo, and its arithmetic would overflow).
MAX_SIZE_M = 10.0            # any length or coordinate
MAX_ELEMENTS = 600           # FE elements along the tube (dense matrices of 6 DOFs per node)
MIN_POINT_SEPARATION_M = 1e-6
MODULUS_RANGE_PA = (1e5, 1e13)
SOLID_DENSITY_RANGE_KG_M3 = (1.0, 1e5)
MAX_MASS_FLOW_KG_S = 1e3
MAX_FS_HZ = 1e8


@dataclass(frozen=True)
class Window:
    """The paper's tube-window: two legs rising from the clamps, then a four-sided window.

    The legs rise ``leg_height_m`` at x = ±leg_gap_m/2, the bottom bar runs out to
    x = ±bottom_width_m/2, the sides rise ``height_m`` (leaning in when
    top_width_m < bottom_width_m) and the top bar closes the window.
    """

    leg_gap_m: float = 1.7e-3
    leg_height_m: float = 0.04580
    bottom_width_m: float = 0.04875
    top_width_m: float = 0.04620
    height_m: float = 0.04651


@dataclass(frozen=True)
class Tube:
    """The tube: a thin-walled circular pipe along ``path_m`` or the window, metres."""

    outer_diameter_m: float = 0.70e-3
    wall_m: float = 0.10e-3
    path_m: tuple[tuple[float, float, float], ...] | None = None
    window: Window | None = None
    bend_radius_m: float = 0.0
    element_length_m: float = 2.0e-3

    @property
    def inner_diameter_m(self) -> float:
        """Inner diameter, m: outer diameter less two walls."""
        return self.outer_diameter_m - 2.0 * self.wall_m


@dataclass(frozen=True)
class Material:
    """Isotropic, linear-elastic tube material (stainless steel by default), SI units."""

    youngs_modulus_pa: float = 193e9
    poisson_ratio: float = 0.29
    density_kg_m3: float = 8000.0

    @property
    def shear_modulus_pa(self) -> float:
        """Shear modulus G = E / (2(1 + ν)), Pa."""
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class Fluid:
    """The fluid in the tube: a name and its density, kg/m³."""

    name: str = "air"
    density_kg_m3: float = FLUIDS["air"]


@dataclass(frozen=True)
class Flow:
    """The mass flow through the tube, kg/s (Φ̇ of the paper)."""

    mass_flow_kg_s: float = 0.0
    #: Full scale of the meter; readings are specified above 1 % of it.
    nominal_max_kg_s: float = 1.0e-3


@dataclass(frozen=True)
class Damping:
    """Modal (proportional) damping of the reduced model (Eq 6)."""

    #: Modal damping ratio, one for all modes, or one per mode (the last repeats).
    ratio: tuple[float, ...] = (0.005,)

    def for_modes(self, n: int) -> np.ndarray:
        """Damping ratio of each of the first ``n`` modes (the last given ratio repeats)."""
        r = list(self.ratio) + [self.ratio[-1]] * max(0, n - len(self.ratio))
        return np.asarray(r[:n], dtype=float)


@dataclass(frozen=True)
class Actuator:
    """Two opposite forces between tube and casing (Eq 7): a moment about the twist axis."""

    points_m: tuple[tuple[float, float, float], ...] = ((0.015, 0.0, 0.09231), (-0.015, 0.0, 0.09231))
    direction: tuple[float, float, float] = (0.0, 1.0, 0.0)
    #: Set point of |y_act|, the actuation displacement amplitude held by the drive loop.
    amplitude_m: float = 70e-6


@dataclass(frozen=True)
class Sensors:
    """Two displacement sensors symmetric about the twist axis (Eq 8–9)."""

    points_m: tuple[tuple[float, float, float], ...] = ((0.020, 0.0, 0.09231), (-0.020, 0.0, 0.09231))
    direction: tuple[float, float, float] = (0.0, 1.0, 0.0)
    #: White noise density of each sensor, m/√Hz.
    noise_density_m_rthz: float = 5.4e-10
    #: Measuring range: readings saturate at ±range_m.
    range_m: float = 85e-6
    #: Characteristic s = x + k2·x² + k3·x³ of each sensor (x its true displacement), applied
    #: before the range clip: k2 in 1/m, k3 in 1/m².  Both 0: a linear sensor.
    quadratic_per_m: float = 0.0
    cubic_per_m2: float = 0.0

    def characteristic_deviation(self, x_m: float) -> float:
        """Relative deviation from linear, (s − x)/x = k2·x + k3·x², at a displacement."""
        return self.quadratic_per_m * x_m + self.cubic_per_m2 * x_m**2


#: Casing axes an accelerometer may measure (the columns of a0; ``vmeter.instrument.block.AXES``).
CASING_AXES = ("ax", "ay", "az", "rx", "ry", "rz")


@dataclass(frozen=True)
class Accelerometer:
    """A casing accelerometer for vibration compensation: a sensor model like the displacement
    sensors (what it measures of a0, its noise, bandwidth and gain error).

    The measured signal of each axis is ``(1 + gain_error)·LPF(a0_axis) + white noise``, with
    LPF a digital Butterworth low-pass of ``bandwidth_order`` at ``bandwidth_hz`` (none when
    ``bandwidth_hz`` is not given: full bandwidth).
    """

    #: Casing axes measured (names of :data:`CASING_AXES`).
    axes: tuple[str, ...] = ("ax", "ay", "az")
    #: White noise density of each axis, m/s²/√Hz (rad/s²/√Hz for rotations).
    noise_density_m_s2_rthz: float = 0.0
    #: −3 dB frequency of its low-pass, Hz; None: full bandwidth.
    bandwidth_hz: float | None = None
    bandwidth_order: int = 2
    #: Relative gain error (measured = (1 + gain_error) × true).
    gain_error: float = 0.0


@dataclass(frozen=True)
class Casing:
    """The casing as a rigid body: its mass and its moments of inertia about the model's
    reference point (``model.reference_point_m``), principal along x, y, z."""

    mass_kg: float = 1.0
    #: Moments of inertia about x, y and z through the reference point, kg·m².
    inertia_kg_m2: tuple[float, float, float] = (1e-3, 1e-3, 1e-3)


@dataclass(frozen=True)
class Mount:
    """The casing's mount on the floor: a spring and a damper on each casing axis, acting
    between the floor and the casing at the model's reference point.

    Given either as an isolator (``corner_hz`` and ``damping_ratio``: on each axis the
    stiffness ``m·(2π·f_c)²`` and damping ``2·ζ·m·2π·f_c``, m the casing's mass or moment of
    inertia on that axis) or per axis (``stiffness_n_m`` and ``damping_n_s_m`` for ax, ay, az;
    ``stiffness_n_m_rad`` and ``damping_n_m_s_rad`` for rx, ry, rz).  The axes in
    ``rigid_axes`` are held rigid: the casing follows the floor on them.
    """

    corner_hz: float | None = None
    damping_ratio: float = 0.05
    stiffness_n_m: tuple[float, float, float] | None = None
    damping_n_s_m: tuple[float, float, float] | None = None
    stiffness_n_m_rad: tuple[float, float, float] | None = None
    damping_n_m_s_rad: tuple[float, float, float] | None = None
    #: Casing axes on which the mount is rigid (names of :data:`CASING_AXES`).
    rigid_axes: tuple[str, ...] = ()

    def per_axis(self, casing: Casing) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness and damping on each casing axis [ax, ay, az, rx, ry, rz] (N/m, N·s/m on
        translations; N·m/rad, N·m·s/rad on rotations); ``inf`` stiffness on a rigid axis."""
        m = np.r_[[casing.mass_kg] * 3, casing.inertia_kg_m2]
        if self.corner_hz is not None:
            w = 2.0 * np.pi * self.corner_hz
            k, c = m * w**2, 2.0 * self.damping_ratio * m * w
        else:
            nan3 = (np.nan,) * 3
            k = np.r_[self.stiffness_n_m or nan3, self.stiffness_n_m_rad or nan3]
            c = np.r_[self.damping_n_s_m or nan3, self.damping_n_m_s_rad or nan3]
        rigid = [CASING_AXES.index(a) for a in self.rigid_axes]
        k, c = k.astype(float), c.astype(float)
        k[rigid], c[rigid] = np.inf, 0.0
        return k, c


@dataclass(frozen=True)
class Electronics:
    """Sampling and demodulation: full rate, output rate and the demodulation low-pass, Hz."""

    fs_hz: float = 10_000.0
    output_rate_hz: float = 100.0
    lpf_cutoff_hz: float = 5.0
    lpf_order: int = 4
    #: Notches after the low-pass, at baseband frequencies (Hz): a disturbance at f₃ ± f is
    #: demodulated to f, so a notch at |f_i − f₃| takes out what mode i leaks (none by default).
    lpf_notches_hz: tuple[float, ...] = ()
    #: Quality factor of every notch: centre frequency / −3 dB bandwidth.
    lpf_notch_q: float = 10.0


@dataclass(frozen=True)
class Model:
    """The reduced model: how many modes (Eq 5–6) and where casing rotations are taken about."""

    n_modes: int = 12
    #: Point about which the casing rotations of a0 are taken.
    reference_point_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Pair:
    """A second tube beside the first: a dual-tube meter.

    Both tubes are clamped at their ends to the inlet and outlet manifolds, which move with the
    casing (rigid) or on springs to it (flexible).  Tube A is the design's ``[tube]`` shifted by ``spacing_m / 2`` along
    ``actuator.direction`` (the drive direction, normal to the tube's plane), tube B is
    ``tube_b`` (a copy of ``[tube]`` when not given) shifted back by as much.  The flow splits
    by ``flow_fractions``; each actuator point pushes tube A and tube B with equal and opposite
    forces; each sensor reads tube A's displacement less tube B's at its point.  Brace bars
    (nodal plates) join the tubes at ``brace_bars_m``: positions along the tube from the inlet
    (a negative one counts back from the outlet), each a solid bar of the tube's material,
    ``brace_bar_diameter_m`` thick, from tube A's node there to tube B's.  Both manifolds are
    rigid and part of the casing, or (``manifold_stiffness_n_m`` and
    ``manifold_stiffness_n_m_rad``) each is a rigid body holding both tubes' ends, on springs to
    the casing.
    """

    #: Centre-to-centre distance of the two tubes along the drive direction, m.
    spacing_m: float = 0.01
    #: The second tube when it differs from ``[tube]`` (None: a copy of it).
    tube_b: Tube | None = None
    #: Share of the mass flow through tube A and tube B (they sum to 1).
    flow_fractions: tuple[float, ...] = (0.5, 0.5)
    #: Brace-bar positions along the tube, m from the inlet (negative: back from the outlet).
    brace_bars_m: tuple[float, ...] = ()
    brace_bar_diameter_m: float = 1.5e-3
    #: A point mass on tube B (a deposit, a mismatch), kg, at ``added_mass_at_m`` along it.
    added_mass_kg: float = 0.0
    added_mass_at_m: float = 0.0
    #: Flexible manifolds: each (inlet, outlet) a rigid body holding both tubes' ends, on
    #: springs to the casing along x, y, z (N/m) and about x, y, z (N·m/rad); None: rigid
    #: manifolds (the tubes' ends clamped to the casing).
    manifold_stiffness_n_m: tuple[float, ...] | None = None
    manifold_stiffness_n_m_rad: tuple[float, ...] | None = None
    #: Each manifold's mass, kg, and moments of inertia about x, y, z, kg·m².
    manifold_mass_kg: float = 0.0
    manifold_inertia_kg_m2: tuple[float, ...] = (0.0, 0.0, 0.0)

    @property
    def flexible_manifolds(self) -> bool:
        """True when the manifolds sit on springs (else they are rigid, part of the casing)."""
        return self.manifold_stiffness_n_m is not None

    def tube_b_or(self, tube: Tube) -> Tube:
        """Tube B: ``tube_b``, or ``tube`` (tube A) when the pair holds two equal tubes."""
        return tube if self.tube_b is None else self.tube_b


@dataclass(frozen=True)
class Design:
    """A whole meter design, one section per part; loaded from TOML (:func:`load_design`)."""

    name: str = "default"
    tube: Tube = field(default_factory=lambda: Tube(window=Window()))
    material: Material = field(default_factory=Material)
    fluid: Fluid = field(default_factory=Fluid)
    flow: Flow = field(default_factory=Flow)
    damping: Damping = field(default_factory=Damping)
    actuator: Actuator = field(default_factory=Actuator)
    sensors: Sensors = field(default_factory=Sensors)
    electronics: Electronics = field(default_factory=Electronics)
    model: Model = field(default_factory=Model)
    #: Casing accelerometer for vibration compensation (None: the meter has none).
    accelerometer: Accelerometer | None = None
    #: The casing as a rigid body (None: infinitely heavy).
    casing: Casing | None = None
    #: The casing's mount on the floor (None: rigid, the casing moves with the floor).
    mount: Mount | None = None
    #: A second tube (None: a single-tube meter).
    pair: Pair | None = None

    @property
    def n_tubes(self) -> int:
        """Number of tubes: 1, or 2 with a :class:`Pair`."""
        return 1 if self.pair is None else 2

    def path(self) -> np.ndarray:
        """The tube's centre line as an (n, 3) polyline, metres (tube A's, in its own plane)."""
        return tube_path(self.tube)

    def with_fluid(self, fluid: str | float) -> "Design":
        """A copy with another fluid, by name or by density in kg/m³, validated."""
        d = dataclasses.replace(self, fluid=parse_fluid(fluid))
        validate(d)
        return d

    def with_flow(self, mass_flow_kg_s: float) -> "Design":
        """A copy with another mass flow, kg/s, validated."""
        d = dataclasses.replace(
            self, flow=dataclasses.replace(self.flow, mass_flow_kg_s=float(mass_flow_kg_s))
        )
        validate(d)
        return d

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (the resolved configuration that gets recorded).

        A design without notches has no ``electronics.lpf_notches_hz`` key (nor
        ``lpf_notch_q`` at its default): it reads back the same and keeps the text of a file
        that never named them.
        """
        out = _strip_none(dataclasses.asdict(self))
        e = out["electronics"]
        if not self.electronics.lpf_notches_hz:
            e.pop("lpf_notches_hz", None)
            if self.electronics.lpf_notch_q == Electronics.lpf_notch_q:
                e.pop("lpf_notch_q", None)
        return out

    def to_toml(self) -> str:
        """TOML text that :func:`loads_design` reads back to an equal design."""
        return dumps_toml(self.to_dict())


def with_pair_mismatch(design: Design, wall_rel: float = 0.0, added_mass_kg: float = 0.0,
                       added_mass_at_m: float | None = None) -> Design:
    """A copy of a pair design whose tube B is tube A with its wall ``(1 + wall_rel)`` times as
    thick, and (with ``added_mass_kg`` > 0) a point mass on tube B, validated.

    Parameters
    ----------
    design : Design
        A dual-tube design (its own tube B, if any, is replaced).
    wall_rel : float
        Relative wall mismatch of tube B (0.01: 1 % thicker); 0 keeps the two tubes equal.
    added_mass_kg, added_mass_at_m : float
        The point mass on tube B and where along it, m from the inlet (default: the pair's
        ``added_mass_at_m``).

    Raises
    ------
    DesignError
        For a single-tube design, or a mismatch that makes an invalid tube.
    """
    if design.pair is None:
        raise DesignError("tube.count: a tube mismatch needs a dual-tube design")
    pr = design.pair
    tube_b = None
    if wall_rel != 0:
        tube_b = dataclasses.replace(design.tube, wall_m=design.tube.wall_m * (1.0 + float(wall_rel)))
    at = pr.added_mass_at_m if added_mass_at_m is None else float(added_mass_at_m)
    pair = dataclasses.replace(pr, tube_b=tube_b, added_mass_kg=float(added_mass_kg),
                               added_mass_at_m=at)
    d = dataclasses.replace(design, pair=pair)
    validate(d)
    return d


def single_tube_of(design: Design) -> Design:
    """Tube A of a pair as a single-tube meter (the same sensors, actuator and electronics, half
    the modes), carrying the whole flow: the reference a pair is compared with."""
    if design.pair is None:
        return design
    n = max(1, design.model.n_modes // 2)
    return dataclasses.replace(design, pair=None,
                               model=dataclasses.replace(design.model, n_modes=n))


def tube_path(tube: Tube) -> np.ndarray:
    """A tube's centre line as an (n, 3) polyline, metres: its ``path_m`` or its window."""
    if tube.path_m is not None:
        return np.asarray(tube.path_m, dtype=float)
    return window_path(tube.window or Window())


def path_length_m(path: np.ndarray) -> float:
    """Length of a polyline, m."""
    return float(np.sum(np.linalg.norm(np.diff(np.asarray(path, float), axis=0), axis=1)))


def point_at_length(path: np.ndarray, s_m: float) -> np.ndarray:
    """The point of a polyline at ``s_m`` along it from its start (negative: back from its end)."""
    path = np.asarray(path, float)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    total = float(np.sum(seg))
    s = s_m + total if s_m < 0 else s_m
    s = min(max(s, 0.0), total)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    i = int(min(np.searchsorted(cum, s, side="right") - 1, len(seg) - 1))
    return path[i] + (s - cum[i]) / seg[i] * (path[i + 1] - path[i])


def window_path(w: Window) -> np.ndarray:
    """Polyline of the tube-window, from clamp 1 to clamp 2 (flow direction)."""
    g, lh, wb, wt, h = w.leg_gap_m / 2, w.leg_height_m, w.bottom_width_m / 2, w.top_width_m / 2, w.height_m
    return np.array(
        [
            [-g, 0.0, 0.0],
            [-g, 0.0, lh],
            [-wb, 0.0, lh],
            [-wt, 0.0, lh + h],
            [wt, 0.0, lh + h],
            [wb, 0.0, lh],
            [g, 0.0, lh],
            [g, 0.0, 0.0],
        ]
    )


def parse_fluid(fluid: str | float | Fluid) -> Fluid:
    """A fluid by name ('air', 'water', 'none'), by density, or a numeric string."""
    if isinstance(fluid, Fluid):
        rho, name = fluid.density_kg_m3, fluid.name
    elif isinstance(fluid, (int, float)):
        rho, name = float(fluid), f"{float(fluid):g} kg/m3"
    else:
        key = str(fluid).strip().lower()
        if key in FLUIDS:
            rho, name = FLUIDS[key], key
        else:
            try:
                rho = float(key)
            except ValueError:
                raise DesignError(
                    f"fluid: unknown fluid {fluid!r} (use one of {', '.join(FLUIDS)} or a density in kg/m3)"
                ) from None
            name = f"{rho:g} kg/m3"
    if not math.isfinite(rho) or rho < 0:
        raise DesignError(f"fluid.density_kg_m3: must be >= 0, got {rho:g}")
    if rho > MAX_FLUID_DENSITY_KG_M3:
        raise DesignError(
            f"fluid.density_kg_m3: {rho:g} kg/m3 is denser than any plausible fluid (max {MAX_FLUID_DENSITY_KG_M3:g})"
        )
    return Fluid(name=name, density_kg_m3=rho)


# ---------------------------------------------------------------------------------------------
# Loading and validation

_SECTIONS = {
    "tube": Tube,
    "material": Material,
    "fluid": Fluid,
    "flow": Flow,
    "damping": Damping,
    "actuator": Actuator,
    "sensors": Sensors,
    "electronics": Electronics,
    "model": Model,
    "accelerometer": Accelerometer,
    "casing": Casing,
    "mount": Mount,
    "pair": Pair,
}


def default_design() -> Design:
    """The shipped design that looks like the paper's instrument."""
    text = resources.files("vmeter").joinpath("designs/default.toml").read_text()
    return loads_design(text, source="default.toml")


def dual_design() -> Design:
    """The shipped dual-tube design: two of the default tube-windows with brace bars."""
    text = resources.files("vmeter").joinpath("designs/dual.toml").read_text()
    return loads_design(text, source="dual.toml")


def load_design(path: str | Path | None) -> Design:
    """Read and validate a design TOML file (``None``: the default design)."""
    if path is None:
        return default_design()
    p = Path(path)
    if not p.is_file():
        raise DesignError(f"{p}: " + ("not a regular file" if p.exists() else "no such design file"))
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise DesignError(f"{p}: cannot read ({exc})") from None
    return loads_design(text, source=str(p))


def loads_design(text: str, source: str = "<design>") -> Design:
    """Parse and validate design TOML text; ``source`` names it in error messages."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{source}: not valid TOML ({exc})") from None
    try:
        design = _from_dict(raw)
        validate(design)
    except DesignError as exc:
        raise DesignError(f"{source}: {exc}") from None
    return design


def _from_dict(raw: dict[str, Any]) -> Design:
    kwargs: dict[str, Any] = {}
    count = spacing = None
    tubes = None
    for key, value in raw.items():
        if key == "name":
            kwargs["name"] = str(value)
            continue
        if key == "tubes":
            tubes = _tubes_from(value)
            continue
        if key not in _SECTIONS:
            raise DesignError(f"unknown key {key!r} (known: name, tubes, {', '.join(_SECTIONS)})")
        if not isinstance(value, dict):
            raise DesignError(f"{key}: must be a table")
        if key == "fluid":
            kwargs["fluid"] = _fluid_from(value)
        elif key == "tube":
            value = dict(value)
            count, spacing = value.pop("count", None), value.pop("spacing_m", None)
            kwargs["tube"] = _tube_from(value)
        elif key == "pair":
            kwargs["pair"] = _pair_from(value)
        else:
            kwargs[key] = _section(_SECTIONS[key], key, value)
    if tubes is not None:
        if "tube" in kwargs:
            raise DesignError("tubes: give either [tube] or [[tubes]], not both")
        kwargs["tube"] = tubes[0]
        if len(tubes) == 2:
            pair = kwargs.get("pair")
            if pair is None:
                raise DesignError("tubes: two tubes need [pair] with their spacing_m")
            if pair.tube_b is not None:
                raise DesignError("tubes: give the second tube as [[tubes]] or [pair.tube_b], "
                                  "not both")
            kwargs["pair"] = dataclasses.replace(pair, tube_b=tubes[1])
        elif "pair" in kwargs:
            raise DesignError("pair: one [[tubes]] table and a [pair]: give the second tube too")
    if count is not None:
        kwargs["pair"] = _count_pair(count, spacing, kwargs.get("pair"))
    elif spacing is not None:
        raise DesignError("tube.spacing_m: a spacing needs tube.count = 2")
    if "tube" not in kwargs:
        kwargs["tube"] = Tube(window=Window())
    return Design(**kwargs)


def _tubes_from(value: Any) -> list[Tube]:
    """``[[tubes]]``: one or two tube tables."""
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise DesignError("tubes: must be an array of tables ([[tubes]])")
    if not 1 <= len(value) <= 2:
        raise DesignError(f"tubes: a meter holds one or two tubes, got {len(value)}")
    out = []
    for i, v in enumerate(value):
        if "count" in v or "spacing_m" in v:
            raise DesignError(f"tubes[{i}]: count and spacing_m belong in [pair] with [[tubes]]")
        try:
            out.append(_tube_from(v))
        except DesignError as exc:
            raise DesignError(str(exc).replace("tube", f"tubes[{i}]", 1)) from None
    return out


def _count_pair(count: Any, spacing: Any, pair: "Pair | None") -> "Pair | None":
    """``tube.count`` (1 or 2) and ``tube.spacing_m``, as the design's :class:`Pair`."""
    if isinstance(count, bool) or not isinstance(count, int) or count not in (1, 2):
        raise DesignError(f"tube.count: must be 1 or 2, got {count!r}")
    if count == 1:
        if spacing is not None or pair is not None:
            raise DesignError("tube.count: 1 tube has no spacing_m and no [pair]")
        return None
    if pair is not None and pair.tube_b is not None:
        raise DesignError("tube.count: two equal tubes have no [pair.tube_b]; use [[tubes]] "
                          "for two different tubes")
    if spacing is None:
        if pair is None:
            raise DesignError("tube.spacing_m: two tubes need their spacing")
        return pair
    spacing = _number("tube.spacing_m", spacing)
    return dataclasses.replace(pair if pair is not None else Pair(), spacing_m=spacing)


def _pair_from(value: dict[str, Any]) -> "Pair":
    value = dict(value)
    tube_b = value.pop("tube_b", None)
    pair = _section(Pair, "pair", value)
    if tube_b is not None:
        if not isinstance(tube_b, dict):
            raise DesignError("pair.tube_b: must be a table")
        try:
            tb = _tube_from(tube_b)
        except DesignError as exc:
            raise DesignError(str(exc).replace("tube", "pair.tube_b", 1)) from None
        pair = dataclasses.replace(pair, tube_b=tb)
    return pair


def _fluid_from(value: dict[str, Any]) -> Fluid:
    unknown = set(value) - {"name", "density_kg_m3"}
    if unknown:
        raise DesignError(f"fluid.{sorted(unknown)[0]}: unknown key (known: name, density_kg_m3)")
    if "density_kg_m3" in value:
        rho = _number("fluid.density_kg_m3", value["density_kg_m3"])
        f = parse_fluid(rho)
        return Fluid(name=str(value.get("name", f.name)), density_kg_m3=f.density_kg_m3)
    return parse_fluid(value.get("name", "air"))


def _tube_from(value: dict[str, Any]) -> Tube:
    value = dict(value)
    window = value.pop("window", None)
    tube = _section(Tube, "tube", value)
    if window is not None:
        if not isinstance(window, dict):
            raise DesignError("tube.window: must be a table")
        if tube.path_m is not None:
            raise DesignError("tube: give either path_m or [tube.window], not both")
        tube = dataclasses.replace(tube, window=_section(Window, "tube.window", window))
    elif tube.path_m is None:
        tube = dataclasses.replace(tube, window=Window())
    return tube


def _section(cls, name: str, value: dict[str, Any]):
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, v in value.items():
        if key not in fields:
            raise DesignError(f"{name}.{key}: unknown key (known: {', '.join(fields)})")
        kwargs[key] = _coerce(f"{name}.{key}", fields[key], v)
    return cls(**kwargs)


def _coerce(key: str, f: dataclasses.Field, v: Any):
    t = str(f.type)
    if key.endswith("points_m") or key.endswith("path_m"):
        pts = _points(key, v)
        return pts
    if key.endswith(("direction", "reference_point_m")):
        pts = _points(key, [v])
        return pts[0]
    if key == "accelerometer.axes":
        if not isinstance(v, list) or not all(isinstance(a, str) for a in v):
            raise DesignError(f"{key}: must be a list of axis names ({', '.join(CASING_AXES)})")
        return tuple(v)
    if key == "mount.rigid_axes":
        if not isinstance(v, list) or not all(isinstance(a, str) for a in v):
            raise DesignError(f"{key}: must be a list of axis names ({', '.join(CASING_AXES)})")
        return tuple(v)
    if t.startswith("tuple[float, float, float]"):
        if not isinstance(v, list) or len(v) != 3:
            raise DesignError(f"{key}: must be a list of three numbers")
        return tuple(_number(key, x) for x in v)
    if key == "electronics.lpf_notches_hz":
        if not isinstance(v, list):
            raise DesignError(f"{key}: must be a list of frequencies in Hz (may be empty)")
        return tuple(_number(key, x) for x in v)
    if key == "damping.ratio":
        vals = v if isinstance(v, list) else [v]
        if not vals:
            raise DesignError(f"{key}: needs at least one value")
        return tuple(_number(key, x) for x in vals)
    if key in ("pair.flow_fractions", "pair.brace_bars_m", "pair.manifold_stiffness_n_m",
               "pair.manifold_stiffness_n_m_rad", "pair.manifold_inertia_kg_m2"):
        if not isinstance(v, list):
            raise DesignError(f"{key}: must be a list of numbers")
        return tuple(_number(key, x) for x in v)
    if "int" in t and "float" not in t:
        if isinstance(v, bool) or not isinstance(v, int):
            raise DesignError(f"{key}: must be an integer, got {v!r}")
        return int(v)
    if "float" in t:
        return _number(key, v)
    if "str" in t:
        return str(v)
    return v


def _number(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise DesignError(f"{key}: must be a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise DesignError(f"{key}: must be finite, got {v!r}")
    return x


def _points(key: str, v: Any) -> tuple[tuple[float, float, float], ...]:
    if not isinstance(v, list) or not all(isinstance(p, list) and len(p) == 3 for p in v):
        raise DesignError(f"{key}: must be a list of [x, y, z] points")
    return tuple(tuple(_number(key, c) for c in p) for p in v)


def validate(d: Design) -> None:
    """Raise :class:`DesignError` naming the first key that cannot describe a meter."""
    t = d.tube

    def positive(key, x):
        if not x > 0:
            raise DesignError(f"{key}: must be > 0, got {x:g}")

    def length(key, x, zero_ok=False):
        if not (x >= 0 if zero_ok else x > 0):
            raise DesignError(f"{key}: must be {'>=' if zero_ok else '>'} 0, got {x:g}")
        if x > MAX_SIZE_M:
            raise DesignError(f"{key}: {x:g} m is not a plausible size (max {MAX_SIZE_M:g} m)")

    def within(key, x, lo, hi, unit):
        if not lo <= x <= hi:
            raise DesignError(f"{key}: must be in [{lo:g}, {hi:g}] {unit}, got {x:g}")

    def coordinates(key, pts):
        a = np.asarray(pts, dtype=float)
        if np.any(np.abs(a) > MAX_SIZE_M):
            raise DesignError(f"{key}: coordinates must be within ±{MAX_SIZE_M:g} m")

    def unit_direction(key, v):
        a = np.asarray(v, dtype=float)
        if np.any(np.abs(a) > 1e6):
            raise DesignError(f"{key}: components must be within ±1e6 (a direction, scaled to 1)")
        if np.linalg.norm(a) < 1e-9:
            raise DesignError(f"{key}: must not be zero")

    def check_tube(prefix: str, t: Tube) -> np.ndarray:
        length(f"{prefix}.outer_diameter_m", t.outer_diameter_m)
        length(f"{prefix}.wall_m", t.wall_m)
        if t.wall_m >= t.outer_diameter_m / 2:
            raise DesignError(
                f"{prefix}.wall_m: wall {t.wall_m:g} m must be less than the outer radius {t.outer_diameter_m / 2:g} m"
            )
        ro, ri = t.outer_diameter_m / 2, t.inner_diameter_m / 2
        if not (ro**4 - ri**4) > 1e-9 * ro**4:
            raise DesignError(f"{prefix}.wall_m: a wall of {t.wall_m:g} m is too thin to carry "
                              f"a section (its area and stiffness round to nothing)")
        length(f"{prefix}.element_length_m", t.element_length_m)
        if t.element_length_m < MIN_POINT_SEPARATION_M:
            raise DesignError(f"{prefix}.element_length_m: {t.element_length_m:g} m is below "
                              f"{MIN_POINT_SEPARATION_M:g} m, too short for an element")
        length(f"{prefix}.bend_radius_m", t.bend_radius_m, zero_ok=True)
        if 0 < t.bend_radius_m < MIN_POINT_SEPARATION_M:
            raise DesignError(f"{prefix}.bend_radius_m: {t.bend_radius_m:g} m: give 0 (sharp "
                              f"corners) or at least {MIN_POINT_SEPARATION_M:g} m")
        if t.window is not None and t.path_m is None:
            w = t.window
            for name in ("leg_height_m", "bottom_width_m", "top_width_m", "height_m"):
                length(f"{prefix}.window.{name}", getattr(w, name))
            length(f"{prefix}.window.leg_gap_m", w.leg_gap_m, zero_ok=True)
            if w.leg_gap_m >= w.bottom_width_m:
                raise DesignError(f"{prefix}.window.leg_gap_m: must be less than bottom_width_m")
        path = tube_path(t)
        key = f"{prefix}.path_m" if t.path_m is not None else f"{prefix}.window"
        if path.shape[0] < 2:
            raise DesignError(f"{key}: needs at least two points")
        coordinates(key, path)
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        if np.any(seg < 1e-9):
            i = int(np.argmin(seg))
            raise DesignError(f"{key}: repeated point {i + 1} ({path[i].tolist()})")
        n_el = float(np.sum(np.ceil(seg / t.element_length_m)))
        if n_el > MAX_ELEMENTS:
            raise DesignError(f"{prefix}.element_length_m: {t.element_length_m:g} m makes {n_el:.3g} "
                              f"elements along the tube (max {MAX_ELEMENTS}); use longer elements")
        return path

    path = check_tube("tube", t)
    m = d.material
    within("material.youngs_modulus_pa", m.youngs_modulus_pa, *MODULUS_RANGE_PA, "Pa")
    within("material.density_kg_m3", m.density_kg_m3, *SOLID_DENSITY_RANGE_KG_M3, "kg/m3")
    if not -1.0 < m.poisson_ratio < 0.5:
        raise DesignError(f"material.poisson_ratio: must be in (-1, 0.5), got {m.poisson_ratio:g}")
    parse_fluid(d.fluid.density_kg_m3)
    positive("flow.nominal_max_kg_s", d.flow.nominal_max_kg_s)
    within("flow.nominal_max_kg_s", d.flow.nominal_max_kg_s, 0.0, MAX_MASS_FLOW_KG_S, "kg/s")
    within("flow.mass_flow_kg_s", d.flow.mass_flow_kg_s, -MAX_MASS_FLOW_KG_S, MAX_MASS_FLOW_KG_S,
           "kg/s")
    if d.flow.mass_flow_kg_s != 0 and d.fluid.density_kg_m3 <= 0:
        raise DesignError("flow.mass_flow_kg_s: a mass flow needs a fluid with a density > 0")
    for z in d.damping.ratio:
        if not 0 < z < 1:
            raise DesignError(f"damping.ratio: each ratio must be in (0, 1), got {z:g}")
    for name, part in (("actuator", d.actuator), ("sensors", d.sensors)):
        if len(part.points_m) != 2:
            raise DesignError(f"{name}.points_m: needs exactly two points")
        coordinates(f"{name}.points_m", part.points_m)
        gap = float(np.linalg.norm(np.subtract(*part.points_m)))
        if gap < MIN_POINT_SEPARATION_M:
            raise DesignError(f"{name}.points_m: the two points coincide ({gap:.3g} m apart); "
                              f"they must be two distinct points on the tube")
        for i, p in enumerate(part.points_m):
            dist = distance_to_path(path, np.asarray(p))
            if dist > max(1e-6, 0.5 * t.outer_diameter_m):
                raise DesignError(
                    f"{name}.points_m: point {i + 1} {list(p)} is not on the tube ({dist * 1e3:.3g} mm away)"
                )
        unit_direction(f"{name}.direction", part.direction)
    length("actuator.amplitude_m", d.actuator.amplitude_m)
    length("sensors.range_m", d.sensors.range_m)
    within("sensors.noise_density_m_rthz", d.sensors.noise_density_m_rthz, 0.0, 1.0, "m/sqrt(Hz)")
    if d.actuator.amplitude_m >= d.sensors.range_m:
        raise DesignError("actuator.amplitude_m: must be below sensors.range_m")
    _check_characteristic(d.sensors)
    e = d.electronics
    within("electronics.fs_hz", e.fs_hz, 1.0, MAX_FS_HZ, "Hz")
    positive("electronics.output_rate_hz", e.output_rate_hz)
    positive("electronics.lpf_cutoff_hz", e.lpf_cutoff_hz)
    if abs(1e9 / e.fs_hz - round(1e9 / e.fs_hz)) > 1e-6:
        raise DesignError("electronics.fs_hz: the sample interval must be a whole number of nanoseconds")
    ratio = e.fs_hz / e.output_rate_hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise DesignError("electronics.output_rate_hz: must divide fs_hz by a whole number")
    if e.lpf_cutoff_hz >= e.output_rate_hz / 2:
        raise DesignError("electronics.lpf_cutoff_hz: must be below half the output rate")
    if not 1 <= e.lpf_order <= 12:
        raise DesignError(f"electronics.lpf_order: must be 1..12, got {e.lpf_order}")
    if not (math.isfinite(e.lpf_notch_q) and e.lpf_notch_q > 0):
        raise DesignError(f"electronics.lpf_notch_q: must be a finite number > 0, got {e.lpf_notch_q!r}")
    for f in e.lpf_notches_hz:
        if not (math.isfinite(f) and 0 < f < e.fs_hz / 2):
            raise DesignError(f"electronics.lpf_notches_hz: each must be in (0, fs_hz/2) = "
                              f"(0, {e.fs_hz / 2:g}) Hz, got {f!r}")
    if not 1 <= d.model.n_modes <= 60:
        raise DesignError(f"model.n_modes: must be 1..60, got {d.model.n_modes}")
    coordinates("model.reference_point_m", d.model.reference_point_m)
    if d.accelerometer is not None:
        _validate_accelerometer(d.accelerometer, e.fs_hz)
    if d.casing is not None:
        _validate_casing(d.casing)
    if d.mount is not None:
        if d.casing is None:
            raise DesignError("mount: needs a [casing] (its mass_kg and inertia_kg_m2)")
        _validate_mount(d.mount)
    if d.pair is not None:
        _validate_pair(d, path, check_tube)


#: Largest casing mass and moment of inertia a design may give (a larger one is a typo).
MAX_CASING_MASS_KG = 1e15
MAX_CASING_INERTIA_KG_M2 = 1e15
#: Highest mount corner frequency, Hz.
MAX_MOUNT_CORNER_HZ = 1e6


def _validate_casing(c: Casing) -> None:
    if not 0 < c.mass_kg <= MAX_CASING_MASS_KG:
        raise DesignError(f"casing.mass_kg: must be in (0, {MAX_CASING_MASS_KG:g}] kg, got {c.mass_kg:g}")
    for i in c.inertia_kg_m2:
        if not 0 < i <= MAX_CASING_INERTIA_KG_M2:
            raise DesignError(f"casing.inertia_kg_m2: each must be in (0, {MAX_CASING_INERTIA_KG_M2:g}] "
                              f"kg·m², got {i:g}")


def _validate_mount(m: Mount) -> None:
    for ax in m.rigid_axes:
        if ax not in CASING_AXES:
            raise DesignError(f"mount.rigid_axes: unknown axis {ax!r} (use {', '.join(CASING_AXES)})")
    if len(set(m.rigid_axes)) != len(m.rigid_axes):
        raise DesignError("mount.rigid_axes: an axis is listed twice")
    per_axis = {"stiffness_n_m": m.stiffness_n_m, "damping_n_s_m": m.damping_n_s_m,
                "stiffness_n_m_rad": m.stiffness_n_m_rad, "damping_n_m_s_rad": m.damping_n_m_s_rad}
    if m.corner_hz is not None:
        given = [k for k, v in per_axis.items() if v is not None]
        if given:
            raise DesignError(f"mount.{given[0]}: give either corner_hz (with damping_ratio) or the "
                              "per-axis stiffness and damping, not both")
        if not 0 < m.corner_hz <= MAX_MOUNT_CORNER_HZ:
            raise DesignError(f"mount.corner_hz: must be in (0, {MAX_MOUNT_CORNER_HZ:g}] Hz, got {m.corner_hz:g}")
        if not 0 < m.damping_ratio <= 10:
            raise DesignError(f"mount.damping_ratio: must be in (0, 10], got {m.damping_ratio:g}")
        return
    groups = (("stiffness_n_m", "damping_n_s_m", CASING_AXES[:3]),
              ("stiffness_n_m_rad", "damping_n_m_s_rad", CASING_AXES[3:]))
    for k_key, c_key, axes in groups:
        if all(a in m.rigid_axes for a in axes):
            continue
        for key in (k_key, c_key):
            if per_axis[key] is None:
                free = ", ".join(a for a in axes if a not in m.rigid_axes)
                raise DesignError(f"mount.{key}: needed for the axes {free} (or give corner_hz, or "
                                  "list the axes in rigid_axes)")
        for j, a in enumerate(axes):
            if a in m.rigid_axes:
                continue
            k, c = per_axis[k_key][j], per_axis[c_key][j]
            if not k > 0:
                raise DesignError(f"mount.{k_key}: must be > 0 on {a}, got {k:g}")
            if not c > 0:
                raise DesignError(f"mount.{c_key}: must be > 0 on {a}, got {c:g}")


def _validate_pair(d: Design, path_a: np.ndarray, check_tube) -> None:
    """The checks a :class:`Pair` adds: tube B as a tube, the points on it, the spacing, the
    flow split, the brace bars and the added mass."""
    pr = d.pair
    tb = pr.tube_b_or(d.tube)
    path_b = path_a if pr.tube_b is None else check_tube("pair.tube_b", tb)
    for name, part in (("actuator", d.actuator), ("sensors", d.sensors)):
        for i, p in enumerate(part.points_m):
            dist = distance_to_path(path_b, np.asarray(p))
            if dist > max(1e-6, 0.5 * tb.outer_diameter_m):
                raise DesignError(f"{name}.points_m: point {i + 1} {list(p)} is not on tube B "
                                  f"({dist * 1e3:.3g} mm away)")
    gap = 0.5 * (d.tube.outer_diameter_m + tb.outer_diameter_m)
    if not gap < pr.spacing_m <= MAX_SIZE_M:
        raise DesignError(f"pair.spacing_m: must be above the tubes' outer diameter ({gap:g} m) "
                          f"and at most {MAX_SIZE_M:g} m, got {pr.spacing_m:g}")
    ff = pr.flow_fractions
    if len(ff) != 2 or any(not 0.0 <= f <= 1.0 for f in ff) or abs(sum(ff) - 1.0) > 1e-9:
        raise DesignError(f"pair.flow_fractions: two shares in [0, 1] that sum to 1, got {list(ff)}")
    if not 0 < pr.brace_bar_diameter_m <= MAX_SIZE_M:
        raise DesignError(f"pair.brace_bar_diameter_m: must be in (0, {MAX_SIZE_M:g}] m, "
                          f"got {pr.brace_bar_diameter_m:g}")
    short = min(path_length_m(path_a), path_length_m(path_b))
    for s in pr.brace_bars_m:
        if not 0 < abs(s) < short:
            raise DesignError(f"pair.brace_bars_m: {s:g} m is not along the tube (0 < |s| < "
                              f"{short:.4g} m; negative counts back from the outlet)")
    if not 0 <= pr.added_mass_kg <= 1e3:
        raise DesignError(f"pair.added_mass_kg: must be in [0, 1000] kg, got {pr.added_mass_kg:g}")
    if pr.added_mass_kg > 0 and not 0 < abs(pr.added_mass_at_m) < path_length_m(path_b):
        raise DesignError(f"pair.added_mass_at_m: {pr.added_mass_at_m:g} m is not along tube B")
    ks, kr = pr.manifold_stiffness_n_m, pr.manifold_stiffness_n_m_rad
    if (ks is None) != (kr is None):
        raise DesignError("pair.manifold_stiffness_n_m: flexible manifolds need both "
                          "manifold_stiffness_n_m and manifold_stiffness_n_m_rad")
    for key, vals in (("manifold_stiffness_n_m", ks), ("manifold_stiffness_n_m_rad", kr)):
        if vals is not None and (len(vals) != 3 or any(not 0 < v <= 1e15 for v in vals)):
            raise DesignError(f"pair.{key}: three stiffnesses (x, y, z) in (0, 1e15], got {list(vals)}")
    if not 0 <= pr.manifold_mass_kg <= 1e3:
        raise DesignError(f"pair.manifold_mass_kg: must be in [0, 1000] kg, got {pr.manifold_mass_kg:g}")
    mi = pr.manifold_inertia_kg_m2
    if len(mi) != 3 or any(not 0 <= v <= 1e3 for v in mi):
        raise DesignError(f"pair.manifold_inertia_kg_m2: three values in [0, 1000], got {list(mi)}")
    if ks is not None and (pr.manifold_mass_kg <= 0 or min(mi) <= 0):
        # a massless body on stiff springs puts modes at ~1e10 Hz beside the tube's: the
        # eigen-solution cannot hold both
        raise DesignError("pair.manifold_mass_kg: flexible manifolds need a mass > 0 and "
                          "manifold_inertia_kg_m2 > 0 on every axis")


def _validate_accelerometer(a: Accelerometer, fs_hz: float) -> None:
    if not a.axes:
        raise DesignError("accelerometer.axes: needs at least one axis")
    for ax in a.axes:
        if ax not in CASING_AXES:
            raise DesignError(f"accelerometer.axes: unknown axis {ax!r} (use {', '.join(CASING_AXES)})")
    if len(set(a.axes)) != len(a.axes):
        raise DesignError("accelerometer.axes: an axis is listed twice")
    if not (math.isfinite(a.noise_density_m_s2_rthz) and a.noise_density_m_s2_rthz >= 0):
        raise DesignError(f"accelerometer.noise_density_m_s2_rthz: must be >= 0, got {a.noise_density_m_s2_rthz:g}")
    if a.bandwidth_hz is not None and not 0 < a.bandwidth_hz < fs_hz / 2:
        raise DesignError(f"accelerometer.bandwidth_hz: must be in (0, fs/2 = {fs_hz / 2:g}) Hz, got {a.bandwidth_hz:g}")
    if not 1 <= a.bandwidth_order <= 8:
        raise DesignError(f"accelerometer.bandwidth_order: must be 1..8, got {a.bandwidth_order}")
    if not -0.5 < a.gain_error < 0.5:
        raise DesignError(f"accelerometer.gain_error: must be in (-0.5, 0.5), got {a.gain_error:g}")


def _check_characteristic(s) -> None:
    """The characteristic must rise over the whole range: ds/dx = 1 + 2·k2·x + 3·k3·x² > 0."""
    k2, k3, r = s.quadratic_per_m, s.cubic_per_m2, s.range_m
    x = np.linspace(-r, r, 201)
    if k3 != 0:
        x = np.append(x, np.clip(-k2 / (3 * k3), -r, r))  # the slope's extremum
    if np.min(1 + 2 * k2 * x + 3 * k3 * x**2) <= 0:
        raise DesignError(
            f"sensors.quadratic_per_m, sensors.cubic_per_m2: the characteristic "
            f"s = x + {k2:g}·x² + {k3:g}·x³ is not monotonic within ±range_m ({r:g} m)"
        )


def distance_to_path(path: np.ndarray, p: np.ndarray) -> float:
    """Shortest distance from point ``p`` to the polyline ``path``."""
    a, b = path[:-1], path[1:]
    ab = b - a
    s = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    closest = a + s[:, None] * ab
    return float(np.min(np.linalg.norm(p - closest, axis=1)))


def _strip_none(x):
    if isinstance(x, dict):
        return {k: _strip_none(v) for k, v in x.items() if v is not None}
    if isinstance(x, (list, tuple)):
        return [_strip_none(v) for v in x]
    return x


def dumps_toml(d: dict[str, Any]) -> str:
    """TOML text of plain data (tables, numbers, strings, booleans, lists), by :mod:`tomli_w`.

    Raises
    ------
    TypeError
        For a value TOML cannot hold (``None``, an object).
    """
    return tomli_w.dumps(d)
