"""The data a virtual meter emits per chunk: the contract between the instrument, the
recordings (``vmeter.io``) and the views (``vmeter.view``).

Times are integer nanoseconds.  Full-rate sample ``k`` of a block is at ``t0_ns + k * dt_ns``;
output-rate sample ``j`` is at ``out_t0_ns + j * out_dt_ns``.  The output rate is the full rate
decimated by an integer factor; an output sample is produced after the full-rate sample that
carries the same time stamp.  A block may hold zero output samples (short chunks).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

#: Casing-motion axis names, in the order of the columns of ``a0``.
#: Translations in m/s², rotations in rad/s², about the design's reference point.
AXES = ("ax", "ay", "az", "rx", "ry", "rz")



class AxisChunk(NamedTuple):
    """One chunk of casing acceleration given by the axes that move (the others are still).

    What a casing source that knows its axes hands the meter (:meth:`VirtualMeter.start
    <vmeter.instrument.meter.VirtualMeter.start>` takes it as well as an (n, 6) array): the
    meter then neither scans five still columns nor copies the moving one out, and the (n, 6)
    array of the block (:meth:`full`) is made with the rest of the block, on the thread that
    finishes the chunk.

    Attributes
    ----------
    axes : tuple of int
        Columns of :data:`AXES` that move, increasing.
    values : ndarray, shape (n, len(axes))
        Their samples, float64, C-contiguous (m/s², rad/s²).
    """

    axes: tuple[int, ...]
    values: np.ndarray

    @property
    def n_samples(self) -> int:
        """Samples in the chunk."""
        return int(self.values.shape[0])

    def full(self) -> np.ndarray:
        """The chunk as an (n, 6) array, still axes zero."""
        out = np.zeros((self.values.shape[0], len(AXES)))
        out[:, list(self.axes)] = self.values
        return out


#: Event kinds a meter can emit.
EVENT_KINDS = ("saturation", "lock_lost", "lock_acquired", "flow_step", "fluid_change",
               "drive_gain_alarm", "drive_gain_normal")


@dataclass(frozen=True)
class MeterEvent:
    """Something that happened at one instant (saturation, lock lost/regained, ...)."""

    t_ns: int
    kind: str
    detail: str = ""


@dataclass(frozen=True)
class MeterBlock:
    """One chunk of every stream of a virtual meter.

    Attributes
    ----------
    seq : int
        Block sequence number, 0, 1, 2, ... within a run.
    t0_ns, dt_ns : int
        Time of the first full-rate sample and the full-rate sample interval.
    s1_m, s2_m : ndarray, shape (n,)
        The two sensor signals as measured (noise and range included), metres.
    m_act_nm : ndarray, shape (n,)
        Actuator moment applied at each full-rate sample, N·m.
    a0 : ndarray, shape (n, 6)
        Casing acceleration, columns in the order of :data:`AXES`.  It may be given as an
        :class:`AxisChunk` (the axes that move): the (n, 6) array is then made when ``a0`` is
        first read, and :meth:`casing_chunk` gives the moving axes without it (a run that
        neither records nor views its casing never builds it).
    flow_true_kg_s : ndarray, shape (n,)
        True mass flow through the tube.
    out_t0_ns, out_dt_ns : int
        Time of the first output-rate sample of this block (meaningful only when there is one)
        and the output sample interval.
    drive_freq_hz, drive_gain_nm : ndarray, shape (m,)
        Drive-loop oscillator frequency and actuator moment amplitude.
    locked : ndarray of bool, shape (m,)
        Drive-loop lock state.
    y_act, y_cor : ndarray of complex128, shape (m,)
        Demodulated phasors of the actuation and Coriolis displacement (metres).
    dphi_rad : ndarray, shape (m,)
        Phase difference per Eq 11.
    flow_reading_kg_s : ndarray, shape (m,)
        The meter's reading Φ = Δφ / S.
    z_modal : ndarray, shape (m, n_modes)
        Modal displacements at the output instants (for views of the moving tube).
    events : tuple of MeterEvent
    density_kg_m3 : ndarray, shape (m,), or None
        Fluid density read from the drive frequency (two-point calibration; None when the
        block's source has none, e.g. an imported or older recording).
    comp : CompensationBlock or None
    reading_valid : ndarray of bool, shape (m,), or None
        Whether each reading sample was taken with the drive locked: a sample without lock
        is no valid reading (the drive is off resonance and Δφ is not Eq 11's).  None for a
        block without reading samples and from a source without it (an older recording);
        :meth:`valid_readings` then falls back to ``locked``.
    """

    seq: int
    t0_ns: int
    dt_ns: int
    s1_m: np.ndarray
    s2_m: np.ndarray
    m_act_nm: np.ndarray
    a0: np.ndarray
    flow_true_kg_s: np.ndarray
    out_t0_ns: int
    out_dt_ns: int
    drive_freq_hz: np.ndarray
    drive_gain_nm: np.ndarray
    locked: np.ndarray
    y_act: np.ndarray
    y_cor: np.ndarray
    dphi_rad: np.ndarray
    flow_reading_kg_s: np.ndarray
    z_modal: np.ndarray
    events: tuple[MeterEvent, ...] = field(default_factory=tuple)
    density_kg_m3: np.ndarray | None = None
    #: The vibration compensation's streams (None when it is off).
    comp: "CompensationBlock | None" = None
    reading_valid: np.ndarray | None = None

    def __post_init__(self):
        # an AxisChunk is kept aside and ``a0`` left unset: __getattr__ builds it on first read
        # (a frozen dataclass: the instance dict is written directly, once)
        if isinstance(self.__dict__.get("a0"), AxisChunk):
            self.__dict__["_casing"] = self.__dict__.pop("a0")

    def __getattr__(self, name):
        if name == "a0" and "_casing" in self.__dict__:
            a0 = self.__dict__["_casing"].full()
            self.__dict__["a0"] = a0  # (two threads racing here build equal arrays)
            return a0
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def casing_chunk(self) -> AxisChunk:
        """The casing acceleration as the axes that move and their samples: as given (an
        :class:`AxisChunk`), or all six columns of ``a0``."""
        c = self.__dict__.get("_casing")
        if c is not None:
            return c
        return AxisChunk(tuple(range(len(AXES))), np.asarray(self.a0, dtype=float))

    @property
    def n_samples(self) -> int:
        """Full-rate samples in the block."""
        return int(self.s1_m.shape[0])

    @property
    def n_out(self) -> int:
        """Output-rate samples in the block."""
        return int(self.dphi_rad.shape[0])

    def valid_readings(self) -> np.ndarray:
        """Per reading sample, whether it is a valid reading (``reading_valid``, else
        ``locked``): taken with the drive locked."""
        v = self.reading_valid if self.reading_valid is not None else self.locked
        return np.asarray(v, dtype=bool)

    def t_ns(self) -> np.ndarray:
        """Full-rate sample times."""
        return self.t0_ns + self.dt_ns * np.arange(self.n_samples, dtype=np.int64)

    def out_t_ns(self) -> np.ndarray:
        """Output-rate sample times."""
        return self.out_t0_ns + self.out_dt_ns * np.arange(self.n_out, dtype=np.int64)


def synthetic_blocks(n_blocks: int = 5, n: int = 1000, fs_hz: float = 10_000.0,
                     decim: int = 100, n_modes: int = 12, seed: int = 0):
    """Deterministic stand-in blocks with the right shapes, for tests of recorders and views.

    Not physics: a 88 Hz twist with a small quadrature Coriolis part plus noise.
    """
    rng = np.random.default_rng(seed)
    dt_ns = int(round(1e9 / fs_hz))
    out_dt_ns = dt_ns * decim
    m_per = n // decim
    blocks = []
    for b in range(n_blocks):
        t = (b * n + np.arange(n)) / fs_hz
        s_act = 70e-6 * np.sin(2 * np.pi * 88.0 * t)
        s_cor = 0.1e-6 * np.cos(2 * np.pi * 88.0 * t)
        t_out0 = b * n + decim - 1
        blocks.append(MeterBlock(
            seq=b, t0_ns=b * n * dt_ns, dt_ns=dt_ns,
            s1_m=s_cor + s_act + 1e-9 * rng.standard_normal(n),
            s2_m=s_cor - s_act + 1e-9 * rng.standard_normal(n),
            m_act_nm=1e-6 * np.cos(2 * np.pi * 88.0 * t),
            a0=0.01 * rng.standard_normal((n, 6)),
            flow_true_kg_s=np.full(n, 1e-4),
            out_t0_ns=t_out0 * dt_ns, out_dt_ns=out_dt_ns,
            drive_freq_hz=np.full(m_per, 88.0), drive_gain_nm=np.full(m_per, 1e-6),
            locked=np.ones(m_per, dtype=bool),
            y_act=np.full(m_per, 70e-6 + 0j), y_cor=np.full(m_per, 0.1e-6j),
            dphi_rad=np.full(m_per, 2 * 0.1 / 70) + 1e-6 * rng.standard_normal(m_per),
            flow_reading_kg_s=np.full(m_per, 1e-4) + 1e-8 * rng.standard_normal(m_per),
            z_modal=1e-6 * rng.standard_normal((m_per, n_modes)),
            density_kg_m3=998.0 + 0.1 * rng.standard_normal(m_per),
            events=(MeterEvent(b * n * dt_ns, "saturation", "synthetic"),) if b == 2 else (),
        ))
    return blocks


@dataclass(frozen=True)
class CompensationBlock:
    """What the vibration compensation did in one chunk (``MeterBlock.comp``).

    Attributes
    ----------
    kind : str
        ``"model"`` or ``"adaptive"``.
    s1_pred_m, s2_pred_m : ndarray, shape (n,)
        Predicted vibration-induced part of s1 and s2, subtracted before demodulation.
    y_cor_residual_m : ndarray, shape (n,)
        y_cor after compensation, (s1 + s2)/2 minus its prediction: what the demodulator gets.
    weights : ndarray, shape (m, n_weights)
        Filter state at the output instants: the weights of the y_act channel, then those of
        the y_cor channel (per channel ``[Re ξ₁, Im ξ₁, …, Re ξₙ, Im ξₙ, cos θ, sin θ]``).
    """

    kind: str
    s1_pred_m: np.ndarray
    s2_pred_m: np.ndarray
    y_cor_residual_m: np.ndarray
    weights: np.ndarray
