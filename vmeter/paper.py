"""The paper's numbers that the experiments are compared with (§3.2–3.3, Eq 15, Table 1)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Table1Row:
    """One row of the paper's Table 1."""

    experiment: int
    #: Disturbance RMS, the integral of the measured a_y PSD (m/s²).
    disturbance_rms_m_s2: float
    #: The meter's measured RMS flow error ("FlowPlot RMS"), as phase (rad).
    measured_rad: float
    #: The model's Eq 16 estimate σ_Δφ (rad).
    model_rad: float


#: Table 1 of the paper (mrad converted to rad).
TABLE1 = (
    Table1Row(1, 0.0072, 0.041e-3, 0.022e-3),
    Table1Row(2, 0.0113, 0.189e-3, 0.194e-3),
    Table1Row(3, 0.0377, 0.756e-3, 0.826e-3),
    Table1Row(4, 0.1492, 3.184e-3, 3.525e-3),
    Table1Row(5, 0.2977, 7.797e-3, 7.024e-3),
)

#: The multisine band of the Table 1 disturbances (§3.3).
TABLE1_BAND_HZ = (10.0, 500.0)

#: The paper's sweep, Eq 15.
SWEEP_F1_HZ = 10.0
SWEEP_F2_HZ = 200.0
SWEEP_DURATION_S = 600.0

#: Fig 8 criterion band around the actuation mode and the Coriolis-mode peak.
FIT_BAND_HZ = (83.0, 93.0)
CORIOLIS_PEAK_HZ = 42.0

#: The shaker platform's suspension mode (Fig 7: "low frequent (25 Hz) suspended platform").
PLATFORM_MODE_HZ = 25.0


def paper_flat_ratio_rad_per_m_s2() -> float:
    """σ_Δφ / RMS of the paper's model for its flat experiments 4 and 5 (≈ 23.6 mrad per m/s²)."""
    r4, r5 = TABLE1[3], TABLE1[4]
    return 0.5 * (r4.model_rad / r4.disturbance_rms_m_s2 + r5.model_rad / r5.disturbance_rms_m_s2)
