"""The open-loop plant kernel (constant-width mode loop): against dlsim at other widths, and any
split of the input gives the same bits."""

import dataclasses

import numpy as np
import pytest
from conftest import plant_vs_dlsim

from vmeter.instrument.plant import DiscretePlant
from vmeter.model import build_model, default_design


def _u(n, seed=1):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, 7)) * np.array([1e-6, 0.1, 0.1, 0.1, 1, 1, 1])


@pytest.mark.parametrize("n_modes", [6, 20])  # padded widths 8 and 24
def test_other_widths_match_dlsim(n_modes):
    d = default_design()
    d = dataclasses.replace(d, model=dataclasses.replace(d.model, n_modes=n_modes))
    m = build_model(d)
    assert plant_vs_dlsim(m, d.electronics.fs_hz, 2e-4, _u(3000)) < 1e-9


def test_split_is_bit_identical(air):
    fs = air.design.electronics.fs_hz
    u = _u(5000, seed=2)
    whole = DiscretePlant(air, fs)
    y = whole.run_open_loop(u)
    parts = DiscretePlant(air, fs)
    y2 = np.concatenate([parts.run_open_loop(u[a:b]) for a, b in
                         [(0, 1), (1, 777), (777, 778), (778, 5000)]])
    assert np.array_equal(y, y2)
    assert np.array_equal(whole.state, parts.state)


def test_bad_input_shape(air):
    with pytest.raises(ValueError, match=r"\(N, 7\)"):
        DiscretePlant(air, 1e4).run_open_loop(np.zeros((10, 6)))


def test_control_tick_series_match_libm():
    """The drive loop's cheap angle and rotation (series near lock) against libm."""
    import math

    from numba import njit

    from vmeter.instrument._meter_kernels import _angle, _rotation

    angle = njit(lambda x, y: _angle(x, y))
    rot = njit(lambda c0, s0, d, phi: _rotation(c0, s0, d, phi))
    rng = np.random.default_rng(5)
    for _ in range(2000):
        r = 10.0 ** rng.uniform(-9, -3)
        a = rng.uniform(-0.2, 0.2) if rng.random() < 0.7 else rng.uniform(-math.pi, math.pi)
        x, y = r * math.cos(a), r * math.sin(a)
        assert abs(angle(x, y) - math.atan2(y, x)) <= 4e-16 * max(1.0, abs(a))
        phi0 = rng.uniform(0, 0.5)
        d = rng.uniform(-0.03, 0.03)
        c, s = rot(math.cos(phi0), math.sin(phi0), d, phi0 + d)
        assert abs(c - math.cos(phi0 + d)) < 1e-15 and abs(s - math.sin(phi0 + d)) < 1e-15
