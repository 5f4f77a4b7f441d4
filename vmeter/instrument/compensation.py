"""Vibration compensation with a casing accelerometer: after the sensors, before the demodulator.

A casing accelerometer (a sensor model like the displacement sensors: noise, bandwidth, gain
error; ``[accelerometer]`` of the design) measures a0.  A filter predicts the vibration-induced
part of s1 and s2 from it; the meter subtracts the prediction before the phase demodulation.

* **model** — a fixed filter built from a reduced model's casing-to-sensor transfer functions,
  discretised like the plant (the exact ZOH of the modal state space, Eq 10, restricted to the
  measured casing inputs; :func:`vmeter.instrument.plant.discretise`).  Built from the meter's
  own model it is exact; built from another design (e.g. 1 % off in Young's modulus,
  :func:`mismatched_design`) it is what a real meter's model would be.
* **adaptive** — the same modal basis with its output weights adapted online (a
  power-normalised LMS, :func:`vmeter.instrument._comp_kernels.compensate_chunk`): regressors
  are the casing acceleration filtered through each mode's discrete response (both quadrature
  components, Re ξ and Im ξ, so a mode whose frequency or gain is off is still matched near f₃),
  adapted on a band around the drive frequency only (only f₃ ± the demodulator's low-pass
  reaches Δφ, Fig 6), with cos θ, sin θ of the drive reference as two extra regressors that
  absorb the drive's large, uncorrelated signal at f₃.  The weights start at the model's.

The model builds the filter (:class:`CompensationFilter` from a :class:`ReducedModel`); the meter
only runs it (:class:`Compensator`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from vmeter.errors import InputDataError
from vmeter.instrument import _comp_kernels as K
from vmeter.instrument.block import AXES, CompensationBlock
from vmeter.instrument.plant import check_nyquist, discretise
from vmeter.model.design import Accelerometer, Design
from vmeter.model.modal import ReducedModel

#: The compensation kinds (``vmeter run --compensate``).
KINDS = ("off", "model", "adaptive")


@dataclass(frozen=True)
class CompensationConfig:
    """How the meter compensates casing vibration.

    Attributes
    ----------
    kind : str
        ``"off"``, ``"model"`` or ``"adaptive"``.
    model_design : Design, optional
        The design the filter's model is built from (default: the meter's own, an exact model).
    step : float
        Normalised LMS step μ of the adaptive kind (time constant ≈ 1/(μ·fs) along the
        well-excited direction).
    leak_per_s : float
        Leakage of the adaptive weights toward the model's, per second (keeps directions the
        band-limited excitation does not determine from wandering).
    band_hz : float
        Half-width of the adaptation band around the drive frequency.
    band_order : int
        Order of its Butterworth band-pass (the demodulator's low-pass moved to f₃: a skirt
        steep enough that a mismatched mode's resonance outside the band does not dominate
        the band error).
    power_tau_s : float
        Time constant of the regressor power estimates.
    init : str
        ``"model"`` (start from the model's weights) or ``"zero"``.
    clip_track_tau_s : float
        Time constant of the fundamental trackers that repair a sensor's clipped samples (a
        sensor at its range reports it; the compensated sample there is replaced by the tracked
        vibration-free fundamental of that sensor).
    """

    kind: str = "off"
    model_design: Design | None = None
    step: float = 3e-4
    leak_per_s: float = 0.01
    band_hz: float = 5.0
    band_order: int = 4
    power_tau_s: float = 0.2
    init: str = "model"
    clip_track_tau_s: float = 0.05

    def __post_init__(self):
        if self.kind not in KINDS:
            raise InputDataError(f"compensation: unknown kind {self.kind!r} (use {', '.join(KINDS)})")
        if self.init not in ("model", "zero"):
            raise InputDataError(f"compensation: init must be 'model' or 'zero', got {self.init!r}")
        for name in ("step", "leak_per_s", "band_hz", "power_tau_s", "clip_track_tau_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputDataError(f"compensation.{name}: must be >= 0, got {v}")
        if not 1 <= self.band_order <= 8:
            raise InputDataError(f"compensation.band_order: must be 1..8, got {self.band_order}")
        if not self.band_hz > 0 or not self.power_tau_s > 0 or not self.clip_track_tau_s > 0:
            raise InputDataError(
                "compensation: band_hz, power_tau_s and clip_track_tau_s must be > 0")

    def as_dict(self) -> dict:
        """Plain data for the recorded configuration (the model design by name)."""
        d = {k: v for k, v in dataclasses.asdict(self).items() if k != "model_design"}
        d["model_design"] = None if self.model_design is None else self.model_design.name
        return d


def mismatched_design(design: Design, youngs_modulus_rel: float = 0.01) -> Design:
    """``design`` with its Young's modulus off by ``youngs_modulus_rel`` (a compensation model
    that is not exact)."""
    m = design.material
    return dataclasses.replace(
        design, name=f"{design.name} (E {youngs_modulus_rel:+.2%})",
        material=dataclasses.replace(m, youngs_modulus_pa=m.youngs_modulus_pa * (1.0 + youngs_modulus_rel)))


def accelerometer_of(design: Design) -> Accelerometer:
    """The design's accelerometer, or one clear line saying it has none."""
    if design.accelerometer is None:
        raise InputDataError(
            f"design {design.name!r} has no [accelerometer]: vibration compensation needs one")
    return design.accelerometer


