"""Finite-element model of a fluid-conveying tube clamped at both ends to the casing (Eq 1–4, 7–9).

3D Euler–Bernoulli frame elements along the tube's polyline.  Each node has six degrees of
freedom ``[ux, uy, uz, rx, ry, rz]`` (global axes), relative to the casing.  The fluid adds its
mass to the translational mass; the flow adds

* the Coriolis (gyroscopic) matrix ``G = 2·Φ·∫Nᵀ N′ dx`` over the axial and both transverse
  fields (Φ = m_f·v is the mass flow), skew-symmetric after assembly;
* the centrifugal matrix ``−(Φ²/m_f)·∫N′ᵀ N′ dx`` over the transverse fields;
* the geometric stiffness of the steady pre-stress that the flow's own loads put in the tube:
  where the flow turns (at every joint of the polyline) the fluid pushes on the tube with
  ``(Φ²/m_f)·(t_in − t_out)``; a static solve gives the axial force ``N_e`` in each element and
  ``N_e·∫N′ᵀ N′ dx`` is added.  On a bent loop this tension is ≈ Φ²/m_f and cancels the
  centrifugal term; a straight pipe has no turning, no tension, and diverges at the classic
  critical velocity.  One rule for both.

Both flow-dependent stiffness terms scale with Φ², so the model stores them per unit Φ².

A dual-tube design (:class:`~vmeter.model.design.Pair`) assembles both tubes' matrices side by
side (tube A's nodes first, then tube B's), each tube with its share of the flow in G and N,
joins them with the brace bars (frame elements from a node of tube A to the node of tube B at
the same position along the tube), clamps all four ends to the casing (rigid manifolds), and
turns the actuator and sensors into differential ones: the actuator vector is tube A's less
tube B's (equal and opposite forces between the tubes), each sensor row is tube A's
displacement less tube B's at its point.  The model keeps the single tube's inputs and outputs.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from vmeter.errors import DesignError
from vmeter.model.design import Design, point_at_length, tube_path

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(5)
_GAUSS_X = 0.5 * (_GAUSS_X + 1.0)  # on [0, 1]
_GAUSS_W = 0.5 * _GAUSS_W


@dataclass(frozen=True)
class Mesh:
    """Nodes along the tube (or each tube of a pair) and the elements between consecutive nodes
    of one tube."""

    nodes_m: np.ndarray  # (N, 3)
    #: Index of the node at each actuator point and each sensor point (tube A's two, then tube
    #: B's two for a pair).
    actuator_nodes: tuple[int, ...]
    sensor_nodes: tuple[int, ...]
    #: Index of each tube's first node: (0,) for one tube, (0, n_A) for a pair.
    tube_starts: tuple[int, ...] = (0,)
    #: Nodes after the tubes' that are the flexible manifolds (inlet, outlet): 0 or 2.
    n_manifold_nodes: int = 0

    def tube_slices(self) -> list[slice]:
        """The node range of each tube."""
        ends = list(self.tube_starts[1:]) + [len(self.nodes_m) - self.n_manifold_nodes]
        return [slice(a, b) for a, b in zip(self.tube_starts, ends)]

    def manifold_links(self) -> list[tuple[int, int]]:
        """(tube end node, manifold node) for each tube end held by a flexible manifold: the
        inlet ends by the first manifold node, the outlet ends by the second; [] when rigid."""
        if not self.n_manifold_nodes:
            return []
        m_in = len(self.nodes_m) - self.n_manifold_nodes
        return ([(sl.start, m_in) for sl in self.tube_slices()]
                + [(sl.stop - 1, m_in + 1) for sl in self.tube_slices()])


@dataclass(frozen=True)
class FEModel:
    """Assembled matrices on the free degrees of freedom (both end nodes clamped).

    Attributes
    ----------
    mesh : Mesh
    free : ndarray of int
        Indices of the free DOFs in the full ``6·N`` vector.
    M, K : ndarray
        Mass (tube + fluid) and elastic stiffness, M11 and K11 of Eq 1.
    G_per_flow : ndarray
        Coriolis matrix per unit mass flow: C11(Φ) = Φ·G_per_flow.
    N_per_flow2 : ndarray
        Flow stiffness per unit Φ² (centrifugal + steady pre-stress): N11(Φ²) = Φ²·N_per_flow2.
    R : ndarray, shape (n_free, 6)
        Rigid-body influence of the casing motion a0 on the free DOFs; M12 = M·R (Eq 3).
    b_act : ndarray
        Actuator input vector per unit moment, (Γ_act1 − Γ_act2)/r_M (Eq 7).
    c_s1, c_s2 : ndarray
        Sensor output vectors Γ_s1, Γ_s2 (Eq 8–9).
    fluid_mass_per_m : float
        m_f, fluid mass per unit length (kg/m).
    """

    mesh: Mesh
    free: np.ndarray
    M: np.ndarray
    K: np.ndarray
    G_per_flow: np.ndarray
    N_per_flow2: np.ndarray
    R: np.ndarray
    b_act: np.ndarray
    c_s1: np.ndarray
    c_s2: np.ndarray
    fluid_mass_per_m: float

    @property
    def M12(self) -> np.ndarray:
        """Coupling of the casing accelerations into the tube (Eq 3: f_dis = −M12·a0)."""
        return self.M @ self.R


# ---------------------------------------------------------------------------------------------
# Mesh


def build_mesh(design: Design) -> Mesh:
    """Split the tube path into elements no longer than ``tube.element_length_m``.

    Corners are filleted with arcs when ``tube.bend_radius_m > 0``; actuator and sensor points
    become nodes.  For a pair: both tubes' meshes, tube A's nodes shifted by half the spacing
    along the drive direction and tube B's back by as much (:func:`pair_layout`).
    """
    if design.pair is None:
        return _tube_mesh(design, design.tube, ())
    return pair_layout(design)[0]


def tube_centre_line(tube) -> np.ndarray:
    """The polyline a tube is meshed along (its path, its corners filleted), m."""
    path = tube_path(tube)
    if tube.bend_radius_m > 0:
        path = _fillet(path, tube.bend_radius_m, tube.element_length_m)
    return path


@dataclass(frozen=True)
class PairLayout:
    """Where a pair's couplings sit on its mesh.

    Attributes
    ----------
    offset_m : ndarray, shape (3,)
        Tube A's shift from the given path (tube B's is its negative).
    brace_nodes : tuple of (int, int)
        Tube A's and tube B's node of each brace bar.
    added_mass_node : int or None
        Tube B's node carrying ``pair.added_mass_kg``.
    """

    offset_m: np.ndarray
    brace_nodes: tuple[tuple[int, int], ...]
    added_mass_node: int | None


def pair_layout(design: Design) -> tuple[Mesh, PairLayout]:
    """The mesh of a pair's two tubes and where its brace bars and added mass sit."""
    pr = design.pair
    tube_a, tube_b = design.tube, pr.tube_b_or(design.tube)
    line_a, line_b = tube_centre_line(tube_a), tube_centre_line(tube_b)
    braces_a = [point_at_length(line_a, s) for s in pr.brace_bars_m]
    braces_b = [point_at_length(line_b, s) for s in pr.brace_bars_m]
    mass_b = [point_at_length(line_b, pr.added_mass_at_m)] if pr.added_mass_kg > 0 else []
    mesh_a = _tube_mesh(design, tube_a, braces_a)
    mesh_b = _tube_mesh(design, tube_b, braces_b + mass_b)
    e = np.asarray(design.actuator.direction, float)
    offset = 0.5 * pr.spacing_m * e / np.linalg.norm(e)
    n_a = len(mesh_a.nodes_m)
    nodes = np.vstack([mesh_a.nodes_m + offset, mesh_b.nodes_m - offset])
    n_tube_nodes = len(nodes)
    n_man = 0
    if pr.flexible_manifolds:  # each manifold midway between the two tubes' ends it holds
        inlet = 0.5 * (nodes[0] + nodes[n_a])
        outlet = 0.5 * (nodes[n_a - 1] + nodes[-1])
        nodes = np.vstack([nodes, inlet, outlet])
        n_man = 2
    mesh = Mesh(nodes_m=nodes,
                actuator_nodes=mesh_a.actuator_nodes + tuple(n_a + i for i in mesh_b.actuator_nodes),
                sensor_nodes=mesh_a.sensor_nodes + tuple(n_a + i for i in mesh_b.sensor_nodes),
                tube_starts=(0, n_a), n_manifold_nodes=n_man)

    def nearest(m, p):
        return int(np.argmin(np.linalg.norm(m.nodes_m - np.asarray(p), axis=1)))

    ends = {0, n_a - 1, n_a, n_tube_nodes - 1}
    brace = tuple((nearest(mesh_a, pa), n_a + nearest(mesh_b, pb))
                  for pa, pb in zip(braces_a, braces_b))
    if any(i in ends for b in brace for i in b):
        raise DesignError("pair.brace_bars_m: a brace bar sits on a clamped end of a tube; "
                          "move it along the tube")
    if len(set(brace)) != len(brace):
        raise DesignError("pair.brace_bars_m: two brace bars fall on one FE node (or on one "
                          "place where the tube passes twice); move them apart")
    mass = n_a + nearest(mesh_b, mass_b[0]) if mass_b else None
    if mass in ends:
        raise DesignError("pair.added_mass_at_m: the mass sits on a clamped end of tube B")
    return mesh, PairLayout(offset_m=offset, brace_nodes=brace, added_mass_node=mass)


