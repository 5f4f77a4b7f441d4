"""Log a virtual meter to one Rerun recording stream: the model once, the blocks as they come.

All series go out with ``send_columns`` (one call per entity per block) on the integer-nanosecond
:data:`~vmeter.view.layout.TIMELINE`; a stream meant for a live viewer can be thinned
(``raw_max_hz``, ``out_max_hz``, ``tube_max_hz``) by keeping every k-th sample of the global
sample count, so the kept samples are the recorded values, at their own times.
"""

from __future__ import annotations

import math

import numpy as np
import rerun as rr

from vmeter.instrument.block import AXES, CompensationBlock, MeterBlock
from vmeter.model.geometry import TubeGeometry
from vmeter.view import layout as L

_COLORS = {
    "s1": (31, 119, 180), "s2": (255, 127, 14), "re": (44, 160, 44), "im": (214, 39, 40),
    "reading": (31, 119, 180), "true": (40, 40, 40),
}
_AXIS_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
                (140, 86, 75)]
#: Largest exaggerated tube deflection, as a fraction of the tube's size.
_DEFLECTION_FRACTION = 0.12


def decimation_step(rate_hz: float, max_hz: float | None) -> int:
    """Smallest integer step that brings ``rate_hz`` to at most ``max_hz`` (1 if no limit)."""
    if max_hz is None or rate_hz <= max_hz:
        return 1
    return int(math.ceil(rate_hz / max_hz - 1e-9))


def keep_mask(t0_ns: int, dt_ns: int, n: int, step: int) -> np.ndarray:
    """Samples whose global index ``t_ns / dt_ns`` is a multiple of ``step``."""
    if step <= 1 or n == 0:
        return np.ones(n, dtype=bool)
    k0 = int(round(t0_ns / dt_ns))
    return (k0 + np.arange(n, dtype=np.int64)) % step == 0


def merge_blocks(blocks) -> MeterBlock:
    """One block holding consecutive ``blocks`` (for sending a live viewer fewer, larger chunks).

    Parameters
    ----------
    blocks : sequence of MeterBlock
        Consecutive blocks of one run (same sample intervals).
    """
    blocks = list(blocks)
    if len(blocks) == 1:
        return blocks[0]
    first = blocks[0]
    with_out = [b for b in blocks if b.n_out]
    out0 = with_out[0] if with_out else first

    def cat(name):
        return np.concatenate([np.asarray(getattr(b, name)) for b in blocks])

    z = [np.asarray(b.z_modal) for b in blocks if b.n_out]
    return MeterBlock(
        seq=first.seq, t0_ns=first.t0_ns, dt_ns=first.dt_ns,
        s1_m=cat("s1_m"), s2_m=cat("s2_m"), m_act_nm=cat("m_act_nm"), a0=cat("a0"),
        flow_true_kg_s=cat("flow_true_kg_s"), out_t0_ns=out0.out_t0_ns, out_dt_ns=out0.out_dt_ns,
        drive_freq_hz=cat("drive_freq_hz"), drive_gain_nm=cat("drive_gain_nm"),
        locked=cat("locked"), y_act=cat("y_act"), y_cor=cat("y_cor"), dphi_rad=cat("dphi_rad"),
        flow_reading_kg_s=cat("flow_reading_kg_s"),
        z_modal=np.concatenate(z) if z else np.asarray(first.z_modal),
        events=tuple(e for b in blocks for e in b.events),
        density_kg_m3=(None if any(b.density_kg_m3 is None for b in blocks)
                       else cat("density_kg_m3")),
        comp=_merge_comp(blocks),
    )