def accelerometer_lowpass_sos(acc: Accelerometer, fs_hz: float) -> np.ndarray | None:
    """The accelerometer's digital Butterworth low-pass (None: full bandwidth)."""
    if acc.bandwidth_hz is None:
        return None
    import scipy.signal  # loaded when a filter is designed, not on import

    return scipy.signal.butter(acc.bandwidth_order, acc.bandwidth_hz, fs=fs_hz, output="sos")


class CasingAccelerometer:
    """Streaming casing accelerometer: ``(1 + gain error)·LPF(a0_axis) + white noise``.

    Parameters
    ----------
    acc : Accelerometer
    fs_hz : float
    seed : int or SeedSequence
        Seed of its noise (carried state: any split of the input gives the same output).
    noise : bool
        Its noise on/off.
    """

    def __init__(self, acc: Accelerometer, fs_hz: float, seed=0, noise: bool = True):
        self.spec = acc
        self.fs_hz = float(fs_hz)
        self.columns = np.array([AXES.index(a) for a in acc.axes], dtype=np.int64)
        sos = accelerometer_lowpass_sos(acc, fs_hz)
        self._lowpass = sos is not None
        self._sos = np.ascontiguousarray(sos if sos is not None else np.zeros((1, 6)))
        self._seed = seed
        self.sigma = acc.noise_density_m_s2_rthz * math.sqrt(fs_hz / 2) if noise else 0.0
        self.reset()

    def reset(self) -> None:
        """Back to the initial state: low-pass at rest, noise from its seed."""
        self._zi = np.zeros((self.columns.size, self._sos.shape[0], 2))
        # seeded, and drawn in order: any split of the input gives the same noise
        self._rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(self._seed), 3])))

    def measure(self, a0: np.ndarray | None, n: int) -> np.ndarray:
        """Measured acceleration of the accelerometer's axes, shape (n, n_axes)."""
        if a0 is None:
            a = np.zeros((n, self.columns.size))
        else:
            a = np.ascontiguousarray(a0[:, self.columns])
        out = np.empty_like(a)
        noise = self._rng.standard_normal(a.shape) if self.sigma > 0 else _NO_NOISE
        hit = np.empty(a.shape[1], dtype=np.bool_)
        K.accel_chunk(a, 1.0 + self.spec.gain_error, self._sos, self._zi, self._lowpass,
                      noise, self.sigma, out, hit)
        self.moving = np.flatnonzero(hit)  # axes whose measured signal is not all zero
        return out