def _tube_mesh(design: Design, tube, extra_points) -> Mesh:
    """One tube's mesh: actuator and sensor points and ``extra_points`` become nodes."""
    path = tube_centre_line(tube)
    specials = [np.asarray(p, float) for p in design.actuator.points_m + design.sensors.points_m]
    extras = [np.asarray(p, float) for p in extra_points]
    h = tube.element_length_m
    nodes = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        ab = b - a
        length = float(np.linalg.norm(ab))
        # break points along this segment: the special points that lie on it
        cuts = [0.0, 1.0]
        for p in specials:
            s = float(np.dot(p - a, ab) / length**2)
            if 1e-9 < s < 1 - 1e-9 and np.linalg.norm(a + s * ab - p) < 1e-6 + 0.5 * tube.outer_diameter_m:
                cuts.append(s)
        for p in extras:  # a brace bar or mass: a node of its own unless one is within 1 µm
            s = float(np.dot(p - a, ab) / length**2)
            if (1e-9 < s < 1 - 1e-9 and np.linalg.norm(a + s * ab - p) < 1e-6
                    and min(abs(s - c) for c in cuts) * length > 1e-6):
                cuts.append(s)
        cuts = sorted(set(cuts))
        for s0, s1 in zip(cuts[:-1], cuts[1:]):
            n = max(1, int(np.ceil((s1 - s0) * length / h - 1e-9)))
            for k in range(1, n + 1):
                nodes.append(a + (s0 + (s1 - s0) * k / n) * ab)
    nodes = np.asarray(nodes)

    def nearest(p):
        return int(np.argmin(np.linalg.norm(nodes - np.asarray(p), axis=1)))

    act = tuple(nearest(p) for p in design.actuator.points_m)
    sen = tuple(nearest(p) for p in design.sensors.points_m)
    ends = (0, len(nodes) - 1)
    for name, pair in (("actuator", act), ("sensors", sen)):
        if pair[0] == pair[1]:
            raise DesignError(f"{name}.points_m: both points fall on the same FE node; "
                              "move them apart or use shorter tube.element_length_m")
        if any(i in ends for i in pair):
            raise DesignError(f"{name}.points_m: a point sits on a clamped end of the tube, "
                              "where it cannot move")
    return Mesh(nodes_m=nodes, actuator_nodes=act, sensor_nodes=sen)


