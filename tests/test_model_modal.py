"""Modal reduction (Eq 5–6) and the state space (Eq 10) of the default design (the paper's meter)."""

from __future__ import annotations

import numpy as np
import pytest

from vmeter.model import build_model, default_design


def test_modes_look_like_the_papers_meter(air):
    """Fig 4: swing 42 Hz (Coriolis), in-plane mode 2, twist 88 Hz (actuation), 210 Hz (Coriolis)."""
    m = air.modes
    for mode, f_hz in ((m[0], 42.0), (m[2], 88.0), (m[3], 210.0)):
        assert mode.frequency_hz == pytest.approx(f_hz, rel=0.02)
        assert mode.plane == "out-of-plane"
    assert m[1].plane == "in-plane" and m[1].role == "other"
    assert [m[i].role for i in (0, 2, 3)] == ["coriolis", "actuation", "coriolis"]
    assert m[0].symmetry == m[3].symmetry == "symmetric" and m[2].symmetry == "antisymmetric"
    assert air.act_mode == 2
    assert np.all(np.diff(air.frequencies_hz) > 0)


def test_mass_normalised_modes(air):
    V, fe = air.V, air.fe
    n = air.n_modes
    np.testing.assert_allclose(V.T @ fe.M @ V, np.eye(n), atol=1e-10)
    np.testing.assert_allclose(V.T @ fe.K @ V, np.diag(air.omega_rad_s**2), rtol=1e-9,
                               atol=1e-9 * air.omega_rad_s[-1] ** 2)


def test_reduced_coriolis_matrix(water):
    """Fig 3(b): skew-symmetric, zero at zero flow, linear in Φ; mode 3 ↔ modes 1, 4, not 2."""
    g = water.G_red
    # the projection of the assembled FE gyroscopic matrix is skew by itself (the model then
    # removes the round-off), and the model's G is that projection
    proj = water.V.T @ water.fe.G_per_flow @ water.V
    assert np.max(np.abs(proj + proj.T)) <= 1e-10 * np.max(np.abs(proj))
    np.testing.assert_allclose(g, proj, rtol=0, atol=1e-10 * np.max(np.abs(proj)))
    n = water.n_modes
    damping = np.diag(2 * water.zeta * water.omega_rad_s)
    _, c0 = water.modal_matrices(0.0)
    np.testing.assert_array_equal(c0, damping)
    phi = 3e-4
    _, c1 = water.modal_matrices(phi)
    _, c2 = water.modal_matrices(2 * phi)
    np.testing.assert_allclose(c2 - damping, 2 * (c1 - damping), rtol=1e-12, atol=0)
    k1, _ = water.modal_matrices(phi)
    # the state space carries the same matrices (Eq 10)
    a = water.state_space(phi).A
    np.testing.assert_allclose(a[n:, n:], -c1)
    np.testing.assert_allclose(a[n:, :n], -k1)
    col = np.abs(g[:, 2])  # mode 3 (0-based 2)
    assert col[0] > 0.1 * col.max() and col[3] > 0.1 * col.max()
    assert col[1] < 1e-6 * col.max()


def test_in_plane_mode_invisible_to_sensors(air):
    """Mode 2 has no motion in the sensor direction (Fig 4(b))."""
    cs = np.abs(air.C_s)
    others = cs[:, [0, 2, 3]].min()
    assert cs[:, 1].max() < 1e-6 * others


def test_actuator_drives_twist_and_sensors_split_modes(air):
    """The twist is seen only differentially (y_act), the swing modes only in common (y_cor)."""
    cy = np.abs(air.C_y)
    scale = cy.max()
    assert cy[1, 2] < 1e-8 * scale and cy[0, 2] > 0.1 * scale  # mode 3: y_act only
    for i in (0, 3):  # Coriolis modes: y_cor only
        assert cy[0, i] < 1e-8 * scale and cy[1, i] > 0.01 * scale
    b = np.abs(air.B_act)
    assert b[2] > 0.1 * b.max() and max(b[0], b[1], b[3]) < 1e-8 * b.max()


def test_water_lowers_every_frequency_by_the_added_mass(air, water):
    """ω_wet/ω_dry ≈ sqrt(m_t/(m_t + m_f)) with the per-length masses.

    Not exact: the wall's torsional inertia ρJ gets no fluid (the fluid does not spin with the
    tube), so modes that twist the tube drop a little less.  The twist energy is a small part of
    these frame modes; the ratio lies in [r, r + 3e-4] (measured: up to 4e-5 above r).
    """
    d = water.design
    ro, ri = d.tube.outer_diameter_m / 2, d.tube.inner_diameter_m / 2
    m_t = d.material.density_kg_m3 * np.pi * (ro**2 - ri**2)
    m_f = 998.0 * np.pi * ri**2
    r = np.sqrt(m_t / (m_t + m_f))
    ratio = water.frequencies_hz / air.frequencies_hz
    # air itself adds 1.2 kg/m³ of fluid: correct the dry reference for it
    r_air = np.sqrt(m_t / (m_t + 1.2 * np.pi * ri**2))
    ratio = ratio * r_air
    assert np.all(ratio >= r - 1e-6) and np.all(ratio <= r + 3e-4)
    assert 0.93 < r < 0.95  # "water lowers all frequencies by ≈6 %"


def test_state_space_shapes_and_inputs(air):
    ss = air.state_space(0.0)
    n = air.n_modes
    assert ss.A.shape == (2 * n, 2 * n) and ss.B.shape == (2 * n, 7) and ss.C.shape == (4, 2 * n)
    assert ss.inputs[0] == "M_act" and ss.outputs[:2] == ("y_act", "y_cor")
    # f_dis = −M12·a0 (Eq 3): the a0 columns of B are −Vᵀ·M·R
    ref = -air.V.T @ air.fe.M @ air.fe.R
    np.testing.assert_allclose(ss.B[n:, 1:], ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    with pytest.raises(ValueError):
        air.state_space(float("nan"))
    no_fluid = build_model(default_design().with_fluid("none"))
    with pytest.raises(ValueError, match="fluid"):
        no_fluid.state_space(1e-4)