_NO_NOISE = np.zeros((0, 0))


class CompensationFilter:
    """The modal compensation filter of one reduced model, fixed or adaptive.

    Parameters
    ----------
    model : ReducedModel
        The model the filter is built from (its casing-to-sensor paths).
    fs_hz : float
    axes : sequence of str
        Casing axes the accelerometer measures (the filter's inputs).
    f_drive_hz : float
        Centre of the adaptation band (the drive frequency).
    decimation : int
        Output decimation of the meter (weights are reported at its output instants).
    config : CompensationConfig
    mass_flow_kg_s : float
        Flow at which the model is discretised.
    sensor_range_m : float
        The displacement sensors' range: the adaptive weights hold still around clipped samples,
        and clipped samples are repaired (finite range only; see :attr:`CompensationConfig.clip_track_tau_s`).
    """

    def __init__(self, model: ReducedModel, fs_hz: float, axes, f_drive_hz: float,
                 decimation: int, config: CompensationConfig, mass_flow_kg_s: float = 0.0,
                 sensor_range_m: float = math.inf):
        self.model = check_nyquist(model, fs_hz)
        self.fs_hz = float(fs_hz)
        self.config = config
        self.kind = config.kind
        cols = [1 + AXES.index(a) for a in axes]
        d = discretise(self.model, fs_hz, mass_flow_kg_s)  # "discretised like the plant"
        n = self.model.n_modes
        gam = d.gam[:, cols].T  # (n_axes, n)
        self._lr, self._li = np.ascontiguousarray(d.lam_d.real), np.ascontiguousarray(d.lam_d.imag)
        self._gr, self._gi = np.ascontiguousarray(gam.real), np.ascontiguousarray(gam.imag)
        # y = 2·Re(c·ξ) = Σ_i 2·Re c_i·Re ξ_i − 2·Im c_i·Im ξ_i  (rows y_act, y_cor of C W);
        # kernel rows [y_act·Re, y_act·Im, y_cor·Re, y_cor·Im]
        w0 = np.empty((4, n))
        w0[0], w0[1] = 2.0 * d.c[0].real, -2.0 * d.c[0].imag
        w0[2], w0[3] = 2.0 * d.c[1].real, -2.0 * d.c[1].imag
        self._w_model = w0
        # modes the measured axes excite and the sensors see (the others have nothing to learn)
        score = np.linalg.norm(gam, axis=0) * np.max(np.abs(d.c[0:2]), axis=0)
        self.active = score > 1e-6 * max(score.max(), 1e-300)
        self.n_weights = 2 * n + 2
        adaptive = config.kind == "adaptive"
        self._prm = np.zeros(K.A_SIZE)
        self._prm[K.A_MU] = config.step if adaptive else 0.0
        self._prm[K.A_LEAK] = config.leak_per_s / fs_hz
        self._prm[K.A_ALPHA] = 1.0 - math.exp(-1.0 / (config.power_tau_s * fs_hz))
        self._prm[K.A_EPS] = 1e-3
        self._prm[K.A_DECIM] = decimation
        self._prm[K.A_WARM] = round(5 * config.power_tau_s * fs_hz)
        self._prm[K.A_RANGE] = sensor_range_m
        # the band-pass's memory: ~ its order over its bandwidth
        self._prm[K.A_HOLD] = round(config.band_order / (2 * config.band_hz) * fs_hz)
        # clip repair: a clipped sample is replaced by the tracked fundamental (LMS on cos θ,
        # sin θ; its coefficients converge at g/2 per sample)
        # (not for an adaptive filter started from zero: it has no vibration estimate to repair
        # with, and its own prediction wanders off f₃: −5.6 dB with the repair, 23.3 without)
        if math.isfinite(sensor_range_m) and (not adaptive or config.init == "model"):
            self._prm[K.A_TRACK] = 2.0 / (config.clip_track_tau_s * fs_hz)
        # the repair's vibration estimate: the model's weights when the adaptive starts there
        self._prm[K.A_REF] = 1.0 if adaptive and config.init == "model" else 0.0
        lo, hi = f_drive_hz - config.band_hz, f_drive_hz + config.band_hz
        if not 0 < lo < hi < fs_hz / 2:
            raise InputDataError(f"compensation band {lo:g}-{hi:g} Hz is outside (0, fs/2)")
        import scipy.signal

        self._bp = np.ascontiguousarray(scipy.signal.butter(
            config.band_order, [lo, hi], btype="bandpass", fs=fs_hz, output="sos"))
        self.reset()

    def reset(self) -> None:
        """Back to the initial state: zero modal state, initial weights."""
        n = self.model.n_modes
        self._xr = np.zeros(n)
        self._xi = np.zeros(n)
        w = self._w_model.copy() if self.config.init == "model" else np.zeros_like(self._w_model)
        self._w = w
        self._w0 = w.copy()
        self._wd = np.zeros((2, 2))
        ns = self._bp.shape[0]
        self._zx = np.zeros((2 * n, ns, 2))
        self._zd = np.zeros((2, ns, 2))
        self._ze = np.zeros((2, ns, 2))
        self._pw = np.zeros((4, n))  # band powers of Re ξ, Im ξ; their normalised steps
        self._pd = np.zeros(4)  # the same for cos θ, sin θ
        self._cnt = np.zeros(K.C_SIZE)
        self._trk = np.zeros(K.T_SIZE)

    @staticmethod
    def _layout(w: np.ndarray, wd: np.ndarray) -> np.ndarray:
        n = w.shape[1]
        out = np.zeros((2, 2 * n + 2))
        for c in range(2):
            out[c, 0:2 * n:2], out[c, 1:2 * n:2] = w[2 * c], w[2 * c + 1]
            out[c, 2 * n:] = wd[c]
        return out

    @property
    def weights(self) -> np.ndarray:
        """The current weights, (2, n_weights): rows y_act, y_cor, each
        ``[Re ξ₁, Im ξ₁, …, Re ξₙ, Im ξₙ, cos θ, sin θ]``."""
        return self._layout(self._w, self._wd)

    @property
    def model_weights(self) -> np.ndarray:
        """The model's weights in the layout of :attr:`weights` (the drive weights are 0)."""
        return self._layout(self._w_model, np.zeros((2, 2)))

    def process(self, acc: np.ndarray, s1: np.ndarray, s2: np.ndarray, theta: np.ndarray,
                adapt: bool = True, moving=None):
        """Compensate one chunk (``moving``: the columns of ``acc`` that are not all zero, if
        known).

        Returns
        -------
        (y_act, y_cor, s1_pred, s2_pred, weights)
            Compensated y_act and y_cor (full rate), the predicted vibration-induced parts of s1
            and s2, and the weights at the output instants (m, 2·n_weights).
        """
        n = s1.shape[0]
        ya, yc, p1, p2 = (np.empty(n) for _ in range(4))
        acc = np.ascontiguousarray(acc)
        if (adapt and self._prm[K.A_MU] > 0) or self._prm[K.A_TRACK] > 0:  # the drive reference
            cos_t, sin_t = np.cos(theta), np.sin(theta)
        else:
            cos_t = sin_t = theta[:0]
        gr, gi = self._gr, self._gi
        if moving is None:
            moving = np.flatnonzero(np.any(acc != 0.0, axis=0))
        if moving.size < acc.shape[1]:  # leaving out still axes changes no bit (x + 0·g = x)
            acc = np.ascontiguousarray(acc[:, moving])
            gr, gi = np.ascontiguousarray(gr[moving]), np.ascontiguousarray(gi[moving])
        m_max = (int(self._cnt[K.C_DEC]) + n) // int(self._prm[K.A_DECIM])
        w_out = np.empty((m_max, 2 * self.n_weights))
        m = K.compensate_chunk(self._lr, self._li, gr, gi, self._xr, self._xi,
                               self._w, self._w0, self._wd, self.active,
                               acc, s1, s2, cos_t, sin_t, self._bp, self._zx, self._zd,
                               self._ze, self._pw, self._pd, self._prm, self._cnt, self._trk, bool(adapt),
                               ya, yc, p1, p2, w_out)
        return ya, yc, p1, p2, w_out[:m]


