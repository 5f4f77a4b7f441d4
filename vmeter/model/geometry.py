"""Tube geometry: rest shape, mode shapes, sensor and actuator points (what a 3D view draws)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TubeGeometry:
    """What the view needs to draw the tube moving (built by the model).

    Attributes
    ----------
    node_xyz_m : ndarray, shape (N, 3)
        FE node positions, in order along the tube (one line strip).
    mode_shapes_xyz : ndarray, shape (n_modes, N, 3)
        Node translation per unit modal coordinate.
    sensor_points_m, actuator_points_m : ndarray, shape (k, 3)
        Two points for one tube; for a pair tube A's two, then tube B's.
    strip_starts : tuple of int
        Index of the first node of each tube: ``(0,)`` for one tube, ``(0, n_A)`` for a pair
        (each tube is its own line strip).
    """

    node_xyz_m: np.ndarray
    mode_shapes_xyz: np.ndarray
    sensor_points_m: np.ndarray
    actuator_points_m: np.ndarray
    strip_starts: tuple[int, ...] = (0,)

    def __post_init__(self):
        nodes = np.asarray(self.node_xyz_m, dtype=float)
        modes = np.asarray(self.mode_shapes_xyz, dtype=float)
        if nodes.ndim != 2 or nodes.shape[1] != 3 or nodes.shape[0] < 2:
            raise ValueError(f"node_xyz_m must have shape (N>=2, 3), got {nodes.shape}")
        if modes.ndim != 3 or modes.shape[1:] != nodes.shape:
            raise ValueError(f"mode_shapes_xyz must have shape (n_modes, {nodes.shape[0]}, 3), "
                             f"got {modes.shape}")
        for name in ("sensor_points_m", "actuator_points_m"):
            p = np.asarray(getattr(self, name), dtype=float)
            if p.ndim != 2 or p.shape[1] != 3:
                raise ValueError(f"{name} must have shape (k, 3), got {p.shape}")

    def strips(self) -> list[slice]:
        """The node range of each tube (one line strip each)."""
        n = np.asarray(self.node_xyz_m).shape[0]
        ends = list(self.strip_starts[1:]) + [n]
        return [slice(a, b) for a, b in zip(self.strip_starts, ends)]

    @property
    def n_modes(self) -> int:
        """Number of mode shapes."""
        return int(np.asarray(self.mode_shapes_xyz).shape[0])

    def size_m(self) -> float:
        """Largest extent of the rest shape, metres."""
        nodes = np.asarray(self.node_xyz_m, dtype=float)
        return float(np.max(np.ptp(nodes, axis=0)))

    def nearest_nodes(self, points_m: np.ndarray) -> np.ndarray:
        """Index of the node nearest to each point."""
        nodes = np.asarray(self.node_xyz_m, dtype=float)
        d = np.linalg.norm(nodes[None, :, :] - np.asarray(points_m, float)[:, None, :], axis=2)
        return np.argmin(d, axis=1)

    def displacement(self, z_modal: np.ndarray, modes: np.ndarray | None = None) -> np.ndarray:
        """Node displacements ``Σ_i z_i · φ_i`` for each row of ``z_modal``.

        Parameters
        ----------
        z_modal : ndarray, shape (m, n)
            Modal coordinates; only the first ``min(n, n_modes)`` are used.
        modes : ndarray of int, optional
            Use only these mode indices (others are taken as zero).

        Returns
        -------
        ndarray, shape (m, N, 3)
        """
        z = np.atleast_2d(np.asarray(z_modal, dtype=float))
        phi = np.asarray(self.mode_shapes_xyz, dtype=float)
        k = min(z.shape[1], phi.shape[0])
        z, phi = z[:, :k], phi[:k]
        if modes is not None:
            mask = np.zeros(k, dtype=bool)
            mask[[i for i in modes if i < k]] = True
            z = z * mask
        return np.einsum("mi,inc->mnc", z, phi)