def _fillet(path: np.ndarray, radius: float, h: float) -> np.ndarray:
    """Replace each interior corner by a circular arc of the given radius."""
    out = [path[0]]
    for i in range(1, len(path) - 1):
        p0, p1, p2 = path[i - 1], path[i], path[i + 1]
        t1 = (p1 - p0) / np.linalg.norm(p1 - p0)
        t2 = (p2 - p1) / np.linalg.norm(p2 - p1)
        cos_a = float(np.clip(np.dot(t1, t2), -1, 1))
        turn = np.arccos(cos_a)
        if turn < 1e-6:
            out.append(p1)
            continue
        d = radius * np.tan(turn / 2)
        d = min(d, 0.45 * np.linalg.norm(p1 - p0), 0.45 * np.linalg.norm(p2 - p1))
        r = d / np.tan(turn / 2)
        a, b = p1 - d * t1, p1 + d * t2
        n_arc = max(2, int(np.ceil(r * turn / h)))
        normal = t2 - t1
        normal /= np.linalg.norm(normal)
        centre = a + r * normal
        u0 = (a - centre) / r
        axis = np.cross(t1, t2)
        axis /= np.linalg.norm(axis)
        for k in range(n_arc + 1):
            phi = turn * k / n_arc
            u = u0 * np.cos(phi) + np.cross(axis, u0) * np.sin(phi)
            out.append(centre + r * u)
        _ = b
    out.append(path[-1])
    return np.asarray(out)


