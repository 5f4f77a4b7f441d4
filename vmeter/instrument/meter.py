"""The virtual meter: discrete plant + sensors + gain-controlled drive loop + demodulation.

The electronics work as the paper's meter does (§3.1–3.2): the drive loop holds the actuation
mode at resonance (y_act lagging the drive by 90°) at a constant |y_act|; its oscillator phase
is the reference with which both sensor channels are phase-demodulated and low-pass filtered;
Δφ = 2·Im(Y_cor/Y_act) (Eq 11) and the reading is Φ = Δφ / S with S from Eq 12 — no calibration.

Use :class:`VirtualMeter` for streaming (``process`` one chunk at a time, state carried) or
:func:`simulate` for a whole run with a summary.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from dsp.demod import PhaseDemodulator
from dsp.generators import NormalStream
from vmeter.errors import InputDataError
from vmeter.frequency import transfer
from vmeter.frequency.design_check import check_design
from vmeter.instrument import _meter_kernels as K
from vmeter.instrument._meter_kernels import kernel_target
from vmeter.instrument.block import AxisChunk, MeterBlock, MeterEvent
from vmeter.instrument.compensation import CompensationConfig, build_compensator
from vmeter.instrument.drive_loop import DriveConfig, drive_params, init_drive_state
from vmeter.instrument.plant import DiscretePlant
from vmeter.instrument.sensors import sensor_params
from vmeter.model.cache import cached_model
from vmeter.model.design import Design
from vmeter.model.modal import ReducedModel

__all__ = ["DriveConfig", "MeterConfig", "VirtualMeter", "RunSummary", "settle_time_s",
           "kernel_target"]


@dataclass(frozen=True)
class MeterConfig:
    """Everything about a virtual meter that is not the design."""

    drive: DriveConfig = field(default_factory=DriveConfig)
    seed: int = 0
    #: Sensor noise on/off (the design gives its density).
    sensor_noise: bool = True
    #: Drive-gain alarm: raised when the gain is this far (relative) from its calibration value.
    drive_gain_band_rel: float = 0.3
    #: Vibration compensation with the casing accelerometer (off by default).
    compensation: CompensationConfig = field(default_factory=CompensationConfig)

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise InputDataError(f"seed {self.seed!r}: must be an integer >= 0")


class VirtualMeter:
    """A running virtual Coriolis mass-flow meter.

    Parameters
    ----------
    design : Design
    config : MeterConfig, optional
    model : ReducedModel, optional
        A prebuilt model of ``design``.  When not given it is built (from the on-disk cache)
        and the design checked (:func:`vmeter.frequency.design_check.check_design`: a
        :class:`~vmeter.errors.DesignError` for a design that cannot give a sensible reading).

    Notes
    -----
    State — plant, drive loop, demodulator, noise generator, sample counter — is carried from
    chunk to chunk: any split of the input gives the same output.
    """

    def __init__(self, design: Design, config: MeterConfig | None = None,
                 model: ReducedModel | None = None, density_calibration=None):
        self.config = config or MeterConfig()
        self._init_design(design, model)
        # Below half the actuation amplitude (start-up) Δφ uses that floor instead of |Y_act|²:
        # the electronics' guard against dividing by a drive that has not built up yet.
        e = design.electronics
        self._demod = PhaseDemodulator(
            self.fs_hz, e.lpf_cutoff_hz, e.lpf_order, self.decimation,
            amp_floor=0.5 * design.actuator.amplitude_m, notches_hz=e.lpf_notches_hz,
            notch_q=e.lpf_notch_q,
        )
        self._events_buf = K.empty_events()
        # vibration compensation (vmeter.instrument.compensation): built from the model here,
        # run in process() between the sensors and the demodulator
        self._comp = build_compensator(self.config.compensation, design, self.model, self.fs_hz,
                                       self.f_drive0_hz, self.decimation, self.config.seed)
        self._init_density(density_calibration)
        # the sensors' white noise: one seeded sequence, drawn ahead on a background thread
        # while the kernel runs when the run gives one (see background())
        self._noise = NormalStream(np.random.SeedSequence([self.config.seed, 2]))
        self.reset()

    @property
    def compensates(self) -> bool:
        """Whether the meter runs a vibration compensation stage (``config.compensation``)."""
        return self._comp is not None

    def background(self, executor) -> None:
        """Draw the next chunk's sensor noise on ``executor`` (one thread, e.g. from
        :func:`vmeter.instrument.simulation.run_meter`) while a chunk runs; None stops it.  The
        numbers are the same either way."""
        self._noise.executor = executor

    def prepare(self, n: int, flow_kg_s: float | None = None) -> None:
        """Get ready for a chunk of ``n`` samples at a constant ``flow_kg_s``: its sensor
        noise starts being drawn on the background executor (:meth:`background`) and the
        plant is discretised at that flow here, while the run's first casing chunk is drawn.
        What :meth:`start` would do first; the numbers are the same either way."""
        if self._sensor["noise_sigma_m"][0] > 0:
            self._noise.prefetch(2 * int(n))
        if flow_kg_s is not None and math.isfinite(flow_kg_s):
            self._follow_flow(float(flow_kg_s))

    def _follow_flow(self, flow_kg_s: float) -> None:
        """The plant's discretisation for this flow, when it is beyond the tolerance of the one
        in use (the kernel runs at one flow per segment)."""
        plant = self.plant
        if (flow_kg_s != plant.flow_kg_s
                and abs(flow_kg_s - plant.flow_kg_s) > plant.flow_tol_kg_s):
            plant.set_flow(flow_kg_s)

    def reset(self) -> None:
        """Back to the start: tube at rest, drive loop unlocked at the model's ω₃, demodulator
        and sensor noise restarted (the same seed gives the same run again)."""
        self.t_index = 0  # full-rate samples processed
        self.seq = 0
        self.saturated_samples = 0
        self._pending_events = []
        self._noise.reset()
        self.plant.state[...] = 0.0
        self.drive_state = init_drive_state(self.f_drive0_hz, self.fs_hz)
        self._demod.reset()
        self._gain_alarm.reset()
        if self._comp is not None:
            self._comp.reset()

    # ------------------------------------------------------------------ set-up
    def _init_design(self, design: Design, model: ReducedModel | None) -> None:
        e = design.electronics
        if design.fluid.density_kg_m3 <= 0:
            raise InputDataError(
                f"fluid {design.fluid.name!r}: the virtual meter needs a fluid with a density > 0 "
                "(its sensitivity S is defined per unit mass flow)"
            )
        self.design = design
        self.fs_hz = float(e.fs_hz)
        self.dt_ns = int(round(1e9 / self.fs_hz))
        self.decimation = int(round(e.fs_hz / e.output_rate_hz))
        if model is None:  # a design that cannot give a sensible reading is refused here
            model = cached_model(design)
            check_design(design, model)
        self.model = model
        self.plant = DiscretePlant(self.model, self.fs_hz)
        self.model = self.plant.model  # modes above Nyquist dropped
        self.sensitivity_rad_s_kg = transfer.sensitivity(self.model)
        self.f_drive0_hz = transfer.actuation_frequency_hz(self.model)
        h = transfer.frequency_response(self.model, self.f_drive0_hz, 0.0, "y_act", "M_act")[0]
        self.g_ref_nm = design.actuator.amplitude_m / abs(h)
        self._params = drive_params(self.model, design, self.fs_hz, self.config.drive,
                                     self.f_drive0_hz, self.g_ref_nm, self.decimation)
        self._sensor = sensor_params(design, self.fs_hz, self.config.sensor_noise)

    def _init_density(self, calibration) -> None:
        """Density from the drive frequency (two-point calibration) and the drive-gain alarm;
        the calibration is the design's own on air and water unless one is given."""
        from vmeter.instrument import density

        self.density_calibration = (density.calibrate_density(self.design)
                                    if calibration is None else calibration)
        hold = int(round(0.5 * self.design.electronics.output_rate_hz))  # 0.5 s
        self._gain_alarm = density.DriveGainAlarm(
            self.density_calibration, band_rel=self.config.drive_gain_band_rel, hold_samples=hold)

    def _density_outputs(self, freq, gain, locked, out_k):
        """Density at the output rate and the alarm's events (full-rate index, kind, detail)."""
        rho = self.density_calibration.density_kg_m3(freq)
        ev = [(int(out_k[j]), kind, detail)
              for j, kind, detail in self._gain_alarm.update(gain, locked, rho)]
        return rho, ev

    def set_fluid(self, fluid) -> None:
        """Change the fluid in the tube mid-run (e.g. air → water), keeping the tube's motion.

        The tube's physical displacement and velocity carry over into the new model's modes
        (projected with the new mass matrix); the drive loop keeps running and has to find the
        new ω₃ itself.
        """
        old_model, old_plant = self.model, self.plant
        x = old_plant.physical_state()
        n = old_model.n_modes
        q = old_model.V @ x[:n]
        qd = old_model.V @ x[n:2 * n]
        casing = x[2 * n:]  # a mounted casing's states (the mount does not change)
        new_design = self.design.with_fluid(fluid)
        flow = old_plant.flow_kg_s
        drive_state = self.drive_state
        params = self._params
        self._init_design(new_design, None)
        M = self.model.fe.M
        Vt_M = self.model.V.T @ M
        self.plant.set_flow(flow)
        self.plant.set_physical_state(np.concatenate([Vt_M @ q, Vt_M @ qd, casing]))
        # The drive electronics keep their tuning and state (frequency and gain included): the
        # loop has to find the new ω₃ by itself.  The reading's S follows the new fluid, as a
        # meter that infers density from its drive frequency would.
        self.drive_state = drive_state
        self._params = params
        self._pending_events = [("fluid_change", self.design.fluid.name)]
        if self._comp is not None:  # the compensation filter follows the fluid, as S does
            self._comp.follow_design(self.design, self.model, self.f_drive0_hz, self.decimation)

    # ------------------------------------------------------------------ streaming
    def process(self, a0=None, flow_kg_s=0.0, n: int | None = None,
                fs_hz: float | None = None) -> MeterBlock:
        """Run the meter over one chunk.

        Parameters
        ----------
        a0 : array_like, shape (n, 6), or AxisChunk, optional
            Casing acceleration [ax, ay, az, rx, ry, rz] per sample (m/s², rad/s²; the
            floor's when the design's casing sits on a mount), or only
            the axes that move (:class:`~vmeter.instrument.block.AxisChunk`: the same numbers,
            without the scan and copy of the still columns); ``None`` for a still casing (then
            give ``n``).
        flow_kg_s : float or array_like, shape (n,)
            True mass flow, constant or per sample (steps, ramps).
        n : int, optional
            Chunk length when ``a0`` is None.
        fs_hz : float, optional
            Sample rate of the chunk; refused if it is not the meter's.

        Returns
        -------
        MeterBlock
        """
        return self.finish(self.start(a0, flow_kg_s, n, fs_hz))

    def start(self, a0=None, flow_kg_s=0.0, n: int | None = None,
              fs_hz: float | None = None) -> _Started:
        """The first half of :meth:`process`: plant, sensors and drive loop over the chunk.

        The rest — compensation, demodulation, density, the block — depends on nothing the
        next chunk's :meth:`start` changes, so it may run while that one does:
        ``executor.submit(meter.finish, meter.start(a0, flow))``.  :meth:`finish` must be
        called once per :meth:`start`, in order (one thread at a time), and before
        :meth:`set_fluid` or :meth:`reset`.
        """
        if fs_hz is not None and abs(float(fs_hz) - self.fs_hz) > 1e-9 * self.fs_hz:
            raise InputDataError(
                f"chunk sample rate {fs_hz:g} Hz differs from the meter's {self.fs_hz:g} Hz"
            )
        a0, flow, n, flow_const = self._check_inputs(a0, flow_kg_s, n)
        raw, n_out, nsat, events = self._run_plant(a0, flow, n, flow_const)
        # (a constant flow's array is made in finish, off the plant's thread)
        part = _Started(a0, flow if flow_const is None else flow_const, n, raw, n_out, nsat,
                        events, self.t_index, self.seq, self.sensitivity_rad_s_kg)
        self.t_index += n
        self.seq += 1
        return part

    def finish(self, part: _Started) -> MeterBlock:
        """The second half of :meth:`process` for a chunk begun with :meth:`start`."""
        a0, flow, n, raw, n_out, nsat, events, k0, seq, sens = part
        if isinstance(a0, AxisChunk) and self._comp is not None:
            a0 = a0.full()  # (else the block keeps the chunk: its (n, 6) a0 is made if read)
        if not isinstance(flow, np.ndarray):
            flow = np.full(n, flow)
        # -- the seam after the sensors: measured y_act, y_cor (Eq 8-9) and the reference phase
        #    go to the demodulator
        ya, yc, comp = raw.y_act_m, raw.y_cor_m, None
        if self._comp is not None:  # vibration compensation: the predicted vibration part of
            # s1, s2 (from the casing accelerometer) subtracted; y_act, y_cor recomputed
            ya, yc, comp = self._comp.process(a0, raw.s1_m, raw.s2_m, raw.theta_rad)
        dm = self._demod.process(ya, yc, raw.theta_rad)
        reading = dm.dphi / sens
        # output j is produced after overall input sample (j+1)·D − 1
        n_before = k0 // self.decimation
        out_t0_ns = ((n_before + 1) * self.decimation - 1) * self.dt_ns
        out_k = (n_before + 1 + np.arange(n_out)) * self.decimation - 1 - k0
        density, dev = self._density_outputs(raw.freq_hz[:n_out], raw.gain_nm[:n_out],
                                             raw.locked[:n_out], out_k)
        if dev:
            events = sorted(events + dev, key=lambda e: e[0])
        ev = tuple(
            MeterEvent(t_ns=(k0 + k) * self.dt_ns, kind=kind,
                       detail=(f"{nsat} samples in this chunk" if kind == "saturation" else detail))
            for k, kind, detail in events
        )
        return MeterBlock(
            seq=seq, t0_ns=k0 * self.dt_ns, dt_ns=self.dt_ns,
            s1_m=raw.s1_m, s2_m=raw.s2_m, m_act_nm=raw.m_act_nm,
            a0=(a0 if a0 is not None else np.zeros((n, 6))), flow_true_kg_s=flow,
            out_t0_ns=out_t0_ns, out_dt_ns=self.dt_ns * self.decimation,
            drive_freq_hz=raw.freq_hz[:n_out], drive_gain_nm=raw.gain_nm[:n_out],
            locked=raw.locked[:n_out], reading_valid=raw.locked[:n_out].copy() if n_out else None,
            y_act=dm.a, y_cor=dm.b, dphi_rad=dm.dphi, flow_reading_kg_s=reading,
            z_modal=raw.z_modal[:n_out], events=ev, density_kg_m3=density, comp=comp,
        )

    def _run_plant(self, a0, flow, n, flow_const):
        """Plant + sensors + drive loop over one chunk (the meter kernel, per flow segment).

        Returns the kernel's outputs (:class:`~vmeter.instrument._meter_kernels.MeterOutputs`), the
        number of output-rate samples, of saturated samples, and the events as
        ``(sample index in the chunk, kind, detail)``.
        """
        plant = self.plant
        n_out_max = (int(self.drive_state["dec_count"][0]) + n) // self.decimation
        raw = K.MeterOutputs(
            np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n),
            np.empty(n_out_max), np.empty(n_out_max), np.empty(n_out_max, dtype=np.bool_),
            np.empty((n_out_max, self.model.n_modes)), self._events_buf,
        )
        events = [(0, kind, detail) for kind, detail in self._pending_events]
        self._pending_events = []
        j = 0
        nsat = 0
        if flow_const is not None:
            segments = [(0, n)]
        else:
            segments = _flow_segments(flow, plant.flow_kg_s, plant.flow_tol_kg_s)
        for lo, hi in segments:
            self._follow_flow(flow_const if flow is None else float(flow[lo]))
            if isinstance(a0, AxisChunk):  # the moving axes as given (rows of a C array)
                axes, seg = a0.axes, a0.values[lo:hi]
            elif a0 is not None:
                # leaving out still axes changes no bit (x + 0·g = x)
                axes = self._moving_axes if len(segments) == 1 else K.scan_casing(a0[lo:hi])[1]
                seg = np.ascontiguousarray(a0[lo:hi, axes])
            else:
                axes, seg = (), _NO_CASING
            seg_n_out = (int(self.drive_state["dec_count"][0]) + (hi - lo)) // self.decimation
            part = raw if len(segments) == 1 else K.MeterOutputs(
                *(x[lo:hi] for x in raw[:6]),
                *(x[j:j + seg_n_out] for x in raw[6:10]), self._events_buf)
            noise = (self._noise.take(2 * (hi - lo)) if self._sensor["noise_sigma_m"][0] > 0
                     else _NO_NOISE)
            jj, ne, ns = K.meter_chunk(plant.d.meter_plant(axes), plant.state[0], plant.state[1],
                                       seg, noise, self._sensor, self.drive_state,
                                       self._params, part)
            j += jj
            nsat += ns
            for e in range(ne):
                k, code = self._events_buf[e]
                kind = ("saturation", "lock_lost", "lock_acquired")[int(code)]
                events.append((lo + int(k), kind, ""))
        self.saturated_samples += nsat
        return raw, j, nsat, events

    def _check_inputs(self, a0, flow_kg_s, n):
        if isinstance(a0, AxisChunk):
            a0 = _check_axis_chunk(a0)
            if n is not None and n != a0.n_samples:
                raise InputDataError(f"n = {n} but the acceleration has {a0.n_samples} samples")
            n = a0.n_samples
        elif a0 is not None:
            a0 = np.asarray(a0, dtype=float)
            if a0.ndim != 2 or a0.shape[1] != 6:
                raise InputDataError(f"casing acceleration must have shape (n, 6), got {a0.shape}")
            a0 = np.ascontiguousarray(a0)
            finite, self._moving_axes = K.scan_casing(a0)
            if not finite:
                raise InputDataError("casing acceleration contains NaN or Inf")
            if n is not None and n != a0.shape[0]:
                raise InputDataError(f"n = {n} but the acceleration has {a0.shape[0]} samples")
            n = a0.shape[0]
        flow = np.asarray(flow_kg_s, dtype=float)
        flow_const = None
        if flow.ndim == 0:
            if n is None:
                raise InputDataError("give the chunk length n when there is no acceleration")
            flow_const = float(flow)
            if not np.isfinite(flow_const):
                raise InputDataError("true flow contains NaN or Inf")
            if n < 1:
                raise InputDataError("empty chunk")
            return a0, None, int(n), flow_const
        elif flow.ndim != 1 or (n is not None and flow.shape[0] != n):
            raise InputDataError(f"true flow must be a scalar or shape ({n},), got {flow.shape}")
        n = flow.shape[0]
        if flow_const is None:
            flow = np.ascontiguousarray(flow)
            if not K.all_finite_c(flow):
                raise InputDataError("true flow contains NaN or Inf")
        if n < 1:
            raise InputDataError("empty chunk")
        return a0, flow, int(n), flow_const

    @property
    def t_s(self) -> float:
        """Simulated time so far, s (full-rate samples processed / fs)."""
        return self.t_index / self.fs_hz


