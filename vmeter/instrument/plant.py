"""The discrete plant: exact zero-order-hold discretisation of Eq 10 in complex-diagonal form.

``A(Φ) = W Λ W⁻¹``; the ZOH step is exact for inputs held over each sample interval.  Only the
eigenvalues with Im λ > 0 are kept (the others are their conjugates), so a 12-mode model is 12
complex states.  When the mass flow changes, the plant is re-discretised and its state carried
over through the physical modal state x = [z, ż] (``x = 2·Re(W_h ξ)``).

A design whose casing sits on a mount is discretised with the casing's states too
(:func:`vmeter.model.mount.mounted_state_space`: x = [z, ż, w, ẇ], one more complex state per
compliant axis, the inputs a0 the floor's acceleration).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from vmeter.errors import DesignError, DesignWarning
from vmeter.frequency.design_check import ZOH_LIMIT, zoh_modes
from vmeter.instrument import _meter_kernels
from vmeter.model.modal import ReducedModel
from vmeter.model.mount import has_mount, mounted_state_space


@dataclass(frozen=True, eq=False)
class DiscreteModal:
    """Half-set complex-diagonal ZOH discretisation of one state space at one flow."""

    mass_flow_kg_s: float
    lam: np.ndarray  # continuous eigenvalues (n,)
    lam_d: np.ndarray  # e^{λT}
    gam: np.ndarray  # (n, 7) input matrix, inputs [M_act, a0(6)]
    c: np.ndarray  # (4, n) outputs [y_act, y_cor, s1, s2]
    c_z: np.ndarray  # (n_modes, n) modal displacements z
    W_h: np.ndarray  # (2n, n) eigenvectors
    W_inv_h: np.ndarray  # (n, 2n) rows of W⁻¹

    @cached_property
    def _parts(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Real and imaginary parts for the kernels, modes padded with zeros to a multiple of
        :data:`~vmeter.instrument._meter_kernels.LANES` (made once per discretisation)."""
        n_pad = _meter_kernels.padded(self.lam_d.shape[0])

        def ri(x):  # x (..., n) → padded (Re, Im), contiguous
            x = np.atleast_1d(x)
            re = np.zeros(x.shape[:-1] + (n_pad,))
            im = np.zeros_like(re)
            re[..., :x.shape[-1]] = x.real
            im[..., :x.shape[-1]] = x.imag
            return re, im

        return {"lam": ri(self.lam_d), "gam": ri(self.gam.T), "c": ri(self.c),
                "c_z": ri(self.c_z)}

    def meter_plant(self, axes=()) -> _meter_kernels.MeterPlant:
        """The coefficients the meter kernel needs, with the casing rows of ``axes`` only
        (indices into [ax, ay, az, rx, ry, rz]; default none)."""
        key = tuple(int(a) for a in axes)
        cache = self.__dict__.setdefault("_meter_plants", {})
        mp = cache.get(key)
        if mp is None:
            mp = cache[key] = self._meter_plant(key)
        return mp

    def _meter_plant(self, axes) -> _meter_kernels.MeterPlant:
        p = self._parts
        g_re, g_im = p["gam"]  # rows: inputs [M_act, a0(6)]
        c_re, c_im = p["c"]  # rows: outputs [y_act, y_cor, s1, s2]
        rows = np.asarray(axes, dtype=np.int64) + 1
        cas_re, cas_im = np.ascontiguousarray(g_re[rows]), np.ascontiguousarray(g_im[rows])
        if not len(axes):  # no moving axis: one zero row (see MeterPlant)
            cas_re, cas_im = np.zeros((1, g_re.shape[1])), np.zeros((1, g_im.shape[1]))
        return _meter_kernels.MeterPlant(
            *p["lam"], g_re[0], g_im[0], c_re[0], c_im[0], c_re[1], c_im[1],
            cas_re, cas_im, *p["c_z"])


def discretise(model: ReducedModel, fs_hz: float, mass_flow_kg_s: float = 0.0) -> DiscreteModal:
    """Exact ZOH discretisation of the model's state space at ``mass_flow_kg_s`` and ``fs_hz``
    (:func:`~vmeter.model.mount.mounted_state_space`: Eq 10, with the casing's states when it
    sits on a mount)."""
    ss = mounted_state_space(model, mass_flow_kg_s)
    lam, W = np.linalg.eig(ss.A)
    Winv = np.linalg.inv(W)
    keep = np.flatnonzero(lam.imag > 0)
    n = model.n_modes
    if keep.size != ss.A.shape[0] // 2:
        if has_mount(model.design):
            raise DesignError("mount: overdamped on an axis; the time-domain meter needs every "
                              "mode of the casing on its mount oscillatory (damping ratio below 1)")
        raise ValueError(
            "the plant has overdamped (real) modes; the complex-diagonal form needs light damping"
        )
    keep = keep[np.argsort(lam.imag[keep])]
    lam_h = lam[keep]
    T = 1.0 / fs_hz
    lam_d = np.exp(lam_h * T)
    gam = ((lam_d - 1.0) / lam_h)[:, None] * (Winv[keep] @ ss.B)
    W_h = W[:, keep]
    c = ss.C @ W_h
    c_z = W_h[:n]
    return DiscreteModal(
        mass_flow_kg_s=float(mass_flow_kg_s), lam=lam_h, lam_d=lam_d,
        gam=np.ascontiguousarray(gam), c=np.ascontiguousarray(c), c_z=np.ascontiguousarray(c_z),
        W_h=W_h, W_inv_h=Winv[keep],
    )