# ---------------------------------------------------------------------------------------------
# Element matrices (local axes: x along the element)


def _shape(xi: float, L: float):
    """Shape-function rows for u, v, w, θx and their x-derivatives (1/L scaled), 12 local DOFs."""
    H = np.array([1 - 3 * xi**2 + 2 * xi**3, L * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3, L * (-(xi**2) + xi**3)])
    dH = np.array([-6 * xi + 6 * xi**2, L * (1 - 4 * xi + 3 * xi**2), 6 * xi - 6 * xi**2, L * (-2 * xi + 3 * xi**2)]) / L
    ddH = np.array([-6 + 12 * xi, L * (-4 + 6 * xi), 6 - 12 * xi, L * (-2 + 6 * xi)]) / L**2
    lin = np.array([1 - xi, xi])
    dlin = np.array([-1.0, 1.0]) / L

    def row(vals, idx, signs=None):
        r = np.zeros(12)
        r[idx] = vals if signs is None else vals * signs
        return r

    iv, iw, iu, itx = [1, 5, 7, 11], [2, 4, 8, 10], [0, 6], [3, 9]
    sw = np.array([1.0, -1.0, 1.0, -1.0])  # w = H1 w1 − H2 θy1 + H3 w2 − H4 θy2
    N = np.vstack([row(lin, iu), row(H, iv), row(H, iw, sw)])
    dN = np.vstack([row(dlin, iu), row(dH, iv), row(dH, iw, sw)])
    ddN = np.vstack([row(ddH, iv), row(ddH, iw, sw)])
    Nt = row(lin, itx)
    dNt = row(dlin, itx)
    return N, dN, ddN, Nt, dNt