def _merge_comp(blocks):
    """The blocks' compensation streams in one (None unless every block has them)."""
    comps = [b.comp for b in blocks]
    if any(c is None for c in comps):
        return None
    w = [np.asarray(c.weights) for c in comps if np.size(c.weights)]
    return CompensationBlock(
        kind=comps[0].kind,
        s1_pred_m=np.concatenate([c.s1_pred_m for c in comps]),
        s2_pred_m=np.concatenate([c.s2_pred_m for c in comps]),
        y_cor_residual_m=np.concatenate([c.y_cor_residual_m for c in comps]),
        weights=np.concatenate(w) if w else np.asarray(comps[0].weights))


def _time(t_ns: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(L.TIMELINE, duration=np.asarray(t_ns, np.int64).astype("timedelta64[ns]"))]


def _scalars(rec: rr.RecordingStream, path: str, t_ns: np.ndarray, values: np.ndarray) -> None:
    """One scalar series (values shape (m,)) or several (shape (m, k)) in one send_columns."""
    v = np.asarray(values, dtype=np.float64)
    if v.shape[0] == 0:
        return
    if v.ndim == 1:
        col = rr.Scalars.columns(scalars=v)
    else:
        col = rr.Scalars.columns(scalars=v.reshape(-1)).partition(np.full(v.shape[0], v.shape[1]))
    rec.send_columns(path, indexes=_time(t_ns), columns=col)


