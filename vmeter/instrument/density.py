"""Fluid density from the drive frequency, and the drive-gain diagnostic.

A Coriolis transmitter reads density from the frequency at which its drive loop holds the tube:
with the fluid's mass spread along the tube like the tube's own, the actuation mode's shape does
not change with the fluid, its modal stiffness k₃ is fixed and its modal mass is
``m₃ = a + b·ρ``, so ``1/f₃² = 4π²·m₃/k₃`` is linear in ρ.  A two-point calibration on two known
fluids (air and water, as in the factory) fixes the line; the reading is then

    ρ = ρ_air + (ρ_water − ρ_air) · (1/f² − 1/f_air²) / (1/f_water² − 1/f_air²).

(The fluid does not add to the tube's rotary inertia in torsion, so the line is exact only to
about 1e-6 over 0–1500 kg/m³ on the default design.)

The drive gain — the actuator moment the amplitude loop needs to hold |y_act| — is the classic
diagnostic of the damping (gas bubbles, coating, a loose mounting raise it).  The calibration
also records the gain on both fluids; :class:`DriveGainAlarm` raises an event when the gain
leaves a band around the calibration value at the density being read.

The calibration constants come from the model (:func:`calibrate_density`, ``method="model"``:
the frequency where y_act lags the drive by 90°, which is exactly the drive loop's lock point)
or from short runs of the virtual meter itself on air and water (``method="meter"``, as a
factory calibration does it).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from vmeter.errors import InputDataError
from vmeter.frequency import transfer
from vmeter.model import cache
from vmeter.model.design import FLUIDS, Design, parse_fluid
from vmeter.model.modal import build_model

#: Calibration fluids (name, density kg/m³).
AIR = ("air", FLUIDS["air"])
WATER = ("water", FLUIDS["water"])


@dataclass(frozen=True)
class DensityCalibration:
    """Two-point calibration of density against the drive frequency.

    Attributes
    ----------
    rho_lo_kg_m3, rho_hi_kg_m3 : float
        Densities of the two calibration fluids (air, water).
    f_lo_hz, f_hi_hz : float
        Drive frequencies on them.
    gain_lo_nm, gain_hi_nm : float
        Drive gains (actuator moment amplitude) on them.
    method : str
        'model' or 'meter' (how the frequencies were found).
    """

    rho_lo_kg_m3: float
    rho_hi_kg_m3: float
    f_lo_hz: float
    f_hi_hz: float
    gain_lo_nm: float
    gain_hi_nm: float
    method: str = "model"

    def density_kg_m3(self, drive_freq_hz) -> np.ndarray:
        """Density read from drive frequencies (1/f² linear in ρ)."""
        f = np.asarray(drive_freq_hz, dtype=float)
        a, b = self.f_lo_hz**-2, self.f_hi_hz**-2
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (1.0 / (f * f) - a) / (b - a)
        return self.rho_lo_kg_m3 + (self.rho_hi_kg_m3 - self.rho_lo_kg_m3) * x

    def expected_gain_nm(self, density_kg_m3) -> np.ndarray:
        """The calibration's drive gain at a density (linear between the two points)."""
        x = (np.asarray(density_kg_m3, float) - self.rho_lo_kg_m3) / (self.rho_hi_kg_m3 - self.rho_lo_kg_m3)
        return self.gain_lo_nm + (self.gain_hi_nm - self.gain_lo_nm) * x

    def as_dict(self) -> dict:
        """Plain-data form of the calibration."""
        return dataclasses.asdict(self)


def _point_model(design: Design) -> tuple[float, float]:
    """(drive frequency, drive gain) of the model: the −90° point and the moment it needs there."""
    model = build_model(design)
    f = transfer.actuation_frequency_hz(model)
    h = transfer.frequency_response(model, f, 0.0, "y_act", "M_act")[0]
    return float(f), float(design.actuator.amplitude_m / abs(h))


