"""Modal reduction (Eq 5–6) and the continuous state space of the meter (Eq 10).

``q = V z`` with the first n undamped, zero-flow modes, ``Vᵀ M11 V = I``.  The reduced matrices
(Fig 3): ``Ω² = Vᵀ K V`` (diagonal), ``D = diag(2 ζ_i ω_i)`` (modal damping), ``G = Vᵀ C V / Φ``
(skew-symmetric), ``N = Vᵀ N V / Φ²``.  Inputs ``u = [M_act, a0 (6)]``; outputs
``[y_act, y_cor, s1, s2]``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from vmeter.model.design import Design
from vmeter.model.fe import FEModel, build_fe, pair_reflection
from vmeter.model.geometry import TubeGeometry

#: Casing-motion axis names, in the order of the columns of ``a0`` (Eq 10): translations in
#: m/s², rotations in rad/s², about the design's reference point.
AXES = ("ax", "ay", "az", "rx", "ry", "rz")
#: Input names of the state space, in order: the actuator moment, then ``a0``.
INPUTS = ("M_act",) + AXES
#: Output names of the state space, in order.
OUTPUTS = ("y_act", "y_cor", "s1", "s2")


@dataclass(frozen=True)
class ModeInfo:
    """One mode of the reduced model: frequency, plane, symmetry and role."""

    index: int  # 1-based, as in the paper
    frequency_hz: float
    plane: str  # 'in-plane' | 'out-of-plane'
    symmetry: str  # 'symmetric' | 'antisymmetric' (about the twist axis)
    role: str  # 'actuation' | 'coriolis' | 'other'
    #: How a pair's two tubes move in the mode: 'in-phase', 'anti-phase', 'tube A', 'tube B'
    #: (one tube alone) or 'mixed'; '' for a single tube.
    tubes: str = ""

    def as_dict(self) -> dict:
        """Plain-data form (``tubes`` only for a pair)."""
        out = {
            "index": self.index,
            "frequency_hz": self.frequency_hz,
            "plane": self.plane,
            "symmetry": self.symmetry,
            "role": self.role,
        }
        if self.tubes:
            out["tubes"] = self.tubes
        return out


@dataclass(frozen=True)
class StateSpace:
    """Continuous state space ``ẋ = A x + B u``, ``y = C x`` (D = 0), Eq 10."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple[str, ...] = INPUTS
    outputs: tuple[str, ...] = OUTPUTS