class _Started(NamedTuple):
    """A chunk between :meth:`VirtualMeter.start` and :meth:`VirtualMeter.finish`."""

    a0: np.ndarray | AxisChunk | None
    flow: np.ndarray | float  # per sample, or a constant (its array is made in finish)
    n: int
    raw: K.MeterOutputs
    n_out: int
    nsat: int
    events: list
    k0: int  # full-rate index of the chunk's first sample
    seq: int
    sensitivity_rad_s_kg: float  # S of the fluid the chunk ran with


def _check_axis_chunk(c: AxisChunk) -> AxisChunk:
    """``c`` with its values as a C-contiguous float array, or InputDataError."""
    try:
        axes = tuple(int(a) for a in c.axes)
    except (TypeError, ValueError):
        raise InputDataError(f"casing axes must be column numbers, got {c.axes!r}") from None
    if any(b <= a for a, b in zip(axes, axes[1:])) or any(not 0 <= a < 6 for a in axes):
        raise InputDataError(f"casing axes must be increasing columns 0-5, got {axes}")
    v = np.ascontiguousarray(c.values, dtype=float)
    if v.ndim != 2 or v.shape[1] != len(axes):
        raise InputDataError(f"casing values must have shape (n, {len(axes)}), got {v.shape}")
    if not K.all_finite_c(v):
        raise InputDataError("casing acceleration contains NaN or Inf")
    return AxisChunk(axes, v)


