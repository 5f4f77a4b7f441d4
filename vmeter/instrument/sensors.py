"""The displacement sensors (Eq 8-9): noise, range and the characteristic s = x + k2·x² + k3·x³.

The sensor model runs inside the meter's fused sample kernel; this module builds its parameters.
"""

from __future__ import annotations

import math

import numpy as np

from vmeter.instrument import _meter_kernels as K
from vmeter.model.design import Design

__all__ = ["sensor_params"]


def sensor_params(design: Design, fs_hz: float, noise: bool) -> np.ndarray:
    """The sensor model as a :data:`~vmeter.instrument._meter_kernels.SENSOR_PARAMS` record."""
    s = design.sensors
    p = np.zeros(1, dtype=K.SENSOR_PARAMS)
    p["noise_sigma_m"] = s.noise_density_m_rthz * math.sqrt(fs_hz / 2) if noise else 0.0
    p["range_m"] = s.range_m
    # the characteristic s = x + k2·x² + k3·x³ (design fields of the physics stream; 0 = linear)
    p["quadratic_per_m"] = float(s.quadratic_per_m)
    p["cubic_per_m2"] = float(s.cubic_per_m2)
    return p
