"""The casing on its mount: one axis against the closed-form single-degree-of-freedom
transmissibility, the rigidly mounted heavy casing against the rigid-casing model (Eq 10 by a
linear solve per frequency), the tube's reaction against the coupled FE model's eigenfrequencies (scipy.linalg.eigh,
no modal reduction), the time-domain plant and meter on a mount against scipy's ZOH and Eq 16,
the design sections and ``vmeter site --mount``."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from vmeter.errors import DesignError
from vmeter.frequency import transfer
from vmeter.model import default_design
from vmeter.model.design import Casing, Mount, loads_design, validate
from vmeter.model.modal import AXES
from vmeter.model.mount import casing_response, mounted_state_space

RECORDING = Path(__file__).resolve().parents[1] / "recordings" / "table1-exp4.mcap"
F_HZ = np.linspace(0.5, 1000.0, 1500)


def _on(model, casing=None, mount=None):
    """The model with its design on ``casing`` and ``mount`` (the tube is the same)."""
    d = dataclasses.replace(model.design, casing=casing, mount=mount)
    validate(d)
    return dataclasses.replace(model, design=d)


def _sdof(f_hz, m, k, c):
    """|(k + icω)/(k − mω² + icω)| as a complex ratio: a mass on a spring and damper whose
    base moves."""
    w = 2 * np.pi * np.asarray(f_hz)
    return (k + 1j * c * w) / (k - m * w**2 + 1j * c * w)


def _rigid_casing_T(model, f_hz, axis):
    """T_Δφ,a0 of the rigid-casing model (Eq 10, Eq 14 with the demodulator): C·(jωI − A)⁻¹·B of
    ``model.state_space()`` by a linear solve at each frequency (no eigendecomposition)."""
    ss = model.state_space(0.0)
    j = 1 + AXES.index(axis)
    eye = np.eye(ss.A.shape[0])
    h = np.array([ss.C[1] @ scipy.linalg.solve(2j * np.pi * f * eye - ss.A, ss.B[:, j])
                  for f in np.asarray(f_hz)])
    e = model.design.electronics
    lp = transfer.lowpass_response(f_hz - transfer.actuation_frequency_hz(model), e.lpf_cutoff_hz,
                                   e.lpf_order, e.fs_hz)
    return 2.0 / model.design.actuator.amplitude_m * h * lp


def test_one_axis_is_the_sdof_transmissibility(air):
    """A heavy casing (the tube's mass is 3e-10 of it) on an isolator along ay only: the casing's
    acceleration per floor acceleration is the closed form to 1e-6, and so is T over the
    rigid-casing T; the other axes follow the floor."""
    m, fc, zeta = 1e6, 10.0, 0.1
    model = _on(air, Casing(m, (1e3, 1e3, 1e3)),
                Mount(corner_hz=fc, damping_ratio=zeta, rigid_axes=("ax", "az", "rx", "ry", "rz")))
    w = 2 * np.pi * fc
    ref = _sdof(F_HZ, m, m * w**2, 2 * zeta * m * w)
    h = casing_response(model, F_HZ)
    assert np.max(np.abs(h[:, 1, 1] / ref - 1)) < 1e-6
    others = [i for i in range(6) if i != 1]
    assert np.max(np.abs(h[:, others][:, :, others] - np.eye(5))) < 1e-6
    t = transfer.transmissibility(model, F_HZ, "ay")
    assert np.max(np.abs(t / (_rigid_casing_T(air, F_HZ, "ay") * ref) - 1)) < 1e-6
    assert np.max(np.abs(ref)) == pytest.approx(np.sqrt(1 + 4 * zeta**2) / (2 * zeta), rel=1e-2)


def test_a_rotation_axis_by_its_stiffness_and_damping(air):
    """The per-axis form on rz (N·m/rad, N·m·s/rad) against the closed form with the casing's
    moment of inertia, 1e-6."""
    inertia, k, c = 1e5, 4e7, 2e4
    model = _on(air, Casing(1e8, (1e5, 1e5, inertia)),
                Mount(stiffness_n_m_rad=(1.0, 1.0, k), damping_n_m_s_rad=(1.0, 1.0, c),
                      rigid_axes=("ax", "ay", "az", "rx", "ry")))
    h = casing_response(model, F_HZ)
    assert np.max(np.abs(h[:, 5, 5] / _sdof(F_HZ, inertia, k, c) - 1)) < 1e-6


def test_a_rigidly_mounted_heavy_casing_is_the_rigid_casing_model(air):
    """No [casing], a 1e12 kg [casing] with no [mount], and one on a mount rigid on every axis:
    T of every axis equals the rigid-casing model's (a linear solve) to 1e-9 of its peak, S is unchanged;
    on a 10 kHz isolator the heavy casing's T is the rigid-casing T times the closed form, 1e-9."""
    heavy = Casing(1e12, (1e9, 1e9, 1e9))
    variants = [air, _on(air, heavy), _on(air, heavy, Mount(corner_hz=10.0, rigid_axes=AXES))]
    s0 = transfer.sensitivity(air)
    for axis in AXES:
        ref = _rigid_casing_T(air, F_HZ, axis)
        scale = np.max(np.abs(ref))
        for model in variants:
            t = transfer.transmissibility(model, F_HZ, axis)
            assert np.max(np.abs(t - ref)) < 1e-9 * scale, axis
    for model in variants:
        assert transfer.sensitivity(model) == pytest.approx(s0, rel=1e-9)
    fc = 1e4
    stiff = _on(air, heavy, Mount(corner_hz=fc, damping_ratio=0.1))
    w = 2 * np.pi * fc
    peak = max(np.max(np.abs(_rigid_casing_T(air, F_HZ, a))) for a in AXES)
    for axis, inertia in zip(AXES, (1e12,) * 3 + (1e9,) * 3):
        ref = _rigid_casing_T(air, F_HZ, axis) * _sdof(F_HZ, inertia, inertia * w**2, 0.2 * inertia * w)
        assert np.max(np.abs(transfer.transmissibility(stiff, F_HZ, axis) - ref)) < 1e-9 * peak, axis


def _coupled_fe_frequencies_hz(model):
    """Undamped natural frequencies of tube + casing + mount from the FE matrices themselves:
    DOFs [q (the tube's free DOFs, relative to the casing), w (the casing, relative to the
    floor)], kinetic energy ½(R·ẇ + q̇)ᵀM(R·ẇ + q̇) + ½ẇᵀM_c ẇ, potential ½qᵀKq + ½wᵀK_m w."""
    fe, d = model.fe, model.design
    mc = np.diag(np.r_[[d.casing.mass_kg] * 3, d.casing.inertia_kg_m2])
    k_m, _ = d.mount.per_axis(d.casing)
    MR = fe.M @ fe.R
    mass = np.block([[fe.M, MR], [MR.T, mc + fe.R.T @ MR]])
    stiff = scipy.linalg.block_diag(fe.K, np.diag(k_m))
    w2 = scipy.linalg.eigh(stiff, mass, eigvals_only=True, subset_by_index=[0, 11])
    return np.sqrt(w2) / (2 * np.pi)


def test_the_tube_reaction_moves_the_modes_as_the_coupled_fe_model(air):
    """A light casing (10 g, its inertia comparable to the tube's): the mounted state space's
    eigenfrequencies (12 tube modes, lightly damped) are the coupled FE model's within 1e-5,
    where a casing that ignored the tube's reaction would be off by far more."""
    d = dataclasses.replace(air.design, damping=dataclasses.replace(air.design.damping, ratio=(1e-4,)))
    model = dataclasses.replace(air, design=d, zeta=np.full(air.n_modes, 1e-4))
    model = _on(model, Casing(0.01, (2e-6, 2e-6, 2e-6)), Mount(corner_hz=30.0, damping_ratio=1e-4))
    lam = np.linalg.eigvals(mounted_state_space(model).A)
    f = np.sort(np.abs(lam[lam.imag > 0])) / (2 * np.pi)
    ref = _coupled_fe_frequencies_hz(model)
    assert np.max(np.abs(f[:10] / ref[:10] - 1)) < 1e-5, (f[:10], ref[:10])
    bare = np.sort(np.r_[air.frequencies_hz, [30.0] * 6])
    assert np.max(np.abs(bare[:10] / ref[:10] - 1)) > 10 * np.max(np.abs(f[:10] / ref[:10] - 1))


def test_casing_and_mount_sections_load_and_round_trip():
    text = default_design().to_toml() + (
        "\n[casing]\nmass_kg = 2.5\ninertia_kg_m2 = [0.01, 0.02, 0.03]\n"
        "\n[mount]\nstiffness_n_m = [1e4, 2e4, 3e4]\ndamping_n_s_m = [10.0, 20.0, 30.0]\n"
        "rigid_axes = [\"rx\", \"ry\", \"rz\"]\n")
    d = loads_design(text)
    assert d.casing == Casing(2.5, (0.01, 0.02, 0.03))
    assert d.mount.stiffness_n_m == (1e4, 2e4, 3e4) and d.mount.rigid_axes == ("rx", "ry", "rz")
    assert loads_design(d.to_toml()) == d
    iso = dataclasses.replace(d, mount=Mount(corner_hz=8.0, damping_ratio=0.2))
    assert loads_design(iso.to_toml()) == iso
    k, c = iso.mount.per_axis(iso.casing)
    assert k[1] == pytest.approx(2.5 * (2 * np.pi * 8.0) ** 2) and c[5] == pytest.approx(0.4 * 0.03 * 2 * np.pi * 8)


@pytest.mark.parametrize("extra, needle", [
    ("[mount]\ncorner_hz = 10.0\n", "mount: needs a [casing]"),
    ("[casing]\nmass_kg = -1.0\n", "casing.mass_kg: must be in"),
    ("[casing]\ninertia_kg_m2 = [1.0, 2.0]\n", "casing.inertia_kg_m2: must be a list of three"),
    ("[casing]\n[mount]\ncorner_hz = 10.0\nstiffness_n_m = [1.0, 1.0, 1.0]\n", "not both"),
    ("[casing]\n[mount]\nstiffness_n_m = [1.0, 1.0, 1.0]\ndamping_n_s_m = [1.0, 1.0, 1.0]\n",
     "mount.stiffness_n_m_rad: needed for the axes rx, ry, rz"),
    ("[casing]\n[mount]\ncorner_hz = 10.0\nrigid_axes = [\"up\"]\n", "unknown axis 'up'"),
    ("[casing]\n[mount]\ncorner_hz = 10.0\ndamping_ratio = 0.0\n", "mount.damping_ratio: must be in"),
])
def test_bad_casing_and_mount_are_one_line(extra, needle):
    with pytest.raises(DesignError) as exc:
        loads_design(extra)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_the_model_cache_tells_a_mounted_design_apart():
    from vmeter.model.cache import entry_key

    d = default_design()
    mounted = dataclasses.replace(d, casing=Casing(), mount=Mount(corner_hz=10.0))
    keys = {entry_key("model", x) for x in (d, mounted, dataclasses.replace(mounted, mount=Mount(corner_hz=11.0)))}
    assert len(keys) == 3


def test_the_mounted_plant_is_scipy_zoh_of_the_mounted_state_space(air):
    """The time-domain plant of a casing on an isolator (18 complex states) equals
    cont2discrete(zoh) + dlsim of the mounted state space, 1e-9 of each output's peak."""
    from vmeter.instrument.plant import DiscretePlant

    model = _on(air, Casing(0.5, (5e-4,) * 3), Mount(corner_hz=40.0, damping_ratio=0.1))
    fs = model.design.electronics.fs_hz
    ss = mounted_state_space(model, 3e-4)
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), 1 / fs, "zoh")
    u = np.random.default_rng(1).standard_normal((4000, 7)) * np.array([1e-6, 0.1, 0.1, 0.1, 1, 1, 1])
    _, y_ref, _ = scipy.signal.dlsim((Ad, Bd, Cd, Dd, 1 / fs), u)
    plant = DiscretePlant(model, fs)
    plant.set_flow(3e-4)
    assert plant.n_states == air.n_modes + 6
    y = plant.run_open_loop(u)
    assert np.max(np.abs(y - y_ref) / np.max(np.abs(y_ref), axis=0)) < 1e-9