@dataclass(frozen=True)
class ReducedModel:
    """A meter design reduced to n modes.

    Attributes
    ----------
    design : Design
    fe : FEModel
    V : ndarray, shape (n_free, n)
        Mass-normalised mode shapes.
    omega_rad_s : ndarray, shape (n,)
    zeta : ndarray, shape (n,)
    G_red, N_red : ndarray, shape (n, n)
        Coriolis matrix per unit flow and flow stiffness per unit Φ², reduced.
    B_act : ndarray, shape (n,)
        Vᵀ·b_act (Eq 7).
    B_a0 : ndarray, shape (n, 6)
        −Vᵀ·M12 (Eq 3).
    C_s : ndarray, shape (2, n)
        Γ_s1·V and Γ_s2·V.
    modes : tuple of ModeInfo
    act_mode : int
        0-based index of the actuation mode.
    """

    design: Design
    fe: FEModel
    V: np.ndarray
    omega_rad_s: np.ndarray
    zeta: np.ndarray
    G_red: np.ndarray
    N_red: np.ndarray
    B_act: np.ndarray
    B_a0: np.ndarray
    C_s: np.ndarray
    modes: tuple[ModeInfo, ...]
    act_mode: int

    @property
    def n_modes(self) -> int:
        """Number of modes kept."""
        return int(self.omega_rad_s.shape[0])

    @property
    def frequencies_hz(self) -> np.ndarray:
        """Undamped zero-flow natural frequencies, Hz."""
        return self.omega_rad_s / (2 * np.pi)

    @property
    def f_act_hz(self) -> float:
        """Zero-flow natural frequency of the actuation mode (ω₃ / 2π)."""
        return float(self.frequencies_hz[self.act_mode])

    @property
    def C_y(self) -> np.ndarray:
        """Rows y_act = ½(Γ_s1 − Γ_s2)V (Eq 8) and y_cor = ½(Γ_s1 + Γ_s2)V (Eq 9)."""
        s1, s2 = self.C_s
        return np.vstack([(s1 - s2) / 2, (s1 + s2) / 2])

    def check_flow(self, mass_flow_kg_s: float) -> float:
        """``mass_flow_kg_s`` as a float, or ValueError when it is not finite or needs a fluid."""
        phi = float(mass_flow_kg_s)
        if not np.isfinite(phi):
            raise ValueError("mass flow must be finite")
        if phi != 0 and self.fe.fluid_mass_per_m <= 0:
            raise ValueError("a mass flow needs a fluid with a density > 0")
        return phi

    def modal_matrices(self, mass_flow_kg_s: float = 0.0):
        """(K_red + Φ²N_red, D_red + Φ G_red) — stiffness and velocity matrices of Eq 6."""
        phi = self.check_flow(mass_flow_kg_s)
        Kr = np.diag(self.omega_rad_s**2) + phi**2 * self.N_red
        Cr = np.diag(2 * self.zeta * self.omega_rad_s) + phi * self.G_red
        return Kr, Cr

    def state_space(self, mass_flow_kg_s: float = 0.0) -> StateSpace:
        """Eq 10 at a given mass flow; state x = [z, ż]."""
        n = self.n_modes
        Kr, Cr = self.modal_matrices(mass_flow_kg_s)
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-Kr, -Cr]])
        B = np.zeros((2 * n, 7))
        B[n:, 0] = self.B_act
        B[n:, 1:] = self.B_a0
        Cy = self.C_y
        C = np.zeros((4, 2 * n))
        C[0:2, :n] = Cy
        C[2:4, :n] = self.C_s
        return StateSpace(A=A, B=B, C=C, D=np.zeros((4, 7)))

    def select_modes(self, keep) -> "ReducedModel":
        """The same model restricted to the modes ``keep`` (0-based indices)."""
        keep = np.asarray(keep, dtype=int)
        ix = np.ix_(keep, keep)
        act = int(np.flatnonzero(keep == self.act_mode)[0])
        modes = tuple(self.modes[i] for i in keep)
        return dataclasses.replace(
            self, V=self.V[:, keep], omega_rad_s=self.omega_rad_s[keep], zeta=self.zeta[keep],
            G_red=self.G_red[ix], N_red=self.N_red[ix], B_act=self.B_act[keep],
            B_a0=self.B_a0[keep], C_s=self.C_s[:, keep], modes=modes, act_mode=act,
        )

    def geometry(self) -> TubeGeometry:
        """Tube geometry and mode shapes for 3D views."""
        mesh = self.fe.mesh
        n_nodes = len(mesh.nodes_m)
        full = np.zeros((6 * n_nodes, self.n_modes))
        full[self.fe.free] = self.V
        full = full.reshape(n_nodes, 6, self.n_modes)
        for end, man in mesh.manifold_links():  # the tube's ends ride on their manifolds
            d = mesh.nodes_m[end] - mesh.nodes_m[man]
            full[end, :3] = full[man, :3] + np.cross(full[man, 3:].T, d).T
        n_tube = n_nodes - mesh.n_manifold_nodes  # the tubes only (a manifold is no tube)
        shapes = full[:n_tube, :3, :].transpose(2, 0, 1)
        return TubeGeometry(
            node_xyz_m=mesh.nodes_m[:n_tube].copy(),
            mode_shapes_xyz=np.ascontiguousarray(shapes),
            sensor_points_m=mesh.nodes_m[list(mesh.sensor_nodes)].copy(),
            actuator_points_m=mesh.nodes_m[list(mesh.actuator_nodes)].copy(),
            strip_starts=tuple(int(i) for i in mesh.tube_starts),
        )


