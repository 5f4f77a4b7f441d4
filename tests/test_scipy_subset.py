"""dsp.scipy_subset against scipy itself (hypothesis), the Hann window against scipy's, and the
reason the subset exists: the commands it serves do not import those scipy modules."""

import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.integrate
import scipy.optimize
import scipy.signal as ss
from hypothesis import given, settings
from hypothesis import strategies as st

from dsp.accumulate import get_window
from dsp.scipy_subset import bisect, butter_lowpass_sos, cumulative_trapezoid, sosfreqz

SETTINGS = settings(max_examples=200, deadline=None)


@SETTINGS
@given(order=st.integers(1, 10), ratio=st.floats(1e-4, 0.2499), fs_hz=st.floats(10.0, 1e6))
def test_butter_lowpass_sos_is_scipys(order, ratio, fs_hz):
    """The same sections as scipy.signal.butter (below fs/4, where its layout is defined) and
    the same response."""
    cutoff = ratio * fs_hz
    sos = butter_lowpass_sos(order, cutoff, fs_hz)
    ref = ss.butter(order, cutoff, fs=fs_hz, output="sos")
    assert sos.shape == ref.shape
    np.testing.assert_allclose(sos, ref, rtol=1e-9, atol=1e-12 * np.max(np.abs(ref)))
    f = np.linspace(0, fs_hz / 2, 65)
    _, h = ss.sosfreqz(sos, worN=f, fs=fs_hz)
    _, h_ref = ss.sosfreqz(ref, worN=f, fs=fs_hz)
    np.testing.assert_allclose(h, h_ref, rtol=1e-6, atol=1e-9)


@SETTINGS
@given(order=st.integers(1, 8), lo=st.floats(0.01, 0.2), width=st.floats(0.01, 0.25),
       kind=st.sampled_from(["butter", "cheby1", "ellip"]),
       f=st.lists(st.floats(-0.5, 0.5), min_size=1, max_size=40))
def test_sosfreqz_is_scipys(order, lo, width, kind, f):
    """Any sections (band-passes of three families): scipy.signal.sosfreqz's response, and its
    conjugate at negative frequencies."""
    fs = 1000.0
    band = [lo * fs, min(lo + width, 0.49) * fs]
    if kind == "butter":
        sos = ss.butter(order, band, btype="bandpass", fs=fs, output="sos")
    elif kind == "cheby1":
        sos = ss.cheby1(order, 0.5, band, btype="bandpass", fs=fs, output="sos")
    else:
        sos = ss.ellip(order, 0.5, 60, band, btype="bandpass", fs=fs, output="sos")
    f_hz = np.array(f) * fs
    _, h_ref = ss.sosfreqz(sos, worN=np.abs(f_hz), fs=fs)
    h_ref = np.where(f_hz < 0, np.conj(h_ref), h_ref)
    peak = np.max(np.abs(ss.sosfreqz(sos, worN=512, fs=fs)[1]))
    np.testing.assert_allclose(sosfreqz(sos, f_hz, fs), h_ref, rtol=1e-9, atol=1e-12 * peak)


@SETTINGS
@given(steps=st.lists(st.sampled_from([0.0, 0.5, 1.0, 3.7, 1e-3]), min_size=1, max_size=60),
       rows=st.integers(1, 3), seed=st.integers(0, 2**32 - 1))
def test_cumulative_trapezoid_is_scipys_bit_for_bit(steps, rows, seed):
    """The same bits as scipy.integrate.cumulative_trapezoid(initial=0), repeated abscissae
    (a PSD's jumps) included, for 1-D and stacked rows."""
    x = np.concatenate([[2.0], 2.0 + np.cumsum(steps)])
    y = np.random.default_rng(seed).standard_normal((rows, x.size))
    ref = scipy.integrate.cumulative_trapezoid(y, x, axis=-1, initial=0.0)
    assert np.array_equal(cumulative_trapezoid(y, x), ref)
    assert np.array_equal(cumulative_trapezoid(y[0], x), ref[0])


@SETTINGS
@given(root=st.floats(-10.0, 10.0), lo_off=st.floats(0.01, 5.0), hi_off=st.floats(0.01, 5.0),
       power=st.sampled_from([1, 3, 5]), xtol=st.sampled_from([1e-3, 1e-8, 1e-12]))
def test_bisect_is_scipys(root, lo_off, hi_off, power, xtol):
    """The root scipy.optimize.bisect finds, within the tolerance, for odd powers (flat at the
    root for power > 1); None where scipy refuses (no sign change)."""
    def fun(x):
        return (x - root) ** power

    lo, hi = root - lo_off, root + hi_off
    got = bisect(fun, lo, hi, xtol)
    ref = scipy.optimize.bisect(fun, lo, hi, xtol=xtol)
    assert abs(got - ref) <= 2 * xtol + 4 * np.finfo(float).eps * abs(root)
    assert abs(got - root) <= xtol + 4 * np.finfo(float).eps * max(abs(root), 1.0)
    assert bisect(fun, root + lo_off, root + lo_off + hi_off, xtol) is None
    with pytest.raises(ValueError):
        scipy.optimize.bisect(fun, root + lo_off, root + lo_off + hi_off, xtol=xtol)


@settings(max_examples=100, deadline=None)
@given(n=st.integers(1, 70_000))
def test_hann_window_is_scipys(n):
    """numpy's Hann of n + 1 points less the last: scipy's periodic Hann to rounding."""
    np.testing.assert_allclose(get_window("hann", n), ss.get_window("hann", n), rtol=0,
                               atol=1e-15)


@pytest.mark.parametrize("window", ["hann", ("tukey", 0.3), "hamming"])
@pytest.mark.parametrize("n", [0, -3, 2.5, True])
def test_window_length_below_one_is_refused_whatever_scipy(window, n):
    """No empty window, whichever scipy is installed (scipy < 1.17 returns one for n = 0)."""
    with pytest.raises(ValueError, match="window length"):
        get_window(window, n)


def test_other_windows_are_scipys():
    assert np.array_equal(get_window(("tukey", 0.3), 100), ss.get_window(("tukey", 0.3), 100))
    assert np.array_equal(get_window("hamming", 33), ss.get_window("hamming", 33))


SCIPY_MODULES = ("scipy.signal", "scipy.integrate", "scipy.optimize")


def _scipy_loaded_by(*argv):
    code = ("import atexit, json, sys\n"
            f"atexit.register(lambda: print(json.dumps([m for m in {SCIPY_MODULES!r} "
            "if m in sys.modules])))\n"
            f"sys.argv = ['vmeter', *{list(argv)!r}]\n"
            "from vmeter.cli import entry\n"
            "entry()\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [("run", "--duration", "0.2", "--no-record"),
                                  ("estimate", "--rms", "0.1")])
def test_the_commands_the_subset_serves_import_none_of_its_scipy_modules(argv):
    """The subset's reason: a run and an Eq 16 estimate import neither scipy.signal nor
    scipy.integrate nor scipy.optimize (were one imported anyway, its copy here should go)."""
    assert _scipy_loaded_by(*argv) == []