class Compensator:
    """The compensation stage of a meter: its accelerometer and its filter.

    Built by :func:`build_compensator`; the meter calls :meth:`process` between its
    plant/drive kernel and its demodulator.
    """

    def __init__(self, accelerometer: CasingAccelerometer, filt: CompensationFilter,
                 config: CompensationConfig | None = None, model_of=None):
        self.accelerometer = accelerometer
        self.filter = filt
        self.kind = filt.kind
        self.config = config or filt.config
        self._model_of = model_of

    def follow_design(self, design: Design, model: ReducedModel, f_drive_hz: float,
                      decimation: int) -> None:
        """A new filter for the meter's new design (a fluid change mid-run: the meter knows
        its fluid, as it does for S); the accelerometer and its noise carry on."""
        self.filter = _filter_for(self.config, design, model, self.filter.fs_hz, f_drive_hz,
                                  decimation, self._model_of)

    def reset(self) -> None:
        """Back to the initial state (accelerometer and filter)."""
        self.accelerometer.reset()
        self.filter.reset()

    def process(self, a0, s1, s2, theta, adapt: bool = True):
        """Measure the casing, predict and subtract: ``(y_act, y_cor, CompensationBlock)``."""
        n = s1.shape[0]
        acc = self.accelerometer.measure(a0, n)
        ya, yc, p1, p2, w = self.filter.process(acc, s1, s2, theta, adapt,
                                                self.accelerometer.moving)
        return ya, yc, CompensationBlock(kind=self.kind, s1_pred_m=p1, s2_pred_m=p2,
                                         y_cor_residual_m=yc, weights=w)