def build_model(design: Design) -> ReducedModel:
    """FE model → modal reduction → reduced model with classified modes.

    See :func:`vmeter.model.cache.cached_model` for the same model from the on-disk cache.
    """
    import scipy.linalg  # slow to import: only when a model is built
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        fe = build_fe(design)
        n = min(design.model.n_modes, fe.M.shape[0])
        mirror = pair_reflection(design, fe)
        if mirror is None:
            w2, V = scipy.linalg.eigh(fe.K, fe.M, subset_by_index=[0, n - 1], driver="gvx")
        else:
            w2, V = _symmetric_pair_modes(fe, mirror, n)
        # deterministic sign: largest component positive
        for i in range(n):
            j = int(np.argmax(np.abs(V[:, i])))
            if V[j, i] < 0:
                V[:, i] = -V[:, i]
        omega = np.sqrt(np.maximum(w2, 0.0))
        G_red = V.T @ fe.G_per_flow @ V
        G_red = 0.5 * (G_red - G_red.T)  # exactly skew (assembly already is, to round-off)
        N_red = V.T @ fe.N_per_flow2 @ V
        N_red = 0.5 * (N_red + N_red.T)
        B_act = V.T @ fe.b_act
        B_a0 = -V.T @ fe.M12
        C_s = np.vstack([fe.c_s1 @ V, fe.c_s2 @ V])
    zeta = design.damping.for_modes(n)
    modes, act = classify_modes(design, fe, V, omega, G_red, B_act, C_s)
    return ReducedModel(
        design=design, fe=fe, V=V, omega_rad_s=omega, zeta=zeta, G_red=G_red, N_red=N_red,
        B_act=B_act, B_a0=B_a0, C_s=C_s, modes=modes, act_mode=act,
    )


def _symmetric_pair_modes(fe: FEModel, reflection, n: int):
    """The first n modes of an exactly symmetric pair, each mirror-symmetric or antisymmetric
    by construction.

    With ``x = [z, ±D z]/√2`` (tube B the mirror image of tube A, or its negative; a flexible
    manifold's DOFs in the matching eigenspace of its own reflection) the eigenproblem splits
    into two of half the size; solving them apart keeps the two classes exactly apart, so a
    casing motion of one class cannot reach a sensor of the other through the round-off of a
    near-degenerate pair of modes.
    """
    import scipy.linalg

    D, D_shared = reflection
    h, k = D.shape[0], D_shared.shape[0]
    if k:
        lam, E = np.linalg.eigh(D_shared)  # eigenvalues ±1
    found = []
    for sign in (1.0, -1.0):
        Q = np.vstack([np.eye(h), sign * D]) / np.sqrt(2.0)
        if k:
            Es = E[:, np.abs(lam - sign) < 0.5]
            Q = np.block([[Q, np.zeros((2 * h, Es.shape[1]))],
                          [np.zeros((k, h)), Es]])
        Kq, Mq = Q.T @ fe.K @ Q, Q.T @ fe.M @ Q
        Kq, Mq = 0.5 * (Kq + Kq.T), 0.5 * (Mq + Mq.T)
        w2, Z = scipy.linalg.eigh(Kq, Mq, subset_by_index=[0, min(n, Q.shape[1]) - 1],
                                  driver="gvx")
        found.append((w2, Q @ Z))
    w2 = np.concatenate([found[0][0], found[1][0]])
    V = np.hstack([found[0][1], found[1][1]])
    order = np.argsort(w2, kind="stable")[:n]
    return w2[order], V[:, order]


def _mirror(fe: FEModel):
    """The reflection x → −x on the free DOFs as (index, sign) arrays: (P v)[idx] = sign·v,
    or None when the mesh is not mirror-symmetric."""
    X = fe.mesh.nodes_m
    n_nodes = len(X)
    signs = np.array([-1, 1, 1, 1, -1, -1], float)  # displacement (−ux, uy, uz); rotation pseudovector
    tol = 1e-6 + 1e-3 * np.ptp(X[:, 0])
    mirrored = X * np.array([-1, 1, 1])
    d2 = ((mirrored[:, None, :] - X[None, :, :]) ** 2).sum(-1)
    k = np.argmin(d2, axis=1)
    if np.any(np.sqrt(d2[np.arange(n_nodes), k]) > tol):
        return None
    full_target = (6 * k[:, None] + np.arange(6)[None, :]).ravel()
    full_sign = np.tile(signs, n_nodes)
    pos = -np.ones(6 * n_nodes, dtype=int)
    pos[fe.free] = np.arange(fe.free.size)
    tgt = pos[full_target[fe.free]]
    if np.any(tgt < 0):
        return None
    return tgt, full_sign[fe.free]


