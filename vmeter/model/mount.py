"""The casing on its mount: the floor drives the mount, the mount the casing, and the tube's
reaction acts back on the casing.

Coordinates: the tube's modal coordinates z relative to the casing (Eq 5–6) and, on each
compliant axis of the mount, the casing's motion w relative to the floor (6 casing axes
[ax, ay, az, rx, ry, rz] about the reference point; on a rigid axis the casing follows the
floor).  With ``a_c = a_f + S·ẅ`` the casing's acceleration (a_f the floor's, S selecting the
compliant axes) and ``P = Vᵀ·M11·R`` (so ``B_a0 = −P``), the kinetic energy
``½(R·v_c + q̇)ᵀ M11 (R·v_c + q̇) + ½·v_cᵀ M_c v_c`` gives

    z̈ + C_r ż + K_r z = −P·a_c + B_act·M_act                                  (Eq 6)
    Sᵀ[(M_c + Rᵀ M11 R)·a_c + Pᵀ·z̈] = −K_m w − C_m ẇ                          (the casing)

with M_c = diag(m, m, m, I_x, I_y, I_z) the casing's mass and inertia and K_m, C_m the mount's
stiffness and damping on the compliant axes.  ``Rᵀ M11 R·a_c + Pᵀ·z̈`` is the force the tube
needs from the casing: its rigid-body inertia and its modes' reaction (the clamped ends'
constraint forces).  The actuator acts between tube and casing, so it does no work on the
casing's coordinates.  Eliminating z̈ from the casing's rows,

    Sᵀ M_t S·ẅ = −K_m w − C_m ẇ − Sᵀ M_t·a_f − Sᵀ Pᵀ·(−K_r z − C_r ż + B_act·M_act),
    M_t = M_c + Rᵀ M11 R − Pᵀ P,

a first-order system in x = [z, ż, w, ẇ] with the same inputs as Eq 10 — u = [M_act, a_f] with
the floor's acceleration in place of the casing's — and the same outputs (the sensors measure
the tube relative to the casing).  The flow's forces on the casing (its momentum flux at the
clamps) are left out; Rᵀ M11 R − Pᵀ P ≥ 0 is the tube's mass the kept modes do not carry.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vmeter.model.design import Casing, Design, Mount
from vmeter.model.modal import INPUTS, OUTPUTS, ReducedModel, StateSpace


def has_mount(design: Design) -> bool:
    """True when the design puts its casing on a mount with at least one compliant axis."""
    if design.mount is None or design.casing is None:
        return False
    k, _ = design.mount.per_axis(design.casing)
    return bool(np.any(np.isfinite(k)))


@dataclass(frozen=True)
class MountAxes:
    """The mount resolved per casing axis.

    Attributes
    ----------
    compliant : ndarray of int
        Indices (into :data:`~vmeter.model.modal.AXES`) of the axes on which the casing moves
        relative to the floor.
    mass : ndarray, shape (6,)
        Casing mass (kg) and moments of inertia (kg·m²) per axis.
    stiffness, damping : ndarray, shape (n_compliant,)
        The mount on the compliant axes (N/m, N·s/m; N·m/rad, N·m·s/rad).
    """

    compliant: np.ndarray
    mass: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray

    def natural_frequencies_hz(self) -> np.ndarray:
        """sqrt(k/m)/2π of the casing alone on each compliant axis."""
        return np.sqrt(self.stiffness / self.mass[self.compliant]) / (2 * np.pi)

    def damping_ratios(self) -> np.ndarray:
        """c / (2·sqrt(k·m)) of the casing alone on each compliant axis."""
        return self.damping / (2.0 * np.sqrt(self.stiffness * self.mass[self.compliant]))


def mount_axes(casing: Casing, mount: Mount) -> MountAxes:
    """The mount of ``mount`` under ``casing``, per axis (see :class:`MountAxes`)."""
    k, c = mount.per_axis(casing)
    compliant = np.flatnonzero(np.isfinite(k))
    mass = np.r_[[casing.mass_kg] * 3, casing.inertia_kg_m2].astype(float)
    return MountAxes(compliant=compliant, mass=mass, stiffness=k[compliant], damping=c[compliant])


def mounted_state_space(model: ReducedModel, mass_flow_kg_s: float = 0.0) -> StateSpace:
    """The meter on its mount at a mass flow: state [z, ż, w, ẇ], inputs [M_act, a_f (6)]
    (the floor's acceleration), outputs [y_act, y_cor, s1, s2] (see the module)."""
    d = model.design
    ss = model.state_space(mass_flow_kg_s)
    if not has_mount(d):
        return ss
    ma = mount_axes(d.casing, d.mount)
    n, nc = model.n_modes, ma.compliant.size
    fe = model.fe
    P = -model.B_a0  # (n, 6)
    Mt = np.diag(ma.mass) + fe.R.T @ fe.M @ fe.R - P.T @ P
    Kr, Cr = model.modal_matrices(mass_flow_kg_s)
    ns = 2 * n + 2 * nc
    # the tube's modal force without the casing's acceleration: f = Fx·x + Fu·u
    Fx = np.zeros((n, ns))
    Fx[:, :n], Fx[:, n:2 * n] = -Kr, -Cr
    Fu = np.zeros((n, 7))
    Fu[:, 0] = model.B_act
    S = np.zeros((6, nc))
    S[ma.compliant, np.arange(nc)] = 1.0
    PS = P @ S  # (n, nc)
    Minv = np.linalg.inv(S.T @ Mt @ S)
    Zx = np.zeros((nc, ns))
    Zx[:, 2 * n:2 * n + nc] = -np.diag(ma.stiffness)
    Zx[:, 2 * n + nc:] = -np.diag(ma.damping)
    Zx = Minv @ (Zx - PS.T @ Fx)
    Zu = np.zeros((nc, 7))
    Zu[:, 1:] = -S.T @ Mt
    Zu = Minv @ (Zu - PS.T @ Fu)
    # z̈ = −P·(a_f + S·ẅ) + f
    Ex = Fx - PS @ Zx
    Eu = Fu - PS @ Zu
    Eu[:, 1:] -= P
    A = np.zeros((ns, ns))
    A[:n, n:2 * n] = np.eye(n)
    A[n:2 * n] = Ex
    A[2 * n:2 * n + nc, 2 * n + nc:] = np.eye(nc)
    A[2 * n + nc:] = Zx
    B = np.zeros((ns, 7))
    B[n:2 * n] = Eu
    B[2 * n + nc:] = Zu
    C = np.zeros((len(OUTPUTS), ns))
    C[:, :2 * n] = ss.C
    return StateSpace(A=A, B=B, C=C, D=np.zeros((len(OUTPUTS), 7)), inputs=INPUTS, outputs=OUTPUTS)


def casing_response(model: ReducedModel, f_hz, mass_flow_kg_s: float = 0.0) -> np.ndarray:
    """The casing's acceleration per unit floor acceleration, H[f, i, j] = a_c,i / a_f,j, shape
    (nf, 6, 6) over :data:`~vmeter.model.modal.AXES` (with the actuator at rest); the identity
    on a rigidly mounted design."""
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    h = np.broadcast_to(np.eye(6), (f.size, 6, 6)).astype(complex)
    d = model.design
    if not has_mount(d):
        return h
    ss = mounted_state_space(model, mass_flow_kg_s)
    ma = mount_axes(d.casing, d.mount)
    n, nc = model.n_modes, ma.compliant.size
    # ẅ = the last nc rows of ẋ = A x + B u
    Ca, Da = ss.A[2 * n + nc:], ss.B[2 * n + nc:, 1:]
    lam, W = np.linalg.eig(ss.A)
    CW, WiB = Ca @ W, np.linalg.solve(W, ss.B[:, 1:])
    r = 1.0 / (2j * np.pi * f[:, None] - lam[None, :])
    zdd = np.einsum("os,fs,si->foi", CW, r, WiB) + Da[None]
    h[:, ma.compliant, :] += zdd
    return h


def resonances(design: Design) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequencies (Hz) and half-power half-widths (ζ·f, Hz) of the casing alone on
    each compliant axis of its mount (empty on a rigidly mounted design)."""
    if not has_mount(design):
        return np.zeros(0), np.zeros(0)
    ma = mount_axes(design.casing, design.mount)
    f = ma.natural_frequencies_hz()
    return f, np.maximum(ma.damping_ratios(), 1e-6) * f