def build_compensator(config: CompensationConfig, design: Design, model: ReducedModel,
                      fs_hz: float, f_drive_hz: float, decimation: int, seed: int = 0,
                      model_of=None) -> Compensator | None:
    """The compensation stage a meter of ``design`` runs (None when ``config.kind`` is off).

    ``model`` is the meter's own model (used for an exact filter); ``model_of(design)`` builds
    the model of ``config.model_design`` when one is given.  A design whose casing sits on a
    compliant mount has none (:class:`~vmeter.errors.DesignError`).
    """
    if config.kind == "off":
        return None
    from vmeter.errors import DesignError
    from vmeter.model.mount import has_mount

    if has_mount(design):
        raise DesignError("mount: vibration compensation runs on a rigidly mounted casing only "
                          "(its accelerometer would measure the casing, not the floor the meter's "
                          "a0 gives)")
    acc = accelerometer_of(design)
    filt = _filter_for(config, design, model, fs_hz, f_drive_hz, decimation, model_of)
    return Compensator(CasingAccelerometer(acc, fs_hz, seed), filt, config, model_of)


def _filter_for(config, design, model, fs_hz, f_drive_hz, decimation, model_of):
    acc = accelerometer_of(design)
    if config.model_design is None:
        fmodel = model
    else:
        if model_of is None:
            from vmeter.model.modal import build_model as model_of
        # the filter's model holds the meter's fluid (its mismatch is the stated one only)
        fmodel = model_of(dataclasses.replace(config.model_design, fluid=design.fluid))
    return CompensationFilter(fmodel, fs_hz, acc.axes, f_drive_hz, decimation, config,
                              design.flow.mass_flow_kg_s, design.sensors.range_m)
