"""Modes at flow (issue 13 item 4): the eigenvalues of Eq 10 at Φ against independent references.

* a straight clamped–clamped pipe: the exact 4×4 boundary determinant of the pipe equation
  (Païdoussis; ``tests/test_model_fe.py``) for the first frequency vs u, and the static
  divergence at u = 2π;
* the default loop: the flow-induced shift of modes 1 and 3 against the full (unreduced) FE
  gyroscopic eigenproblem solved by scipy.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scipy.sparse.linalg
from test_model_fe import L_M, _first_root, _flow_for_u, section, straight_design

from vmeter.cli import main
from vmeter.frequency import transfer
from vmeter.model import build_model, default_design
from vmeter.model.design import Damping, Model

#: Enough modes that the Galerkin truncation is below the tolerance (12 modes: 2e-3 at u = 6).
N_MODES = 30


@pytest.fixture(scope="module")
def pipe():
    d = straight_design(998.0)
    d = dataclasses.replace(d, damping=Damping(ratio=(1e-6,)), model=Model(n_modes=N_MODES))
    return d, build_model(d)


def _exact_f1_hz(d, u):
    EI, m_t, m_f = section(d)
    m = m_t + m_f
    return _first_root(u, m_f / m) / L_M**2 / np.sqrt(m / EI) / (2 * np.pi)


@pytest.mark.parametrize("u", [2.0, 4.0, 5.5, 6.0])
def test_straight_pipe_first_frequency_follows_exact_solution(pipe, u):
    d, model = pipe
    at = transfer.modes_at_flow(model, _flow_for_u(d, u))
    assert at.onset is None
    # modes 1 and 2: the first bending mode in the two planes (degenerate on a straight pipe)
    np.testing.assert_allclose(at.frequency_hz[:2], _exact_f1_hz(d, u), rtol=1e-4)
    assert at.frequency_hz[0] < 0.99 * at.frequency_zero_flow_hz[0]  # the flow did lower it
    assert np.all(at.damping_ratio > 0)  # no growth yet
    # G is skew: trace A = −Σ 2ζ₀ω₀ at every flow, so Σ ζ|λ| (the decay rates) is kept
    assert np.sum(at.damping_ratio * np.abs(at.eigenvalues)) == pytest.approx(
        np.sum(model.zeta * model.omega_rad_s), rel=1e-6)


def test_straight_pipe_diverges_at_u_2pi(pipe):
    d, model = pipe
    at = transfer.modes_at_flow(model, _flow_for_u(d, 6.6))
    o = at.onset
    assert o is not None and o.kind == "divergence" and o.mode in (1, 2)
    assert o.velocity_u == pytest.approx(2 * np.pi, rel=1e-5)
    assert o.mass_flow_kg_s == pytest.approx(_flow_for_u(d, 2 * np.pi), rel=1e-5)
    assert np.min(at.damping_ratio) < 0  # a growing (real) eigenvalue beyond the onset
    # just below it the pipe is still stable
    assert transfer.modes_at_flow(model, _flow_for_u(d, 6.2)).onset is None


def test_default_loop_shift_matches_full_fe():
    d = default_design().with_fluid("water")
    model = build_model(d)
    phi = d.flow.nominal_max_kg_s
    at = transfer.modes_at_flow(model, phi)
    assert at.onset is None
    np.testing.assert_array_equal(at.frequency_zero_flow_hz, model.frequencies_hz)
    shift = at.frequency_hz / at.frequency_zero_flow_hz - 1
    # the full FE problem, undamped: M q̈ + Φ G q̇ + (K + Φ² N) q = 0 as a generalised eigenproblem
    fe = model.fe
    n = fe.M.shape[0]
    Z, I = np.zeros((n, n)), np.eye(n)
    mk, mg, mn = (np.linalg.solve(fe.M, x) for x in (fe.K, fe.G_per_flow, fe.N_per_flow2))

    def near(p, i):  # the full problem's eigenvalue nearest mode i (shift-invert Arnoldi)
        a = np.block([[Z, I], [-(mk + p**2 * mn), -p * mg]]).astype(complex)
        lam = scipy.sparse.linalg.eigs(a, k=1, sigma=1j * model.omega_rad_s[i],
                                       return_eigenvectors=False)
        return abs(lam[0])

    full = np.array([near(phi, i) / near(0.0, i) - 1 for i in (0, 1, 2, 3)])
    # Coriolis coupling pushes the Coriolis mode 1 and the twist mode 3 apart
    assert shift[0] < -1e-4 and shift[2] > 1e-4
    np.testing.assert_allclose(shift[[0, 2]], full[[0, 2]], rtol=0.01)


def _straight_toml(tmp_path):
    p = tmp_path / "pipe.toml"
    p.write_text(f"""
name = "straight pipe"
[tube]
path_m = [[0.0, 0.0, 0.0], [{L_M}, 0.0, 0.0]]
element_length_m = {L_M / 40}
[fluid]
name = "water"
[damping]
ratio = 1e-6
[actuator]
points_m = [[{0.3 * L_M}, 0.0, 0.0], [{0.7 * L_M}, 0.0, 0.0]]
[sensors]
points_m = [[{0.25 * L_M}, 0.0, 0.0], [{0.75 * L_M}, 0.0, 0.0]]
[model]
n_modes = {N_MODES}
""")
    return p


def test_cli_modes_at_flow_straight_pipe(tmp_path, capsys, pipe):
    d, _ = pipe
    path = _straight_toml(tmp_path)
    phi = _flow_for_u(d, 5.5)
    assert main(["modes", "--design", str(path), "--flow", repr(float(phi)), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    m1 = out["modes"][0]
    assert m1["frequency_hz"] == pytest.approx(_exact_f1_hz(d, 5.5), rel=1e-4)
    assert m1["frequency_zero_flow_hz"] == pytest.approx(_exact_f1_hz(d, 0.0), rel=1e-4)
    assert out["stability"] is None
    # beyond u = 2π: refused (exit 2) in one clear line naming the divergence and its flow,
    # the words run and estimate use
    phi = _flow_for_u(d, 7.0)
    assert main(["modes", "--design", str(path), "--flow", repr(float(phi))]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "diverges" in lines[0] and not captured.out
    assert f"{_flow_for_u(d, 2 * np.pi):.4g}"[:5] in lines[0] and "u = v·L·sqrt(m_f/EI) = 6.2832" in lines[0]
    assert main(["estimate", "--design", str(path), "--flow", repr(float(phi))]) == 2
    assert capsys.readouterr().err.strip().split(": error: ")[1] == lines[0].split(": error: ")[1]