def test_the_time_domain_meter_on_an_isolator_agrees_with_eq16():
    """A 0.5 kg casing on a 40 Hz isolator under the paper's exp 4 floor (0.149 m/s², 10–500 Hz,
    60 s): the reading's Δφ RMS (less the sensor-noise floor) is Eq 16 of the mounted model
    within 10 %, and well below the rigid casing's."""
    from vmeter.instrument import simulate
    from vmeter.model import build_model

    d = dataclasses.replace(default_design(), casing=Casing(0.5, (5e-4,) * 3),
                            mount=Mount(corner_hz=40.0, damping_ratio=0.1))
    m = build_model(d)
    f, p = transfer.flat_psd(0.1492, 10.0, 500.0, n=4000)
    est = transfer.sigma_dphi(m, f, p)
    s = simulate(d, 60.0, 0.0, psd=(f, p), seed=2, model=m)
    noise = simulate(d, 60.0, 0.0, seed=102, model=m).dphi_rms_rad
    measured = np.sqrt(max(s.dphi_rms_rad**2 - noise**2, 0.0))
    assert abs(measured / est - 1) < 0.10, (measured, est)
    assert est < 0.5 * transfer.sigma_dphi(build_model(default_design()), f, p)


def test_a_mounted_meter_changes_fluid_and_refuses_compensation(air):
    """set_fluid carries the casing's states over; compensation (its accelerometer would
    measure the casing, not the a0 it is given) and an overdamped mount are one-line refusals."""
    from vmeter.instrument import MeterConfig, VirtualMeter
    from vmeter.instrument.compensation import CompensationConfig
    from vmeter.instrument.plant import DiscretePlant

    d = dataclasses.replace(default_design(), casing=Casing(0.5, (5e-4,) * 3),
                            mount=Mount(corner_hz=40.0, damping_ratio=0.1))
    meter = VirtualMeter(d)
    a0 = np.zeros((2000, 6))
    a0[:, 1] = 0.1 * np.sin(2 * np.pi * 30.0 * np.arange(2000) / d.electronics.fs_hz)
    meter.process(a0)
    x = meter.plant.physical_state()
    meter.set_fluid("water")
    n = meter.model.n_modes
    assert np.allclose(meter.plant.physical_state()[2 * n:], x[2 * n:], rtol=1e-9, atol=1e-18)
    assert np.any(x[2 * n:] != 0)
    meter.process(a0)
    with pytest.raises(DesignError, match="rigidly mounted casing only"):
        VirtualMeter(d, MeterConfig(compensation=CompensationConfig(kind="model")))
    with pytest.raises(DesignError, match="overdamped"):
        DiscretePlant(_on(air, Casing(), Mount(corner_hz=10.0, damping_ratio=2.0)), 10_000.0)