def check_nyquist(model: ReducedModel, fs_hz: float) -> ReducedModel:
    """Drop (with a :class:`~vmeter.errors.DesignWarning`) the modes at or above 0.45·fs, where
    ZOH no longer resolves them; :class:`~vmeter.errors.DesignError` when the actuation mode
    is one of them."""
    limit = ZOH_LIMIT * fs_hz
    keep = zoh_modes(model, fs_hz)
    if keep.size == model.n_modes:
        return model
    if model.act_mode not in keep:
        raise DesignError(
            f"electronics.fs_hz = {fs_hz:g} Hz: the actuation mode ({model.f_act_hz:.1f} Hz) "
            f"is above {ZOH_LIMIT:g}·fs = {limit:.4g} Hz"
        )
    dropped = ", ".join(f"{f:.0f}" for f in model.frequencies_hz[model.frequencies_hz >= limit])
    warnings.warn(DesignWarning(f"dropping modes above {ZOH_LIMIT:g}·fs = {limit:.0f} Hz: "
                                f"{dropped} Hz (electronics.fs_hz = {fs_hz:g} Hz)"), stacklevel=2)
    return model.select_modes(keep)


class DiscretePlant:
    """Streaming discrete plant with its state; re-discretises when the flow changes.

    Parameters
    ----------
    model : ReducedModel
    fs_hz : float
    flow_tol_kg_s : float
        A flow change smaller than this keeps the current discretisation.
    """

    def __init__(self, model: ReducedModel, fs_hz: float, flow_tol_kg_s: float | None = None):
        self.model = check_nyquist(model, fs_hz)
        self.fs_hz = float(fs_hz)
        self.flow_tol_kg_s = (
            1e-6 * model.design.flow.nominal_max_kg_s if flow_tol_kg_s is None else flow_tol_kg_s
        )
        self._cache: dict[float, DiscreteModal] = {}
        self.d = self._get(0.0)
        #: complex modal state ξ as rows [Re ξ, Im ξ] (contiguous rows for the kernels), padded
        #: with zeros (modes that never move) to a multiple of the kernels' vector width
        self.state = np.zeros((2, _meter_kernels.padded(self.n_states)))

    def _get(self, flow: float) -> DiscreteModal:
        d = self._cache.get(flow)
        if d is None:
            if len(self._cache) > 256:
                self._cache.clear()
            d = discretise(self.model, self.fs_hz, flow)
            self._cache[flow] = d
        return d

    @property
    def n_states(self) -> int:
        """Complex states: one per mode, and one per compliant axis of a mounted casing."""
        return int(self.d.lam.shape[0])

    @property
    def flow_kg_s(self) -> float:
        """Mass flow of the discretisation in use, kg/s."""
        return self.d.mass_flow_kg_s

    @property
    def xi(self) -> np.ndarray:
        """The complex modal state ξ (a copy)."""
        n = self.n_states
        return self.state[0, :n] + 1j * self.state[1, :n]

    def physical_state(self) -> np.ndarray:
        """x = [z, ż] (real; [z, ż, w, ẇ] on a mounted casing)."""
        return 2.0 * np.real(self.d.W_h @ self.xi)

    def set_physical_state(self, x: np.ndarray) -> None:
        """Set the modal state from a physical state x = [z, ż] (real; [z, ż, w, ẇ] on a
        mounted casing), at the current flow."""
        xi = self.d.W_inv_h @ np.asarray(x, dtype=float)
        n = self.n_states
        self.state[0, :n] = xi.real
        self.state[1, :n] = xi.imag

    def set_flow(self, mass_flow_kg_s: float) -> None:
        """Switch to the discretisation at another flow, carrying the physical state over."""
        flow = float(mass_flow_kg_s)
        if flow == self.d.mass_flow_kg_s:
            return
        x = self.physical_state()
        self.d = self._get(flow)
        self.set_physical_state(x)

    def run_open_loop(self, u: np.ndarray) -> np.ndarray:
        """Outputs [y_act, y_cor, s1, s2] for inputs u (N, 7) at the current flow."""
        u = np.ascontiguousarray(u, dtype=float)
        if u.ndim != 2 or u.shape[1] != _meter_kernels.PLANT_INPUTS:
            raise ValueError(f"u must have shape (N, {_meter_kernels.PLANT_INPUTS}), got {u.shape}")
        y = np.empty((u.shape[0], _meter_kernels.PLANT_OUTPUTS))
        p = self.d._parts
        _meter_kernels.plant_open_loop(*p["lam"], *p["gam"], *p["c"], self.state[0], self.state[1],
                                 u, y, _meter_kernels.mode_width(self.state.shape[1]))
        return y
