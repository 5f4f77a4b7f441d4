"""Tube FE model against closed-form beam, shaft, bar and pipe-conveying-fluid results.

References
----------
* Clamped–clamped Euler–Bernoulli beam: ω_n = (β_n L)² sqrt(EI / (m L⁴)),
  β_n L = 4.7300, 7.8532, 10.9956.
* Clamped–clamped shaft (torsion) and bar (axial): ω_n = nπ/L · c with c = sqrt(G/ρ), sqrt(E/ρ);
  with linear elements and consistent mass the discrete problem is solved exactly by
  ω_h² = c² (6/h²) (1 − cos θ)/(2 + cos θ), θ = nπ/N_el.
* Païdoussis, *Fluid-Structure Interactions* Vol. 1, clamped–clamped pipe conveying fluid:
  EI w'''' + m_f v² w'' + 2 m_f v ẇ' + m ẅ = 0; static divergence at u = v L sqrt(m_f/EI) = 2π;
  the first frequency vs u from the exact 4×4 boundary determinant (below).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from vmeter.model.design import (
    Actuator,
    Design,
    Fluid,
    Sensors,
    Tube,
    default_design,
    validate,
)
from vmeter.model.fe import build_fe

L_M = 0.2
N_EL = 40
BETA_L = np.array([4.730040744862704, 7.853204624095838, 10.995607838001671])


def straight_design(fluid_density_kg_m3: float = 0.0, n_el: int = N_EL) -> Design:
    """A straight tube along x, clamped at both ends, actuator/sensors on it."""
    d = Design(
        tube=Tube(path_m=((0.0, 0.0, 0.0), (L_M, 0.0, 0.0)), window=None, element_length_m=L_M / n_el),
        fluid=Fluid("test", fluid_density_kg_m3),
        actuator=Actuator(points_m=((0.3 * L_M, 0, 0), (0.7 * L_M, 0, 0))),
        sensors=Sensors(points_m=((0.25 * L_M, 0, 0), (0.75 * L_M, 0, 0))),
    )
    validate(d)
    return d


def section(d: Design):
    """EI, per-length tube and fluid mass, from the design (independent of fe.py)."""
    ro, ri = d.tube.outer_diameter_m / 2, d.tube.inner_diameter_m / 2
    EI = d.material.youngs_modulus_pa * np.pi / 4 * (ro**4 - ri**4)
    m_t = d.material.density_kg_m3 * np.pi * (ro**2 - ri**2)
    m_f = d.fluid.density_kg_m3 * np.pi * ri**2
    return EI, m_t, m_f


def dof_subset(fe, node_dofs):
    """Indices into the free DOFs of the given per-node DOFs (0..5 = ux, uy, uz, rx, ry, rz)."""
    return np.flatnonzero(np.isin(fe.free % 6, node_dofs))


def subset_frequencies(fe, node_dofs, n=3):
    """Lowest ω of (K, M) restricted to some node DOFs (exact when the rest decouples)."""
    i = dof_subset(fe, node_dofs)
    ix = np.ix_(i, i)
    return np.sqrt(scipy.linalg.eigh(fe.K[ix], fe.M[ix], eigvals_only=True, subset_by_index=[0, n - 1]))


#: Node DOFs of the four uncoupled problems of a straight tube along x.
XY_BENDING, XZ_BENDING, TORSION, AXIAL = (1, 5), (2, 4), (3,), (0,)


@pytest.fixture(scope="module")
def dry_straight():
    d = straight_design(0.0)
    return d, build_fe(d)


@pytest.fixture(scope="module")
def wet_straight():
    d = straight_design(998.0)
    return d, build_fe(d)


def test_matrices_symmetric_and_gyroscopic_skew(wet_straight):
    _, fe = wet_straight
    for name in ("M", "K", "N_per_flow2"):
        a = getattr(fe, name)
        assert np.max(np.abs(a - a.T)) <= 1e-12 * np.max(np.abs(a)), name
    G = fe.G_per_flow
    assert np.max(np.abs(G + G.T)) <= 1e-12 * np.max(np.abs(G))
    assert np.max(np.abs(G)) > 0


def test_clamped_beam_bending_both_planes(dry_straight):
    d, fe = dry_straight
    EI, m_t, _ = section(d)
    exact = BETA_L**2 * np.sqrt(EI / (m_t * L_M**4))
    # the four fields of a straight tube are uncoupled in K and M
    groups = [dof_subset(fe, g) for g in (XY_BENDING, XZ_BENDING, TORSION, AXIAL)]
    for i, a in enumerate(groups):
        for b in groups[i + 1 :]:
            assert not np.any(fe.K[np.ix_(a, b)]) and not np.any(fe.M[np.ix_(a, b)])
    for plane in (XY_BENDING, XZ_BENDING):
        np.testing.assert_allclose(subset_frequencies(fe, plane), exact, rtol=1e-5)


def test_clamped_shaft_torsion_and_bar_axial(dry_straight):
    d, fe = dry_straight
    rho = d.material.density_kg_m3
    n = np.arange(1, 4)
    h = L_M / N_EL
    theta = n * np.pi / N_EL
    for dofs, modulus in ((TORSION, d.material.shear_modulus_pa), (AXIAL, d.material.youngs_modulus_pa)):
        c = np.sqrt(modulus / rho)
        fe_w = subset_frequencies(fe, dofs)
        # the continuum (ω = nπ/L·c), within the linear element's known dispersion error ...
        np.testing.assert_allclose(fe_w, n * np.pi / L_M * c, rtol=(theta**2 / 12).max())
        # ... and exactly the discrete dispersion relation of linear consistent-mass elements
        discrete = c * np.sqrt(6 / h**2 * (1 - np.cos(theta)) / (2 + np.cos(theta)))
        np.testing.assert_allclose(fe_w, discrete, rtol=1e-9)


def test_fluid_mass_lowers_bending_but_not_torsion(dry_straight, wet_straight):
    d, fe = wet_straight
    _, m_t, m_f = section(d)
    dry = dry_straight[1]
    for plane in (XY_BENDING, XZ_BENDING):
        np.testing.assert_allclose(
            subset_frequencies(fe, plane) / subset_frequencies(dry, plane),
            np.sqrt(m_t / (m_t + m_f)), rtol=1e-9,
        )
    # the fluid does not spin with the wall: torsion keeps its frequencies
    np.testing.assert_allclose(subset_frequencies(fe, TORSION), subset_frequencies(dry, TORSION), rtol=1e-9)


def _flow_for_u(d: Design, u: float) -> float:
    """Mass flow Φ = m_f·v giving the dimensionless velocity u = v L sqrt(m_f/EI)."""
    EI, _, m_f = section(d)
    return u * np.sqrt(m_f * EI) / L_M


def test_straight_pipe_diverges_at_u_2pi(wet_straight):
    d, fe = wet_straight

    def lowest_eig(u):
        k = fe.K + _flow_for_u(d, u) ** 2 * fe.N_per_flow2
        return scipy.linalg.eigh(k, fe.M, eigvals_only=True, subset_by_index=[0, 0])[0]

    assert lowest_eig(0.98 * 2 * np.pi) > 0 > lowest_eig(1.02 * 2 * np.pi)
    u_cr = scipy.optimize.brentq(lowest_eig, 5.0, 7.0, xtol=1e-10)
    assert u_cr == pytest.approx(2 * np.pi, rel=1e-5)


def _pipe_determinant(omega_bar: float, u: float, beta: float) -> float:
    """Clamped–clamped boundary determinant of η'''' + u²η'' + 2√β u η̇' + η̈ = 0.

    With η = Σ a_j exp(λ_j ξ + iΩτ): λ⁴ + u²λ² + 2i√β uΩ λ − Ω² = 0; the conditions
    η = η' = 0 at ξ = 0, 1 give a 4×4 system.  Divided by the Vandermonde product of the λ_j the
    determinant no longer depends on the order of the roots; it is real for real Ω.
    """
    lam = np.roots([1.0, 0.0, u**2, 2j * np.sqrt(beta) * u * omega_bar, -(omega_bar**2)])
    e = np.exp(lam)
    det = np.linalg.det(np.array([np.ones(4), lam, e, lam * e]))
    vander = np.prod([lam[j] - lam[i] for i in range(4) for j in range(i + 1, 4)])
    return float((det / vander).real)


def _first_root(u: float, beta: float) -> float:
    grid = np.linspace(0.3, 30.0, 300)
    vals = [_pipe_determinant(o, u, beta) for o in grid]
    i = next(k for k in range(len(grid) - 1) if vals[k] * vals[k + 1] < 0)
    return scipy.optimize.brentq(_pipe_determinant, grid[i], grid[i + 1], args=(u, beta), xtol=1e-12)


@pytest.mark.parametrize("u", [0.0, 2.0, 4.0, 5.5, 6.0])
def test_straight_pipe_first_frequency_vs_exact_solution(wet_straight, u):
    d, fe = wet_straight
    EI, m_t, m_f = section(d)
    m = m_t + m_f
    phi = _flow_for_u(d, u)
    n = fe.M.shape[0]
    # full gyroscopic FE problem (no damping): M q̈ + Φ G q̇ + (K + Φ² N) q = 0
    minv = np.linalg.inv(fe.M)
    a = np.block(
        [[np.zeros((n, n)), np.eye(n)],
         [-minv @ (fe.K + phi**2 * fe.N_per_flow2), -phi * minv @ fe.G_per_flow]]
    )
    lam = np.linalg.eigvals(a)
    assert np.max(np.abs(lam.real)) < 1e-6 * np.max(np.abs(lam))  # conservative: no growth
    omega_fe = np.min(np.abs(lam.imag[lam.imag > 0]))
    omega_bar_fe = omega_fe * L_M**2 * np.sqrt(m / EI)
    omega_bar = _first_root(u, m_f / m)
    if u == 0.0:
        assert omega_bar == pytest.approx(BETA_L[0] ** 2, rel=1e-9)
    assert omega_bar_fe == pytest.approx(omega_bar, rel=2e-5)


def test_bent_loop_flow_prestress_cancels_centrifugal(wet_straight):
    """On the default loop the Φ² terms cancel; a straight pipe at the same u nearly diverges."""
    d = default_design().with_fluid("water")
    fe = build_fe(d)
    EI, _, m_f = section(d)
    length = float(np.sum(np.linalg.norm(np.diff(fe.mesh.nodes_m, axis=0), axis=1)))
    u = 6.0
    phi = u * np.sqrt(m_f * EI) / length
    w0 = scipy.linalg.eigh(fe.K, fe.M, eigvals_only=True, subset_by_index=[0, 5])
    w1 = scipy.linalg.eigh(fe.K + phi**2 * fe.N_per_flow2, fe.M, eigvals_only=True, subset_by_index=[0, 5])
    np.testing.assert_allclose(np.sqrt(w1 / w0), 1.0, atol=1e-5)
    # the straight pipe at the same u: first frequency down by more than half
    ds, fes = wet_straight
    phis = _flow_for_u(ds, u)
    s0 = scipy.linalg.eigh(fes.K, fes.M, eigvals_only=True, subset_by_index=[0, 0])[0]
    s1 = scipy.linalg.eigh(fes.K + phis**2 * fes.N_per_flow2, fes.M, eigvals_only=True, subset_by_index=[0, 0])[0]
    assert np.sqrt(s1 / s0) < 0.5


def _l_frame(h: float) -> Design:
    a, b = 0.06, 0.04
    d = Design(
        tube=Tube(path_m=((0.0, 0.0, 0.0), (a, 0.0, 0.0), (a, 0.0, b)), window=None, element_length_m=h),
        fluid=Fluid("air", 1.2),
        actuator=Actuator(points_m=((0.02, 0, 0), (a, 0, 0.02))),
        sensors=Sensors(points_m=((0.03, 0, 0), (a, 0, 0.03))),
    )
    validate(d)
    return d


def test_l_frame_converges_to_fine_mesh():
    """Bent frame: a coarse mesh against a very fine one (exact for the Hermite/linear fields)."""
    coarse = build_fe(_l_frame(5e-3))
    fine = build_fe(_l_frame(0.5e-3))
    wc = np.sqrt(scipy.linalg.eigh(coarse.K, coarse.M, eigvals_only=True, subset_by_index=[0, 7]))
    wf = np.sqrt(scipy.linalg.eigh(fine.K, fine.M, eigvals_only=True, subset_by_index=[0, 7]))
    np.testing.assert_allclose(wc, wf, rtol=2e-3)
    assert not np.allclose(wc, wf, rtol=1e-9)  # the coarse mesh is a real approximation


def test_casing_translation_moves_the_whole_tube_mass(dry_straight):
    """Rᵀ·M·R for a unit translation is the mass carried by the free nodes (Eq 3: M12 = M·R)."""
    d, fe = dry_straight
    _, m_t, _ = section(d)
    for axis in range(3):
        r = fe.R[:, axis]
        carried = r @ fe.M @ r
        # the clamped end nodes each keep half an element's lumped share, ≈ m·h/2 each
        assert carried == pytest.approx(m_t * L_M * (1 - 1.0 / N_EL), rel=0.02)
    # M12 against rigid casing motion built here from the node positions (Eq 3): a translation
    # moves every free node by a0; a rotation α about the reference point p moves node x by
    # α × (x − p) and turns it by α.
    nodes = fe.mesh.nodes_m[1:-1]  # the free nodes (both ends clamped)
    p = np.asarray(d.model.reference_point_m, float)
    rng = np.random.default_rng(3)
    for _ in range(3):
        a0 = rng.standard_normal(6)
        u = np.zeros((len(nodes), 6))
        u[:, :3] = a0[:3] + np.cross(a0[3:], nodes - p)
        u[:, 3:] = a0[3:]
        np.testing.assert_allclose(fe.M12 @ a0, fe.M @ u.ravel(), rtol=1e-12,
                                   atol=1e-12 * np.abs(fe.M @ u.ravel()).max())