def _site(*args):
    return subprocess.run([sys.executable, "-m", "vmeter.cli", "site", str(RECORDING), *args],
                          capture_output=True, text=True, timeout=300)


def test_site_mount_on_a_recorded_floor():
    """``site --mount 10`` on the Table 1 exp 4 log (multisine 10–500 Hz, its error from the
    85–92 Hz drive band): σΔφ on the isolator is the plain one times about the closed-form
    transmissibility at the drive frequency (1 kg casing, ζ 0.05), both with their intervals;
    the text names both."""
    r = _site("--mount", "10", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)["designs"][0]
    iso = d["isolated"]
    assert d["isolator"] == {"corner_hz": 10.0, "damping_ratio": 0.05, "casing_mass_kg": 1.0,
                             "casing_inertia_kg_m2": [1e-3, 1e-3, 1e-3]}
    expect = abs(_sdof(d["f50_hz"], 1.0, (2 * np.pi * 10) ** 2, 0.1 * 2 * np.pi * 10))
    assert iso["sigma_dphi_rad"] / d["sigma_dphi_rad"] == pytest.approx(expect, rel=0.1)
    lo, hi = iso["sigma_dphi_ci95_rad"]
    assert lo < iso["sigma_dphi_rad"] < hi
    import vmeter

    api = vmeter.site(str(RECORDING), mount=Mount(corner_hz=10.0))["designs"][0]
    assert api["isolated"]["sigma_dphi_rad"] == pytest.approx(iso["sigma_dphi_rad"], rel=1e-12)
    text = _site("--mount", "10,0.05")
    assert text.returncode == 0, text.stderr
    assert "on an isolator at 10 Hz, damping ratio 0.05" in text.stdout
    assert "x without the isolator" in text.stdout


@pytest.mark.parametrize("value, needle", [("abc", "expected CORNER_HZ"), ("0", "corner_hz: must be in"),
                                           ("10,-1", "damping_ratio: must be in"), ("1,2,3", "expected")])
def test_site_bad_mount_is_one_line_exit_2(value, needle):
    r = _site("--mount", value)
    assert r.returncode == 2 and r.stdout == ""
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