def element_matrices(L, EA, EI, GJ, mass_per_m, rot_inertia_per_m):
    """Local 12×12 matrices of one element.

    Returns
    -------
    k, m : elastic stiffness and consistent mass
    g : ∫Nᵀ N′ dx over the u, v, w fields (Coriolis, per unit 2Φ)
    kg : ∫N′ᵀ N′ dx over the v, w fields (geometric/centrifugal stiffness per unit force)
    """
    k = np.zeros((12, 12))
    m = np.zeros((12, 12))
    g = np.zeros((12, 12))
    kg = np.zeros((12, 12))
    for xi, wq in zip(_GAUSS_X, _GAUSS_W):
        N, dN, ddN, Nt, dNt = _shape(xi, L)
        w = wq * L
        k += w * (EA * np.outer(dN[0], dN[0]) + EI * (ddN.T @ ddN) + GJ * np.outer(dNt, dNt))
        m += w * (mass_per_m * (N.T @ N) + rot_inertia_per_m * np.outer(Nt, Nt))
        g += w * (N.T @ dN)
        kg += w * (dN[1:].T @ dN[1:])
    return k, m, g, kg


def _rotation(e1: np.ndarray) -> np.ndarray:
    """Rows: local axes in global coordinates (circular section: any e2 ⟂ e1 will do)."""
    ref = np.array([0.0, 1.0, 0.0]) if abs(e1[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e2 = ref - np.dot(ref, e1) * e1
    e2 /= np.linalg.norm(e2)
    e3 = np.cross(e1, e2)
    return np.vstack([e1, e2, e3])


# ---------------------------------------------------------------------------------------------
# Assembly


def build_fe(design: Design, mesh: Mesh | None = None) -> FEModel:
    """Assemble M11, K11, G, N(Φ²), M12 (via R), Γ_act and Γ_s for a design."""
    if design.pair is not None:
        return _build_pair_fe(design)
    mesh = build_mesh(design) if mesh is None else mesh
    X = mesh.nodes_m
    n_nodes = len(X)
    ndof = 6 * n_nodes
    K, M, G, N_per_flow2, m_f = tube_matrices(design, design.tube, X)
    free = np.r_[6:ndof - 6]
    R = _casing_influence(design, X)

    a1, a2 = mesh.actuator_nodes
    r_M = float(np.linalg.norm(X[a1] - X[a2]))
    b_act = (_point_vector(ndof, a1, design.actuator.direction)
             - _point_vector(ndof, a2, design.actuator.direction)) / r_M
    s1, s2 = mesh.sensor_nodes
    c_s1 = _point_vector(ndof, s1, design.sensors.direction)
    c_s2 = _point_vector(ndof, s2, design.sensors.direction)

    fx = np.ix_(free, free)
    return FEModel(
        mesh=mesh,
        free=free,
        M=M[fx],
        K=K[fx],
        G_per_flow=G[fx],
        N_per_flow2=N_per_flow2[fx],
        R=R[free],
        b_act=b_act[free],
        c_s1=c_s1[free],
        c_s2=c_s2[free],
        fluid_mass_per_m=m_f,
    )


def _point_vector(ndof: int, node: int, direction) -> np.ndarray:
    """A unit force at (or the displacement along ``direction`` of) one node, full DOFs."""
    v = np.zeros(ndof)
    d = np.asarray(direction, float)
    v[6 * node : 6 * node + 3] = d / np.linalg.norm(d)
    return v


def _casing_influence(design: Design, X: np.ndarray) -> np.ndarray:
    """R, full DOFs × 6: the rigid-body motion of every node for a0 = [a_x … α_z] about the
    design's reference point."""
    r0 = np.asarray(design.model.reference_point_m, float)
    n_nodes = len(X)
    R = np.zeros((6 * n_nodes, 6))
    for j in range(n_nodes):
        dx, dy, dz = X[j] - r0
        R[6 * j : 6 * j + 3, 0:3] = np.eye(3)
        # u = θ × d = −[d]× θ
        R[6 * j : 6 * j + 3, 3:6] = -np.array([[0, -dz, dy], [dz, 0, -dx], [-dy, dx, 0]])
        R[6 * j + 3 : 6 * j + 6, 3:6] = np.eye(3)
    return R


def tube_matrices(design: Design, tube, X: np.ndarray):
    """One tube's K, M, G (per unit Φ) and N (per unit Φ²) on all its nodes' DOFs, clamped at
    both ends for the pre-stress solve, and its fluid mass per metre.

    Parameters
    ----------
    design : Design
        Material and fluid.
    tube : Tube
        Section (outer diameter, wall).
    X : ndarray, shape (N, 3)
        The tube's nodes, in order along it.

    Returns
    -------
    K, M, G_per_flow, N_per_flow2 : ndarray, shape (6N, 6N)
    fluid_mass_per_m : float
    """
    mat = design.material
    ro, ri = tube.outer_diameter_m / 2, tube.inner_diameter_m / 2
    A = np.pi * (ro**2 - ri**2)
    I = np.pi / 4 * (ro**4 - ri**4)
    J = 2 * I
    A_f = np.pi * ri**2
    m_f = design.fluid.density_kg_m3 * A_f
    EA, EI, GJ = mat.youngs_modulus_pa * A, mat.youngs_modulus_pa * I, mat.shear_modulus_pa * J
    mass_per_m = mat.density_kg_m3 * A + m_f
    rot_inertia = mat.density_kg_m3 * J

    n_nodes = len(X)
    ndof = 6 * n_nodes
    K = np.zeros((ndof, ndof))
    M = np.zeros((ndof, ndof))
    G = np.zeros((ndof, ndof))
    Kg_elems = []  # (dofs, T-transformed unit kg, e1 axis, L)
    Kc = np.zeros((ndof, ndof))
    cache: dict[float, tuple] = {}
    tangents = []
    for e in range(n_nodes - 1):
        d = X[e + 1] - X[e]
        L = float(np.linalg.norm(d))
        e1 = d / L
        tangents.append(e1)
        key = round(L, 12)
        if key not in cache:
            cache[key] = element_matrices(L, EA, EI, GJ, mass_per_m, rot_inertia)
        k, m, g, kg = cache[key]
        lam = _rotation(e1)
        T = np.kron(np.eye(4), lam)
        dofs = np.r_[6 * e : 6 * e + 12]
        ix = np.ix_(dofs, dofs)
        K[ix] += T.T @ k @ T
        M[ix] += T.T @ m @ T
        G[ix] += T.T @ g @ T
        kgT = T.T @ kg @ T
        Kc[ix] += kgT
        Kg_elems.append((dofs, kgT, e1, L))

    free = np.r_[6:ndof - 6]
    Kf = K[np.ix_(free, free)]

    # Steady flow loads per unit Φ²: at every joint the flow turns, pushing the tube with
    # (t_in − t_out)/m_f; a static solve gives the pre-stress (tension) in each element.
    N_per_flow2 = np.zeros((ndof, ndof))
    if m_f > 0:
        F = np.zeros(ndof)
        for j in range(1, n_nodes - 1):
            F[6 * j : 6 * j + 3] = (tangents[j - 1] - tangents[j]) / m_f
        u = np.zeros(ndof)
        import scipy.linalg  # on first build (a cached model needs no scipy.linalg)

        with warnings.catch_warnings():
            # axial (EA/L) and bending (EI/L³) stiffness differ by ~1e8: K is ill-conditioned
            # by construction, yet the solve is accurate (checked against the loop's Φ²/m_f)
            warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
            u[free] = scipy.linalg.solve(Kf, F[free], assume_a="sym")
        for dofs, kgT, e1, L in Kg_elems:
            ue = u[dofs]
            tension = EA / L * float(np.dot(e1, ue[6:9] - ue[0:3]))
            N_per_flow2[np.ix_(dofs, dofs)] += tension * kgT
        N_per_flow2 -= Kc / m_f  # centrifugal: −m_f·v² = −Φ²/m_f
    # Coriolis: C(Φ) = 2Φ·∫NᵀN′
    G *= 2.0
    return K, M, G, N_per_flow2, m_f


def _build_pair_fe(design: Design) -> FEModel:
    """Both tubes of a pair, side by side, joined by the brace bars (module docstring)."""
    pr = design.pair
    mesh, layout = pair_layout(design)
    X = mesh.nodes_m
    ndof = 6 * len(X)
    K = np.zeros((ndof, ndof))
    M = np.zeros((ndof, ndof))
    G = np.zeros((ndof, ndof))
    N_per_flow2 = np.zeros((ndof, ndof))
    m_fs = []
    for tube, sl, frac in zip((design.tube, pr.tube_b_or(design.tube)), mesh.tube_slices(),
                              pr.flow_fractions):
        k, m, g, n, m_f = tube_matrices(design, tube, X[sl])
        dofs = np.r_[6 * sl.start : 6 * sl.stop]
        ix = np.ix_(dofs, dofs)
        K[ix], M[ix] = k, m
        G[ix] = frac * g  # the tube's flow is frac·Φ
        N_per_flow2[ix] = frac**2 * n
        m_fs.append(m_f)
    # brace bars: a solid round bar of the tube's material from tube A's node to tube B's
    mat = design.material
    dia = pr.brace_bar_diameter_m
    A = np.pi * dia**2 / 4
    I = np.pi * dia**4 / 64
    for ia, ib in layout.brace_nodes:
        d = X[ib] - X[ia]
        L = float(np.linalg.norm(d))
        k, m, _, _ = element_matrices(L, mat.youngs_modulus_pa * A, mat.youngs_modulus_pa * I,
                                      mat.shear_modulus_pa * 2 * I, mat.density_kg_m3 * A,
                                      mat.density_kg_m3 * 2 * I)
        T = np.kron(np.eye(4), _rotation(d / L))
        dofs = np.r_[6 * ia : 6 * ia + 6, 6 * ib : 6 * ib + 6]
        ix = np.ix_(dofs, dofs)
        K[ix] += T.T @ k @ T
        M[ix] += T.T @ m @ T
    if layout.added_mass_node is not None:
        j = layout.added_mass_node
        M[6 * j : 6 * j + 3, 6 * j : 6 * j + 3] += pr.added_mass_kg * np.eye(3)
    clamped = set()
    for sl in mesh.tube_slices():  # every tube end: moves with the casing, or its manifold
        clamped.update(range(6 * sl.start, 6 * sl.start + 6))
        clamped.update(range(6 * (sl.stop - 1), 6 * sl.stop))
    free = np.array([i for i in range(ndof) if i not in clamped])
    R = _casing_influence(design, X)
    if mesh.n_manifold_nodes:
        _manifold_springs(pr, mesh, K, M)

    a_dir, s_dir = design.actuator.direction, design.sensors.direction
    a1, a2, b1, b2 = mesh.actuator_nodes
    r_M = float(np.linalg.norm(X[a1] - X[a2]))
    b_act = (_point_vector(ndof, a1, a_dir) - _point_vector(ndof, a2, a_dir)
             - _point_vector(ndof, b1, a_dir) + _point_vector(ndof, b2, a_dir)) / r_M
    s1, s2, t1, t2 = mesh.sensor_nodes
    c_s1 = _point_vector(ndof, s1, s_dir) - _point_vector(ndof, t1, s_dir)
    c_s2 = _point_vector(ndof, s2, s_dir) - _point_vector(ndof, t2, s_dir)
    if mesh.n_manifold_nodes:  # each end rides rigidly on its manifold: condense it out
        T = manifold_condensation(mesh, free)
        M, K, G, N_per_flow2 = (np.asarray(T.T @ (T.T @ A.T).T) for A in (M, K, G, N_per_flow2))
        fx = slice(None)
    else:
        fx = np.ix_(free, free)
    return FEModel(mesh=mesh, free=free, M=M[fx], K=K[fx], G_per_flow=G[fx],
                   N_per_flow2=N_per_flow2[fx], R=R[free], b_act=b_act[free], c_s1=c_s1[free],
                   c_s2=c_s2[free], fluid_mass_per_m=float(m_fs[0]))


def _rigid_link(x_from: np.ndarray, x_to: np.ndarray) -> np.ndarray:
    """6×6: the DOFs of a point at ``x_to`` rigidly joined to a node at ``x_from``
    (u = u₀ + θ₀ × d, θ = θ₀)."""
    dx, dy, dz = x_to - x_from
    L = np.eye(6)
    L[0:3, 3:6] = -np.array([[0, -dz, dy], [dz, 0, -dx], [-dy, dx, 0]])
    return L


def manifold_condensation(mesh: Mesh, free: np.ndarray):
    """T (all DOFs × free DOFs, sparse): every DOF from the free ones, each tube end held by
    its flexible manifold as a rigid link (``q_all = T @ q_free``)."""
    import scipy.sparse

    ndof = 6 * len(mesh.nodes_m)
    pos = -np.ones(ndof, dtype=int)
    pos[free] = np.arange(free.size)
    rows, cols, vals = list(free), list(range(free.size)), [1.0] * free.size
    X = mesh.nodes_m
    for end, man in mesh.manifold_links():
        L = _rigid_link(X[man], X[end])
        for i in range(6):
            for j in range(6):
                if L[i, j] != 0.0:
                    rows.append(6 * end + i)
                    cols.append(int(pos[6 * man + j]))
                    vals.append(float(L[i, j]))
    return scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(ndof, free.size))


def _manifold_springs(pr, mesh: Mesh, K: np.ndarray, M: np.ndarray) -> None:
    """Each flexible manifold's springs to the casing and its mass and inertia (in place)."""
    k = np.concatenate([pr.manifold_stiffness_n_m, pr.manifold_stiffness_n_m_rad])
    m = np.concatenate([np.full(3, pr.manifold_mass_kg), pr.manifold_inertia_kg_m2])
    first = len(mesh.nodes_m) - mesh.n_manifold_nodes
    for node in range(first, len(mesh.nodes_m)):
        d = np.arange(6 * node, 6 * node + 6)
        K[d, d] += k
        M[d, d] += m


def pair_reflection(design: Design, fe: FEModel) -> tuple[np.ndarray, np.ndarray] | None:
    """The mirror symmetry of an exactly symmetric pair, or None.

    A pair of two equal tubes, each in a plane normal to the drive direction e, with equal
    flows and no added mass, is its own mirror image in the mid-plane between the tubes: tube
    A's node j maps to tube B's node j, a displacement u to H·u and a rotation θ to −H·θ (a
    pseudovector), H = I − 2·e·eᵀ; a flexible manifold (on the mid-plane) maps to itself.

    Returns
    -------
    D : ndarray, shape (h, h)
        With h tube A's free DOFs: tube B's free DOFs of the mirror image of ``x_A`` are
        ``D @ x_A``.
    D_shared : ndarray, shape (k, k)
        The same for the manifolds' DOFs (the last k free DOFs; k = 0 for rigid manifolds).
    """
    pr = design.pair
    if pr is None or (pr.tube_b is not None and pr.tube_b != design.tube):
        return None
    if pr.flow_fractions[0] != pr.flow_fractions[1] or pr.added_mass_kg > 0:
        return None
    e = np.asarray(design.actuator.direction, float)
    e = e / np.linalg.norm(e)
    if np.ptp(tube_centre_line(design.tube) @ e) > 1e-12:  # not a planar tube normal to e
        return None
    k = 6 * fe.mesh.n_manifold_nodes
    h = (fe.free.size - k) // 2
    if fe.free.size != 2 * h + k:
        return None
    H = np.eye(3) - 2.0 * np.outer(e, e)
    node = np.zeros((6, 6))
    node[:3, :3], node[3:, 3:] = H, -H
    return np.kron(np.eye(h // 6), node), np.kron(np.eye(k // 6), node)
