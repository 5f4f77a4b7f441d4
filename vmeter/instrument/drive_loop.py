"""The gain-controlled drive loop at ω₃ (§3.1): a PLL-style NCO that holds the actuation mode at
resonance (y_act lagging the drive by 90°) and a PI amplitude loop that holds |y_act|.

The loop runs inside the meter's fused sample kernel (:mod:`vmeter.instrument._meter_kernels`,
``meter_chunk``) for speed; this module owns its configuration, its tuning and its state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vmeter.instrument import _meter_kernels as K
from vmeter.model.design import Design
from vmeter.model.modal import ReducedModel

__all__ = ["DriveConfig", "drive_params", "init_drive_state"]


@dataclass(frozen=True)
class DriveConfig:
    """Tuning of the gain-controlled drive loop (PLL-style NCO + PI amplitude loop).

    Both loops (phase → frequency, amplitude → gain) act on the actuation mode's envelope, a
    first-order lag of time constant τ = 1/(ζ₃ω₃); the PI gains place each closed loop at
    natural frequency ``loop_bandwidth_rad_s`` with damping ``loop_damping``.
    """

    control_rate_hz: float = 1000.0
    detector_cutoff_hz: float = 6.0
    loop_bandwidth_rad_s: float = 8.0
    loop_damping: float = 1.0
    freq_span_rel: float = 0.15
    gain_max_rel: float = 200.0
    lock_phase_rad: float = 0.02
    lock_amplitude_rel: float = 0.005
    lock_hold_s: float = 0.05
    #: Lock is lost only when an error exceeds this multiple of its lock tolerance for
    #: ``lock_hold_s`` (hysteresis).
    lock_loss_factor: float = 10.0



def drive_params(model: ReducedModel, design: Design, fs_hz: float, cfg: DriveConfig,
                  f0_hz: float, g_ref: float, decimation: int) -> np.ndarray:
    """The drive loop's tuning as a :data:`~vmeter.instrument._meter_kernels.DRIVE_PARAMS` record."""
    p = np.zeros(1, dtype=K.DRIVE_PARAMS)
    zeta = float(model.zeta[model.act_mode])
    tau = 1.0 / (zeta * 2 * math.pi * f0_hz)
    p["f0_hz"] = f0_hz
    p["fspan_hz"] = cfg.freq_span_rel * f0_hz
    p["amp_set_m"] = design.actuator.amplitude_m
    p["gain_ref_nm"] = g_ref
    p["gain_max"] = cfg.gain_max_rel
    # Both loops see a first-order envelope of time constant τ; a PI closes each into a
    # second-order loop τs² + (1 + k·kp)s + k·ki with natural frequency ω_n and damping ζ_c
    # (no pole-zero cancellation: a wound-up integrator then decays at ω_n, not at 1/τ).
    wn, zc = cfg.loop_bandwidth_rad_s, cfg.loop_damping
    # phase loop: e ≈ −τ·Δω/(τs+1), Δω = 2π(kp·e + ki∫e)  (k = 2πτ)
    p["kp_phase"] = max(0.0, 2 * zc * wn * tau - 1) / (2 * math.pi * tau)
    p["ki_phase"] = wn**2 / (2 * math.pi)
    # amplitude loop: A/g = A_set/(τs+1) in normalised units (k = 1)
    kp_amp = max(0.0, 2 * zc * wn * tau - 1)
    ki_amp = tau * wn**2
    p["kp_amp"] = kp_amp
    p["ki_amp"] = ki_amp
    t_zero = kp_amp / ki_amp
    p["amp_ref_coef"] = (1.0 - math.exp(-1.0 / (cfg.control_rate_hz * t_zero))
                         if t_zero > 0 else 1.0)
    p["alpha"] = 1.0 - math.exp(-2 * math.pi * cfg.detector_cutoff_hz / fs_hz)
    p["ctrl_samples"] = max(1, int(round(fs_hz / cfg.control_rate_hz)))
    p["lock_phase_rad"] = cfg.lock_phase_rad
    p["lock_amp_rel"] = cfg.lock_amplitude_rel
    p["lock_ticks"] = max(1, int(round(cfg.lock_hold_s * cfg.control_rate_hz)))
    p["lock_loose"] = cfg.lock_loss_factor
    # The ZOH holds M_act for one sample: it acts half a sample late, so y_act seen against the
    # sampled drive phase lags by an extra ω·T/2; the lock point is the continuous plant's −90°.
    p["phase_comp_rad_per_hz"] = math.pi / fs_hz
    p["dt_s"] = 1.0 / fs_hz
    p["decimation"] = decimation
    return p


def init_drive_state(f_drive0_hz: float, fs_hz: float) -> np.ndarray:
    """The drive loop at rest: unlocked, its NCO at ``f_drive0_hz``, phase 0."""
    return K.init_drive_state(f_drive0_hz, 1.0 / fs_hz)
