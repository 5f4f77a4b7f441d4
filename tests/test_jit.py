"""The kernels are plain cached numba functions (:mod:`dsp.jit`): a second process loads them
from numba's cache (numba's public ``Dispatcher.stats``) and gets the same numbers as scipy
and numpy."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
from numba.extending import is_jitted

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, cwd, **env) -> dict:
    out = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True,
                         timeout=600, env=dict(os.environ, PYTHONPATH=str(ROOT), **env))
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_decorator_is_numbas():
    import dsp.jit

    assert dsp.jit.njit is numba.njit


def test_every_kernel_is_cached_on_disk():
    """Each kernel of the three kernel modules is a numba function declared ``cache=True``
    (read from the decorators in their source)."""
    import ast
    import inspect

    from dsp import _kernels as dk
    from vmeter.instrument import _comp_kernels as ck
    from vmeter.instrument import _meter_kernels as ik

    n = 0
    for m in (dk, ik, ck):
        for node in ast.walk(ast.parse(inspect.getsource(m))):
            if not isinstance(node, ast.FunctionDef):
                continue
            for dec in node.decorator_list:
                name = dec.func if isinstance(dec, ast.Call) else dec
                if isinstance(name, ast.Name) and name.id == "njit":
                    n += 1
                    cache = [k.value for k in getattr(dec, "keywords", []) if k.arg == "cache"]
                    assert cache and cache[0].value is True, f"{m.__name__}.{node.name}"
                    assert is_jitted(getattr(m, node.name)), node.name
    assert n >= 20


_SOSFILT = """
import json
import numpy as np
from dsp._kernels import sosfilt_chunk
sos = np.load("sos.npy"); x = np.load("x.npy")
zi = np.zeros((1, sos.shape[0], 2)); y = np.empty_like(x)
sosfilt_chunk(sos, zi, x, y)
np.save("y.npy", y)
s = sosfilt_chunk.stats
print(json.dumps({"hits": sum(s.cache_hits.values()), "misses": sum(s.cache_misses.values())}))
"""


def test_a_second_process_loads_the_kernel_from_numbas_cache(tmp_path):
    """In a fresh cache the first process compiles the kernel (a miss) and the second loads it
    (a hit, no miss); both filter as scipy's ``sosfilt`` does."""
    from scipy import signal

    sos = signal.butter(4, 0.1, output="sos")
    x = np.random.default_rng(3).standard_normal((500, 1))
    np.save(tmp_path / "sos.npy", sos)
    np.save(tmp_path / "x.npy", x)
    ref = signal.sosfilt(sos, x[:, 0])
    runs = []
    for _ in range(2):
        runs.append(_python(_SOSFILT, tmp_path, NUMBA_CACHE_DIR=str(tmp_path / "numba")))
        np.testing.assert_allclose(np.load(tmp_path / "y.npy")[:, 0], ref, rtol=1e-12,
                                   atol=1e-15)
    cold, warm = runs
    assert cold["misses"] >= 1 and cold["hits"] == 0, cold
    assert warm["hits"] >= 1 and warm["misses"] == 0, warm


_RUN = """
import json
import numpy as np
from numba.extending import is_jitted
from dsp import _kernels as dk
from vmeter.instrument import _meter_kernels as ik
from vmeter.cli import main
rc = main(["run", "--duration", "0.5", "--no-record", "--psd", "flat.csv", "--json"])
used = {f"{m.__name__}.{k}": v.stats for m in (dk, ik) for k, v in vars(m).items()
        if is_jitted(v) and v.signatures}
print(json.dumps({"rc": rc, "used": {k: [sum(s.cache_hits.values()), sum(s.cache_misses.values())]
                                     for k, s in used.items()}}))
"""


def test_a_warm_run_compiles_nothing(tmp_path):
    """The second of two shaken runs loads every kernel it calls from numba's cache."""
    (tmp_path / "flat.csv").write_text("frequency_hz,psd\n10,1e-3\n500,1e-3\n")
    for _ in range(2):  # the first run may compile; the second loads from the cache
        r = _python(_RUN, tmp_path)
    assert r["rc"] == 0
    assert len(r["used"]) >= 3, r
    compiled = {k: v for k, v in r["used"].items() if v[1] or not v[0]}
    assert not compiled, compiled


def test_scan_casing_against_numpy():
    """The bit-level scan against numpy's isfinite / != 0 (signed zeros, subnormals, ±Inf,
    NaN, one column or several moving)."""
    from vmeter.instrument._meter_kernels import scan_casing

    rng = np.random.default_rng(5)
    specials = np.array([0.0, -0.0, 5e-324, -5e-324, 1e-300, np.inf, -np.inf, np.nan, 1.0])
    for trial in range(300):
        n = int(rng.integers(1, 40))
        a = np.zeros((n, 6))
        for j in rng.choice(6, size=int(rng.integers(0, 7)), replace=False):
            k = rng.integers(0, n, size=int(rng.integers(1, n + 1)))
            a[k, j] = rng.choice(specials[:5] if trial % 3 else specials, size=k.size)
        finite, axes = scan_casing(a)
        assert finite == bool(np.isfinite(a).all())
        if finite:
            np.testing.assert_array_equal(axes, np.flatnonzero((a != 0).any(axis=0)))


_ALLOCATING = '''
import numpy as np
from dsp.jit import njit

@njit(cache=True)
def halves(n):
    a = np.empty(n)
    for i in range(n):
        a[i] = i * 0.5
    return a

@njit(cache=True)
def copy_sum(a):
    return a.copy().sum()
'''

_CALL_ALLOCATING = """
import json
import numpy as np
import kmod
for _ in range(3000):  # 2.4 GB if the arrays were never freed
    a = kmod.halves(100_000)
    s = kmod.copy_sum(a)
with open("/proc/self/status") as f:
    hwm_kb = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
print(json.dumps({"equal": bool(np.array_equal(a, np.arange(100_000) * 0.5)),
                  "sum": float(s), "ref": float(np.sum(np.arange(100_000) * 0.5)),
                  "hits": sum(kmod.halves.stats.cache_hits.values()),
                  "hwm_mb": hwm_kb / 1024}))
"""


def test_a_cached_kernel_that_allocates_runs_and_frees(tmp_path):
    """Kernels that make and return arrays, compiled into the cache and then loaded from it:
    right values (against numpy), and their arrays are freed."""
    (tmp_path / "kmod.py").write_text(_ALLOCATING)
    env = dict(PYTHONPATH=f"{ROOT}{os.pathsep}{tmp_path}", NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    runs = []
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", _CALL_ALLOCATING], cwd=tmp_path,
                             env=dict(os.environ, **env), capture_output=True, text=True,
                             timeout=600)
        assert out.returncode == 0, out.stderr
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    cold, warm = runs
    assert cold["hits"] == 0 and warm["hits"] >= 1, runs
    for r in runs:
        assert r["equal"] and r["sum"] == r["ref"], r
        assert r["hwm_mb"] < 600, r