def _point_meter(design: Design, duration_s: float) -> tuple[float, float]:
    """(drive frequency, drive gain) of a virtual meter on a still casing: means over the last
    half of a run that has locked (no sensor noise: a calibration averages it away)."""
    from vmeter.instrument.meter import MeterConfig, VirtualMeter  # (an import cycle otherwise)

    meter = VirtualMeter(design, MeterConfig(sensor_noise=False),
                         density_calibration=_NO_CALIBRATION)
    fs = meter.fs_hz
    n = int(round(duration_s * fs))
    freq, gain, locked = [], [], []
    chunk = int(fs)
    k = 0
    while k < n:
        b = meter.process(None, 0.0, n=min(chunk, n - k))
        freq.append(b.drive_freq_hz)
        gain.append(b.drive_gain_nm)
        locked.append(b.locked)
        k += b.n_samples
    freq, gain, locked = map(np.concatenate, (freq, gain, locked))
    tail = slice(freq.size // 2, None)
    if not np.all(locked[tail]):
        raise InputDataError(f"density calibration on {design.fluid.name}: the drive did not "
                             f"lock within {duration_s / 2:g} s")
    return float(np.mean(freq[tail])), float(np.mean(gain[tail]))


def calibrate_density(design: Design, method: str = "model", duration_s: float = 8.0,
                      fluids=(AIR, WATER)) -> DensityCalibration:
    """Two-point density calibration of a design on air and water.

    Parameters
    ----------
    design : Design
        The meter (its own fluid is ignored: the calibration fills it with each fluid in turn).
    method : {'model', 'meter'}
        'model': the drive frequency is the model's f₃ (where y_act lags M_act by 90°, the point
        the drive loop locks to; the kernel compensates the ZOH half-sample delay) and the gain
        the moment that holds the set amplitude there.  'meter': run the virtual meter on each
        fluid for ``duration_s`` (still casing, no sensor noise) and average its drive frequency
        and gain over the second half — what a factory calibration does.
    """
    if method not in ("model", "meter"):
        raise ValueError(f"density calibration method must be 'model' or 'meter', got {method!r}")
    (n_lo, rho_lo), (n_hi, rho_hi) = fluids
    if method == "model":
        (f_lo, g_lo), (f_hi, g_hi) = (_cached_model_point(_as_fluid(design, n)) for n in (n_lo, n_hi))
    else:
        (f_lo, g_lo), (f_hi, g_hi) = (_point_meter(_as_fluid(design, n), duration_s)
                                      for n in (n_lo, n_hi))
    return DensityCalibration(rho_lo_kg_m3=float(rho_lo), rho_hi_kg_m3=float(rho_hi),
                              f_lo_hz=f_lo, f_hi_hz=f_hi, gain_lo_nm=g_lo, gain_hi_nm=g_hi,
                              method=method)


def _as_fluid(design: Design, fluid) -> Design:
    """The design filled with a calibration fluid, at rest (not re-validated: the meter being
    calibrated may be a variant, e.g. Table 1's run without a sensor range)."""
    return dataclasses.replace(design, fluid=parse_fluid(fluid),
                               flow=dataclasses.replace(design.flow, mass_flow_kg_s=0.0))


@functools.lru_cache(maxsize=32)
def _cached_model_point(design: Design) -> tuple[float, float]:
    """:func:`_point_model`, kept in memory and in the on-disk model cache (two floats, exactly:
    a warm meter start does not build the calibration's two models)."""
    a = cache.load_arrays("density_point", design)
    if a is not None and set(a) == {"point"} and a["point"].shape == (2,) \
            and a["point"].dtype == np.float64 and np.all(np.isfinite(a["point"])):
        return float(a["point"][0]), float(a["point"][1])
    f, g = _point_model(design)
    cache.store_arrays("density_point", design, {"point": np.array([f, g], dtype=np.float64)})
    return f, g


#: Stand-in for "no calibration" (a meter that reads NaN density, used while calibrating).
_NO_CALIBRATION = DensityCalibration(math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                                     "none")


class DriveGainAlarm:
    """An event when the drive gain leaves ``±band_rel`` of its calibration value.

    Checked at the output rate while the drive is locked, against the calibration's gain at the
    density being read.  The alarm is raised when the gain has been outside the band for
    ``hold_samples`` consecutive locked output samples (a fluid change or a flow step moves it
    for a moment while the loops settle) and clears when it is back within ``clear_rel`` for as
    long (hysteresis: ``clear_rel < band_rel``).  State: the alarm flag and the hold counter.
    """

    def __init__(self, calibration: DensityCalibration, band_rel: float = 0.3,
                 clear_rel: float | None = None, hold_samples: int = 50):
        if not band_rel > 0:
            raise ValueError(f"drive-gain band must be > 0, got {band_rel}")
        self.calibration = calibration
        self.band_rel = float(band_rel)
        self.clear_rel = 0.8 * self.band_rel if clear_rel is None else float(clear_rel)
        self.hold_samples = max(1, int(hold_samples))
        self.reset()

    def reset(self) -> None:
        """Alarm off, hold counter cleared."""
        self.on = False
        self._count = 0

    def update(self, gain_nm, locked, density_kg_m3) -> list[tuple[int, str, str]]:
        """(output index, kind, detail) of the alarm's transitions in one block."""
        expected = self.calibration.expected_gain_nm(density_kg_m3)
        with np.errstate(divide="ignore", invalid="ignore"):
            dev = np.asarray(gain_nm, float) / expected - 1.0
        ok = np.asarray(locked, bool) & np.isfinite(dev)
        limit = self.clear_rel if self.on else self.band_rel
        flips = ok & ((np.abs(dev) < limit) if self.on else (np.abs(dev) > limit))
        if not np.any(flips):  # the loop below would only reset the counter (the usual block)
            if dev.shape[0]:
                self._count = 0
            return []
        out = []
        for j in range(dev.shape[0]):
            if not ok[j]:
                self._count = 0
                continue
            d = float(dev[j])
            flip = abs(d) < self.clear_rel if self.on else abs(d) > self.band_rel
            self._count = self._count + 1 if flip else 0
            if self._count >= self.hold_samples:
                self._count = 0
                self.on = not self.on
                if self.on:
                    out.append((j, "drive_gain_alarm", f"drive gain {1 + d:.3g}x its "
                                f"calibration value (band ±{self.band_rel:.0%})"))
                else:
                    out.append((j, "drive_gain_normal",
                                f"drive gain {1 + d:.3g}x its calibration value"))
        return out