def classify_modes(design, fe, V, omega, G_red, B_act, C_s):
    """Plane, symmetry about the twist axis, and role of each mode."""
    n = V.shape[1]
    ndof_node = 6
    sensor_dir = np.asarray(design.sensors.direction, float)
    sensor_dir /= np.linalg.norm(sensor_dir)
    free = fe.free
    P = _mirror(fe)
    planes, syms = [], []
    for i in range(n):
        full = np.zeros(6 * len(fe.mesh.nodes_m))
        full[free] = V[:, i]
        u = full.reshape(-1, ndof_node)[:, :3]
        along = np.abs(u @ sensor_dir)
        total = np.linalg.norm(u, axis=1)
        planes.append("out-of-plane" if np.sum(along**2) > 0.5 * np.sum(total**2) else "in-plane")
        if P is None:
            syms.append("unknown")
        else:
            idx, sign = P
            pv = np.empty_like(V[:, i])
            pv[idx] = sign * V[:, i]
            s = float(V[:, i] @ fe.M @ pv)
            syms.append("symmetric" if s > 0 else "antisymmetric")
    y_act = 0.5 * (C_s[0] - C_s[1])
    # actuation mode: the one whose static receptance from the actuator to the differential
    # sensor signal, |B_act·y_act|/ω², is largest (the twist mode; unweighted, a stiff high mode
    # that happens to sit under the actuator can win)
    score = np.abs(B_act * y_act) / np.maximum(omega, 1e-9) ** 2
    act = int(np.argmax(score))
    g = np.abs(G_red[:, act])
    coupled = g > 1e-3 * max(g.max(), 1e-300)
    tubes = pair_phases(fe, V)
    modes = []
    for i in range(n):
        if i == act:
            role = "actuation"
        elif coupled[i] and planes[i] == "out-of-plane":
            role = "coriolis"
        else:
            role = "other"
        modes.append(ModeInfo(i + 1, float(omega[i] / (2 * np.pi)), planes[i], syms[i], role,
                              tubes[i]))
    return tuple(modes), act


def pair_phases(fe: FEModel, V: np.ndarray) -> list[str]:
    """How the two tubes of a pair move in each mode ('' for each mode of a single tube).

    With u_A, u_B the node translations of tube A and tube B (nodes at the same place along
    both tubes): 'tube A' or 'tube B' when the other tube holds less than 5 % of the motion
    (Σ|u|²), else by the correlation ρ = Σ u_A·u_B / sqrt(Σ|u_A|²·Σ|u_B|²): 'in-phase' for
    ρ > 0.5 (the tubes move together), 'anti-phase' for ρ < −0.5 (they move against each other:
    the measuring modes), 'mixed' between.
    """
    mesh = fe.mesh
    n = V.shape[1]
    if len(mesh.tube_starts) < 2:
        return [""] * n
    full = np.zeros((6 * len(mesh.nodes_m), n))
    full[fe.free] = V
    u = full.reshape(len(mesh.nodes_m), 6, n)[:, :3, :]
    sa, sb = mesh.tube_slices()
    ua, ub = u[sa], u[sb]
    if ua.shape != ub.shape:  # two tubes meshed differently: resample tube B onto tube A's nodes
        idx = np.rint(np.linspace(0, ub.shape[0] - 1, ua.shape[0])).astype(int)
        ub = ub[idx]
    out = []
    for i in range(n):
        ea, eb = float(np.sum(ua[..., i] ** 2)), float(np.sum(ub[..., i] ** 2))
        if eb < 0.05 * (ea + eb):
            out.append("tube A")
        elif ea < 0.05 * (ea + eb):
            out.append("tube B")
        else:
            rho = float(np.sum(ua[..., i] * ub[..., i])) / np.sqrt(ea * eb)
            out.append("in-phase" if rho > 0.5 else "anti-phase" if rho < -0.5 else "mixed")
    return out