class MeterView:
    """Writes one meter's streams and model to a recording stream, in the vmeter layout.

    Parameters
    ----------
    rec : rerun.RecordingStream
        Where to log (its sinks decide: file, gRPC server, viewer).
    raw_max_hz : float, optional
        Upper limit of the full-rate streams (s1, s2, a0); ``None`` keeps every sample.
    out_max_hz : float, optional
        Upper limit of the output-rate streams.
    tube_max_hz : float, optional
        Upper limit of the 3D tube updates.
    casing_max_hz : float, optional
        Upper limit of the casing acceleration stream (default: ``raw_max_hz``).
    """

    def __init__(self, rec: rr.RecordingStream, *, raw_max_hz: float | None = None,
                 out_max_hz: float | None = None, tube_max_hz: float | None = None,
                 casing_max_hz: float | None = None):
        self.rec = rec
        self.raw_max_hz = raw_max_hz
        self.casing_max_hz = raw_max_hz if casing_max_hz is None else casing_max_hz
        self.out_max_hz = out_max_hz
        self.tube_max_hz = tube_max_hz
        self.geometry: TubeGeometry | None = None
        self._exaggeration: tuple[float, float] | None = None
        self._drive_mode: int | None = None
        self._offsets: dict[str, np.ndarray] = {}
        self._sensor_nodes = self._actuator_nodes = None
        self._styles_logged = False

    # ---------------------------------------------------------------- static
    def log_styles(self) -> None:
        """Series names and colours (static)."""
        rec = self.rec
        rec.log(L.RAW_S1, rr.SeriesLines(names="s1", colors=_COLORS["s1"]), static=True)
        rec.log(L.RAW_S2, rr.SeriesLines(names="s2", colors=_COLORS["s2"]), static=True)
        for path, who in ((L.Y_ACT, "y_act"), (L.Y_COR, "y_cor")):
            rec.log(path, rr.SeriesLines(names=[f"Re {who}", f"Im {who}"],
                                         colors=[_COLORS["re"], _COLORS["im"]]), static=True)
        rec.log(L.DRIVE_FREQ, rr.SeriesLines(names="f_drive"), static=True)
        rec.log(L.DRIVE_GAIN, rr.SeriesLines(names="gain"), static=True)
        rec.log(L.DRIVE_LOCK, rr.SeriesLines(names="locked"), static=True)
        rec.log(L.DENSITY, rr.SeriesLines(names="density", colors=_COLORS["reading"]), static=True)
        rec.log(L.DPHI, rr.SeriesLines(names="Δφ"), static=True)
        rec.log(L.FLOW_READING, rr.SeriesLines(names="reading", colors=_COLORS["reading"]),
                static=True)
        rec.log(L.FLOW_TRUE, rr.SeriesLines(names="true", colors=_COLORS["true"]), static=True)
        rec.log(L.CASING, rr.SeriesLines(names=list(AXES), colors=_AXIS_COLORS), static=True)
        rec.log(L.COMP_Y_COR, rr.SeriesLines(names="y_cor measured", colors=_COLORS["s1"]),
                static=True)
        rec.log(L.COMP_RESIDUAL, rr.SeriesLines(names="y_cor compensated", colors=_COLORS["im"]),
                static=True)
        self._styles_logged = True

    def log_model(self, geometry: TubeGeometry | None, freq_hz=None, t_abs=None,
                  t_demod_abs=None, psd_freq_hz=None, psd=None, cum_rms=None, *,
                  axis: str = "ay") -> None:
        """Log the static model data: the tube at rest and the spectra.

        Parameters
        ----------
        geometry : TubeGeometry or None
        freq_hz : ndarray, shape (k,), optional
            Frequency axis of the transmissibilities.
        t_abs, t_demod_abs : ndarray, shape (k,), optional
            |T_Δφ,a0|(f) without and with demodulation + low-pass (Eq 14), rad per m/s²
            (rad per rad/s² for a rotation axis); shown in dB re 1 mrad per unit.
        psd_freq_hz, psd : ndarray, optional
            Disturbance PSD along ``axis``, (m/s²)²/Hz (``psd_freq_hz`` defaults to ``freq_hz``).
        cum_rms : ndarray, optional
            The cumulative RMS of Δφ it causes, √(∫₀^f |T|²·PSD dν) (Eq 16), rad, on
            ``psd_freq_hz``; shown in mrad.
        axis : str
            The casing axis of the transmissibility and the PSD (one of ``AXES``).
        """
        from vmeter.view.plot2d import log_plot

        if not self._styles_logged:
            self.log_styles()
        rec = self.rec
        rot = axis.startswith("r")
        a_unit = "rad/s²" if rot else "m/s²"
        if geometry is not None:
            self._set_geometry(geometry)
        if freq_hz is not None and (t_abs is not None or t_demod_abs is not None):
            curves = []
            if t_abs is not None:
                curves.append(("without demodulation", freq_hz,
                               np.asarray(t_abs) * L.MRAD_PER_RAD, (31, 119, 180)))
            if t_demod_abs is not None:
                curves.append(("with demodulation + LPF", freq_hz,
                               np.asarray(t_demod_abs) * L.MRAD_PER_RAD, (214, 39, 40)))
            log_plot(rec, L.TRANSMISSIBILITY, curves, y_scale="db",
                     title=f"|T_Δφ,{axis}| [dB re 1 mrad/({a_unit})]")
        pf = psd_freq_hz if psd_freq_hz is not None else freq_hz
        if psd is not None and pf is not None:
            log_plot(rec, L.PSD, [("PSD", pf, psd, (44, 160, 44))], y_scale="db", power=True,
                     title=f"{axis} PSD [dB re 1 ({a_unit})²/Hz]")
        if cum_rms is not None and pf is not None:
            log_plot(rec, L.CUM_RMS, [("cumulative RMS of Δφ", pf,
                                       np.asarray(cum_rms) * L.MRAD_PER_RAD, (148, 103, 189))],
                     y_scale="linear", title="σ_Δφ up to f (Eq 16) [mrad]")

    def _set_geometry(self, geometry: TubeGeometry) -> None:
        rec = self.rec
        self.geometry = geometry
        nodes = np.asarray(geometry.node_xyz_m, dtype=float)
        self._offsets = L.tube_offsets(nodes)
        self._sensor_nodes = geometry.nearest_nodes(geometry.sensor_points_m)
        self._actuator_nodes = geometry.nearest_nodes(geometry.actuator_points_m)
        rec.log(L.TUBE, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for part, off in self._offsets.items():
            rec.log(L.tube_path(part, "rest"),
                    rr.LineStrips3D([nodes[sl] + off for sl in geometry.strips()],
                                    colors=[(170, 170, 170)], radii=[2e-4]),
                    static=True)
            # sensors (yellow) then actuator points (magenta), one entity: one chunk per update
            colors = ([(255, 190, 0)] * len(self._sensor_nodes)
                      + [(220, 0, 220)] * len(self._actuator_nodes))
            rec.log(L.tube_path(part, "markers"),
                    rr.Points3D.from_fields(colors=colors, radii=[8e-4]), static=True)
            rec.log(L.tube_path(part, "line"),
                    rr.LineStrips3D.from_fields(colors=[(31, 119, 180)], radii=[3e-4]), static=True)

    # ---------------------------------------------------------------- streams
    def log_block(self, block: MeterBlock) -> None:
        """Log one block: every stream at its own sample times."""
        if not self._styles_logged:
            self.log_styles()
        rec = self.rec
        b = block
        if b.n_samples:
            fs_hz = 1e9 / b.dt_ns
            keep = keep_mask(b.t0_ns, b.dt_ns, b.n_samples, decimation_step(fs_hz, self.raw_max_hz))
            t = b.t_ns()[keep]
            _scalars(rec, L.RAW_S1, t, np.asarray(b.s1_m)[keep] * L.UM_PER_M)
            _scalars(rec, L.RAW_S2, t, np.asarray(b.s2_m)[keep] * L.UM_PER_M)
            if self.casing_max_hz != self.raw_max_hz:
                keep = keep_mask(b.t0_ns, b.dt_ns, b.n_samples,
                                 decimation_step(fs_hz, self.casing_max_hz))
                t = b.t_ns()[keep]
            _scalars(rec, L.CASING, t, np.asarray(b.a0)[keep])
            if b.comp is not None:  # vibration compensation: y_cor before and after
                keep = keep_mask(b.t0_ns, b.dt_ns, b.n_samples,
                                 decimation_step(fs_hz, self.raw_max_hz))
                t = b.t_ns()[keep]
                y_cor = 0.5 * (np.asarray(b.s1_m) + np.asarray(b.s2_m))
                _scalars(rec, L.COMP_Y_COR, t, y_cor[keep] * L.UM_PER_M)
                _scalars(rec, L.COMP_RESIDUAL, t,
                         np.asarray(b.comp.y_cor_residual_m)[keep] * L.UM_PER_M)
        if b.n_out:
            out_hz = 1e9 / b.out_dt_ns
            keep = keep_mask(b.out_t0_ns, b.out_dt_ns, b.n_out, decimation_step(out_hz, self.out_max_hz))
            t = b.out_t_ns()[keep]
            y_act = np.asarray(b.y_act)[keep] * L.UM_PER_M
            y_cor = np.asarray(b.y_cor)[keep] * L.UM_PER_M
            _scalars(rec, L.Y_ACT, t, np.column_stack([y_act.real, y_act.imag]))
            _scalars(rec, L.Y_COR, t, np.column_stack([y_cor.real, y_cor.imag]))
            _scalars(rec, L.DRIVE_FREQ, t, np.asarray(b.drive_freq_hz)[keep])
            _scalars(rec, L.DRIVE_GAIN, t, np.asarray(b.drive_gain_nm)[keep] * L.UNM_PER_NM)
            _scalars(rec, L.DRIVE_LOCK, t, np.asarray(b.locked)[keep].astype(np.float64))
            if b.density_kg_m3 is not None:
                _scalars(rec, L.DENSITY, t, np.asarray(b.density_kg_m3)[keep])
            _scalars(rec, L.DPHI, t, np.asarray(b.dphi_rad)[keep] * L.MRAD_PER_RAD)
            _scalars(rec, L.FLOW_READING, t, np.asarray(b.flow_reading_kg_s)[keep] * L.G_H_PER_KG_S)
            true = _true_flow_at(b, t)
            if true is not None:
                _scalars(rec, L.FLOW_TRUE, t, true * L.G_H_PER_KG_S)
            self._log_tube(b)
        for ev in b.events:
            rec.set_time(L.TIMELINE, duration=np.timedelta64(int(ev.t_ns), "ns"))
            rec.log(L.EVENTS, rr.TextLog(f"{ev.kind}: {ev.detail}" if ev.detail else ev.kind,
                                         level="WARN"))

    # ---------------------------------------------------------------- an imported log
    def _thin(self, t_ns: np.ndarray, max_hz: float | None) -> np.ndarray:
        """The samples of ``t_ns`` (a regular grid) that a stream limited to ``max_hz`` keeps."""
        t = np.asarray(t_ns, np.int64)
        if t.size < 2 or max_hz is None:
            return np.ones(t.size, dtype=bool)
        dt = int(t[1] - t[0])
        return keep_mask(int(t[0]), dt, t.size, decimation_step(1e9 / dt, max_hz))

    def log_sensors(self, t_ns, s1_m, s2_m) -> None:
        """A real meter's recorded s1, s2 (µm) at their own times."""
        rec = self.rec
        if not self._styles_logged:
            self.log_styles()
        keep = self._thin(t_ns, self.raw_max_hz)
        t = np.asarray(t_ns, np.int64)[keep]
        _scalars(rec, L.RAW_S1, t, np.asarray(s1_m)[keep] * L.UM_PER_M)
        _scalars(rec, L.RAW_S2, t, np.asarray(s2_m)[keep] * L.UM_PER_M)

    def log_casing_about_mean(self, t_ns, a0, means: dict[str, float]) -> None:
        """The recorded axes of an imported log's acceleration (``a0`` of shape (n, 6)), each
        about its mean (``means``, by axis: the axes shown); the other columns are stand-ins
        and are not logged."""
        keep = self._thin(t_ns, self.casing_max_hz)
        t = np.asarray(t_ns, np.int64)[keep]
        a = np.asarray(a0)
        for ax, mean in means.items():
            _scalars(self.rec, L.casing_axis_path(ax), t, a[keep, AXES.index(ax)] - mean)

    def log_casing_styles(self, means: dict[str, float] | None, axes=()) -> None:
        """Series names of the recorded axes, each with the mean it is shown about (``means``
        None: the ``axes`` shown as recorded, their means unknown)."""
        from vmeter.view.floor_view import AXIS_COLORS

        for ax in (means or dict.fromkeys(axes)):
            unit = "rad/s²" if ax.startswith("r") else "m/s²"
            name = (f"{ax} as recorded" if means is None else
                    f"{ax} − its mean {means[ax]:.4g} {unit}")
            self.rec.log(L.casing_axis_path(ax),
                         rr.SeriesLines(names=name, colors=AXIS_COLORS[ax]), static=True)

    def log_output(self, out) -> None:
        """A real meter's output (:class:`vmeter.view.floor_view.OutputStreams`): Δφ, the
        reading, y_act and y_cor when known, the true flow when recorded."""
        if not self._styles_logged:
            self.log_styles()
        rec = self.rec
        keep = self._thin(out.t_ns, self.out_max_hz)
        t = np.asarray(out.t_ns, np.int64)[keep]
        _scalars(rec, L.DPHI, t, np.asarray(out.dphi_rad)[keep] * L.MRAD_PER_RAD)
        _scalars(rec, L.FLOW_READING, t,
                 np.asarray(out.flow_reading_kg_s)[keep] * L.G_H_PER_KG_S)
        if out.flow_true_kg_s is not None:
            _scalars(rec, L.FLOW_TRUE, t, np.asarray(out.flow_true_kg_s)[keep] * L.G_H_PER_KG_S)
        for path, z in ((L.Y_ACT, out.y_act), (L.Y_COR, out.y_cor)):
            if z is not None:
                z = np.asarray(z)[keep] * L.UM_PER_M
                _scalars(rec, path, t, np.column_stack([z.real, z.imag]))

    def log_floor(self, report, t0_ns: int = 0) -> None:
        """A floor log's figures and plots (:func:`vmeter.view.floor_view.log_floor`)."""
        from vmeter.view.floor_view import log_floor

        log_floor(self.rec, report, t0_ns)

    def log_warnings(self, findings, t0_ns: int = 0) -> None:
        """Findings about a meter's log, one line each in the events panel."""
        from vmeter.view.floor_view import log_findings

        log_findings(self.rec, L.EVENTS, findings, t0_ns)

    def _log_tube(self, b: MeterBlock) -> None:
        g = self.geometry
        z = np.asarray(b.z_modal)
        if g is None or z.ndim != 2 or z.shape[1] == 0:
            return
        keep = keep_mask(b.out_t0_ns, b.out_dt_ns, b.n_out,
                         decimation_step(1e9 / b.out_dt_ns, self.tube_max_hz))
        if not keep.any():
            return
        z = z[keep]
        t = b.out_t_ns()[keep]
        k = min(z.shape[1], g.n_modes)
        if self._drive_mode is None:
            # The drive (twist) mode is the one that moves most; the rest is the Coriolis part.
            self._drive_mode = int(np.argmax(np.sqrt(np.mean(z[:, :k] ** 2, axis=0))))
        others = [i for i in range(k) if i != self._drive_mode]
        d = {"total": g.displacement(z), "coriolis": g.displacement(z, modes=others)}
        if self._exaggeration is None:
            size = g.size_m()
            ex = []
            for part in L.TUBE_PARTS:
                peak = float(np.max(np.linalg.norm(d[part], axis=2))) if d[part].size else 0.0
                ex.append(_DEFLECTION_FRACTION * size / peak if peak > 0 else 1.0)
            self._exaggeration = (ex[0], ex[1])
        nodes = np.asarray(g.node_xyz_m, dtype=float)
        for part, ex in zip(L.TUBE_PARTS, self._exaggeration, strict=True):
            pos = nodes[None] + ex * d[part] + self._offsets[part]      # (m, N, 3)
            self.rec.send_columns(L.tube_path(part, "line"), indexes=_time(t),
                                  columns=_tube_strips(pos, g.strips()))
            pts = pos[:, np.concatenate([self._sensor_nodes, self._actuator_nodes]), :]
            self.rec.send_columns(
                L.tube_path(part, "markers"), indexes=_time(t),
                columns=rr.Points3D.columns(positions=pts.reshape(-1, 3)).partition(
                    np.full(pts.shape[0], pts.shape[1])))


def _tube_strips(pos: np.ndarray, strips: list[slice]):
    """The line-strip columns of the tube(s) at m instants, ``pos`` (m, N, 3): one strip per
    instant, or one per tube and instant for a pair, through rerun's numpy path (a list of
    arrays goes strip by strip through Python, much slower)."""
    if len(strips) == 1:
        return rr.LineStrips3D.columns(strips=pos)
    m = pos.shape[0]
    lengths = {sl.stop - sl.start for sl in strips}
    if len(lengths) == 1:  # tubes of equal node counts: one (m·k, n, 3) array
        per = np.stack([pos[:, sl] for sl in strips], axis=1).reshape(m * len(strips), -1, 3)
    else:
        per = [pos[i, sl] for i in range(m) for sl in strips]
    return rr.LineStrips3D.columns(strips=per).partition(np.full(m, len(strips)))


def _true_flow_at(b: MeterBlock, t_out_ns: np.ndarray) -> np.ndarray | None:
    """The true flow at the output instants (the full-rate sample with the same time)."""
    if b.n_samples == 0 or t_out_ns.size == 0:
        return None
    idx = (np.asarray(t_out_ns, np.int64) - b.t0_ns) // b.dt_ns
    ok = (idx >= 0) & (idx < b.n_samples)
    if not ok.all():
        return None
    return np.asarray(b.flow_true_kg_s)[idx]