_NO_CASING = np.zeros((1, 0))
_NO_NOISE = np.zeros(0)


def _flow_segments(flow: np.ndarray, current: float, tol: float):
    """Split a chunk where the flow moves by more than ``tol`` from its segment's value."""
    n = flow.shape[0]
    if np.all(np.abs(flow - current) <= tol) or (flow[0] == flow[-1] and np.all(flow == flow[0])):
        return [(0, n)]
    out = []
    lo = 0
    ref = flow[0]
    while lo < n:
        dev = np.abs(flow[lo:] - ref) > tol
        step = int(np.argmax(dev)) if dev.any() else n - lo
        hi = lo + max(step, 1)
        out.append((lo, hi))
        lo = hi
        if lo < n:
            ref = flow[lo]
    return out


# ---------------------------------------------------------------------------------------------
# Whole runs


@dataclass(frozen=True)
class RunSummary:
    """What ``vmeter run --json`` prints."""

    flow_true_kg_s: float
    reading_mean_kg_s: float
    reading_rms_error_kg_s: float
    dphi_rms_rad: float
    lock_time_s: float | None
    saturated_samples: int
    realtime_factor: float
    duration_s: float
    #: Start of the statistics, s: the settling time (:func:`settle_time_s`), or 0 when the
    #: run is shorter than it (then its start-up is included).
    settle_s: float
    sensitivity_rad_s_kg: float
    #: Mean density read from the drive frequency after settling, kg/m³.
    density_reading_kg_m3: float = float("nan")
    #: Share of the reading samples after settling taken with the drive locked (valid
    #: readings, :attr:`MeterBlock.reading_valid`); at 0 the reading statistics are NaN.
    locked_fraction: float = float("nan")

    @property
    def reading_valid(self) -> bool:
        """Whether every reading sample after settling was taken with the drive locked."""
        return self.locked_fraction == 1.0

    def as_dict(self) -> dict:
        """Plain-data form (what ``vmeter run --json`` prints)."""
        return dataclasses.asdict(self)


def settle_time_s(design: Design) -> float:
    """Time after which the drive has locked and the low-pass has settled (for statistics).

    A notch of quality q at f₀ rings down with the time constant q/(π·f₀) (its −3 dB bandwidth
    f₀/q); five of them are added for the slowest notch.
    """
    e = design.electronics
    ring = max((5.0 * e.lpf_notch_q / (math.pi * f) for f in e.lpf_notches_hz), default=0.0)
    return 3.0 + 2.0 / e.lpf_cutoff_hz + ring
