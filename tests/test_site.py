"""`vmeter site`: the dominant band read off Eq 16's fine grid, and spectra outside 1–80 Hz."""

import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.integrate

from vmeter.frequency import transfer
from vmeter.model import default_design
from vmeter.studies.floor_spectra import Spectrum
from vmeter.studies.site import assess_site


def _site_json(tmp_path, f_hz, psd):
    csv = tmp_path / "floor.csv"
    csv.write_text("frequency_hz,psd\n" + "".join(f"{float(f)!r},{float(p)!r}\n" for f, p in zip(f_hz, psd)))
    r = subprocess.run([sys.executable, "-m", "vmeter.cli", "site", "--json", str(csv)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    return json.loads(r.stdout)


def _brute_force(model, f_lo, f_hi, level):
    """Eq 16's running mean square on a uniform 0.002 Hz grid (far finer than any resonance of
    the default design), its 5/50/95 % quantiles and its densest frequency."""
    f = np.arange(f_lo, f_hi + 1e-9, 0.002)
    dens = np.abs(transfer.transmissibility(model, f, "ay", True)) ** 2 * level
    c2 = scipy.integrate.cumulative_trapezoid(dens, f, initial=0.0)
    q = {k: float(np.interp(x * c2[-1], c2, f)) for k, x in
         (("f05_hz", 0.05), ("f50_hz", 0.5), ("f95_hz", 0.95))}
    return q, float(f[np.argmax(dens)]), float(np.sqrt(c2[-1]))


def test_dominant_band_of_a_flat_psd_does_not_depend_on_its_points(tmp_path, air):
    """A flat PSD given by 2 points and by 201 points is the same floor: the same band, the
    same median and peak as a brute-force integral on a uniform fine grid."""
    level = 1e-6
    ref, peak, sigma = _brute_force(air, 1.0, 500.0, level)
    for n in (2, 201):
        f = np.linspace(1.0, 500.0, n)
        d = _site_json(tmp_path, f, np.full(n, level))["designs"][0]
        for k, v in ref.items():
            assert d[k] == pytest.approx(v, abs=0.1), (n, k, d[k], v)
        assert d["peak_hz"] == pytest.approx(peak, abs=0.2), n
        assert d["sigma_dphi_rad"] == pytest.approx(sigma, rel=1e-3)
        assert d["bands"][0]["centre_hz"] == 80.0  # 71–89 Hz holds the drive resonance


def test_dominant_band_with_compensation_is_read_on_the_fine_grid():
    """The compensated path (its filter's model 5 % off, so something is left) reads its band
    off the fine grid too: 2 and 201 points agree."""
    design = default_design()
    assert design.accelerometer is not None
    out = []
    for n in (2, 201):
        f = np.linspace(1.0, 500.0, n)
        sp = Spectrum(name="flat", f_hz=f, psd=np.full(n, 1e-6), source_id="flat")
        out.append(assess_site(sp, [("default", design)], compensate="model",
                               youngs_error_rel=0.05)["designs"][0])
    for k in ("f05_hz", "f50_hz", "f95_hz"):
        assert np.isfinite(out[0][k])
        assert out[0][k] == pytest.approx(out[1][k], abs=0.2), k


def test_site_of_a_psd_above_80_hz_answers(tmp_path, air):
    """A floor measured from 100 Hz up has no VC class (the criteria stop at 80 Hz), and it
    misses the design's error band (80–95 Hz): one-line warnings and no number, exit 0."""
    f = np.array([100.0, 300.0])
    rep = _site_json(tmp_path, f, np.full(2, 1e-6))
    assert rep["vc_class"] is None
    msgs = [w["message"] for w in rep["warnings"] if w["code"] == "bandwidth"]
    assert msgs and "no whole band" in msgs[0] and "\n" not in msgs[0]
    d = rep["designs"][0]
    assert d["sigma_dphi_rad"] is None and d["flow_error_g_h"] is None
    w = [x["message"] for x in d["warnings"] if x["code"] == "bandwidth"]
    assert w and "100–300 Hz" in w[0] and "80.1–94.8 Hz" in w[0]
