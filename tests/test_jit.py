"""numba imported without its start-up probes (:mod:`dsp.jit`), in fresh interpreters."""

from __future__ import annotations

import importlib.util
import inspect
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, cwd) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


_AFTER_IMPORT = """
import json, sys
{before}
import dsp.jit
names = dsp.jit.PROBED + dsp.jit.VERSION_CHECKED
loaded = {{m: m in sys.modules for m in names}}
import importlib
later = {{}}
for m in names:
    try:
        importlib.import_module(m)
        later[m] = True
    except ImportError:
        later[m] = False
print(json.dumps({{"loaded": loaded, "later": later}}))
"""


def _installed(m: str) -> bool:
    return importlib.util.find_spec(m.split(".")[0]) is not None


def test_probes_hidden_while_numba_loads_and_importable_after(tmp_path):
    r = _python(_AFTER_IMPORT.format(before=""), tmp_path)
    assert not any(r["loaded"].values()), r  # numba's registries were built without them
    for m in ("yaml", "cffi", "scipy.linalg", "scipy"):  # and they import as usual afterwards
        if _installed(m):
            assert r["later"][m], m


def test_numba_config_file_keeps_yaml(tmp_path):
    if not _installed("yaml"):
        pytest.skip("PyYAML not installed")
    (tmp_path / ".numba_config.yaml").write_text("{}\n")
    r = _python(_AFTER_IMPORT.format(before=""), tmp_path)
    assert r["loaded"]["yaml"], "numba must be able to read .numba_config.yaml"


def test_already_imported_scipy_linalg_gives_numba_blas(tmp_path):
    code = """
import json
import numpy as np
import scipy.linalg
from dsp.jit import njit

@njit
def dot(a, b):
    return np.dot(a, b)

print(json.dumps({"dot": float(dot(np.arange(3.0), np.ones(3)))}))
"""
    assert _python(code, tmp_path)["dot"] == 3.0


def test_kernels_need_no_blas():
    """What hiding scipy.linalg costs: numba cannot compile BLAS calls; no kernel makes one."""
    from numba.core.registry import CPUDispatcher

    from dsp import _kernels as dk
    from vmeter.instrument import _comp_kernels as ck
    from vmeter.instrument import _meter_kernels as ik

    blas = re.compile(r"np\.(dot|vdot|matmul|linalg|inner|kron)\b|[\w\])]\s*@\s*[\w(\[]")
    n = 0
    for mod in (dk, ik, ck):
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher):
                n += 1
                src = inspect.getsource(obj.py_func)
                body = src.split("\n", 1)[1] if src.startswith("@") else src
                assert not blas.search(body), f"{mod.__name__}.{name} calls BLAS"
    assert n >= 20


_KERNEL = """
import json, sys
import numpy as np
import dsp.jit
from dsp._kernels import sosfilt_chunk
sos = np.load("sos.npy"); x = np.load("x.npy")
zi = np.zeros((1, sos.shape[0], 2)); y = np.empty_like(x)
sosfilt_chunk(sos, zi, x, y)
np.save("y.npy", y)
from numba.core import entrypoints
from numba.core.runtime import rtsys
out = {{"registries": dsp.jit._Registries.built,
        "arraymath": "numba.np.arraymath" in sys.modules,
        "probed": [m for m in dsp.jit.PROBED if m in sys.modules],
        "runtime_compiled": rtsys._init,
        "entry_points": entrypoints._already_initialized,
        "metadata_lazy": type(sys.modules["importlib.metadata"]).__name__ == "_LazyModule"}}
{after}
print(json.dumps(out))
"""

_COMPILE_AFTER = """
from dsp.jit import njit
@njit
def total(a):
    return np.sum(a) + np.cumsum(a)[-1]
out["total"] = float(total(np.arange(4.0)))
out["arraymath_after"] = "numba.np.arraymath" in sys.modules
out["runtime_compiled_after"] = rtsys._init
out["entry_points_after"] = entrypoints._already_initialized
import importlib.metadata
out["numpy_version"] = importlib.metadata.version("numpy") == np.__version__
"""


def test_cached_kernel_runs_without_registries_and_a_miss_builds_them(tmp_path):
    """A kernel compiled into a fresh cache (the registries are built, with the probed packages
    hidden) and then loaded from it in a new interpreter (the registries are not built: numba's
    cache would build them first), both against scipy's ``sosfilt``; a kernel compiled after a
    cached load (not cached itself: numba builds them on its own) still finds numba's
    implementations (``np.sum``, ``np.cumsum``)."""
    import numpy as np
    from scipy import signal

    sos = signal.butter(4, 0.1, output="sos")
    x = np.random.default_rng(3).standard_normal((500, 1))
    np.save(tmp_path / "sos.npy", sos)
    np.save(tmp_path / "x.npy", x)
    ref = signal.sosfilt(sos, x[:, 0])
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "numba")}

    def child(after=""):
        code = _KERNEL.format(after=after)
        out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                             text=True, timeout=300,
                             env=dict(os.environ, PYTHONPATH=str(ROOT), **env))
        assert out.returncode == 0, out.stderr
        np.testing.assert_allclose(np.load(tmp_path / "y.npy")[:, 0], ref, rtol=1e-12,
                                   atol=1e-15)
        return json.loads(out.stdout.strip().splitlines()[-1])

    cold = child()
    assert cold["registries"] and cold["arraymath"], cold  # a miss: numba compiled it
    assert cold["probed"] == [], cold  # the registries were built with the probes hidden
    assert cold["runtime_compiled"] and cold["entry_points"], cold  # numba's own start
    warm = child()
    assert not warm["registries"] and not warm["arraymath"], warm  # loaded, nothing built
    # nor the runtime's library compiled, nor the extensions scanned, nor their metadata read
    assert not warm["runtime_compiled"] and not warm["entry_points"], warm
    assert warm["metadata_lazy"], warm
    later = child(_COMPILE_AFTER)
    assert later["total"] == 12.0 and later["arraymath_after"], later
    assert later["runtime_compiled_after"] and later["entry_points_after"], later
    assert later["numpy_version"], later  # the lazy importlib.metadata works when used


def _undefined_symbols(elf: bytes) -> set[str]:
    """Names an ELF64 little-endian relocatable object uses but does not define (its symbol
    table's entries in no section), read with :mod:`struct` alone."""
    import struct

    assert elf[:4] == b"\x7fELF" and elf[4] == 2 and elf[5] == 1, "not ELF64 LE"
    shoff, = struct.unpack_from("<Q", elf, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", elf, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", elf, shoff + i * shentsize)
                for i in range(shnum)]
    names = set()
    for _, sh_type, _, _, off, size, link, _, _, entsize in sections:
        if sh_type != 2:  # SHT_SYMTAB
            continue
        str_off = sections[link][4]
        for k in range(off, off + size, entsize):
            st_name, _, _, st_shndx, _, _ = struct.unpack_from("<IBBHQQ", elf, k)
            if st_shndx == 0 and st_name:
                end = elf.index(b"\0", str_off + st_name)
                names.add(elf[str_off + st_name:end].decode())
    return names


def test_kernels_of_a_run_need_only_the_runtimes_c_functions():
    """A cached kernel is loaded without numba's runtime library compiled (``dsp.jit._Runtime``).
    So no kernel of a run may use a function that library defines; every name a kernel's
    object code leaves undefined must resolve from the C functions, Python and libm."""
    import llvmlite.binding as ll
    import numpy as np
    from numba.core.registry import CPUDispatcher, cpu_target
    from numba.core.runtime import nrtdynmod

    from dsp import generators
    from vmeter.frequency import transfer
    from vmeter.instrument import MeterConfig, VirtualMeter, run_meter
    from vmeter.instrument.simulation import PsdCasing
    from vmeter.model import default_design

    d = default_design()
    meter = VirtualMeter(d, MeterConfig(seed=1))
    f, p = transfer.flat_psd(0.1)
    run_meter(meter, 2.0, flow_kg_s=1e-4, casing=PsdCasing(f, p, meter.fs_hz, seed=1),
              progress=False)
    generators.NormalStream(3).take(10)
    ir_mod, _ = nrtdynmod.create_nrt_module(cpu_target.target_context)
    runtime_library = {fn.name for fn in ir_mod.functions if not fn.is_declaration}
    assert {"NRT_incref", "NRT_decref", "NRT_MemInfo_data_fast"} <= runtime_library
    import dsp._kernels
    import vmeter.instrument._meter_kernels

    checked = 0
    seen = set()
    for mod in (dsp._kernels, vmeter.instrument._meter_kernels):
        for name, obj in vars(mod).items():
            if not isinstance(obj, CPUDispatcher):
                continue
            cache = obj._cache
            for sig in obj.overloads:
                # the kernel as a warm start loads it: from its cache file
                payload = cache._cache_file.load(
                    cache._index_key(sig, cpu_target.target_context.codegen()))
                assert payload is not None, name
                kind, (elf, _bitcode) = payload[0][1:]
                assert kind == "object", (name, kind)
                undefined = _undefined_symbols(elf)
                seen |= undefined
                assert not undefined & runtime_library, (name, undefined & runtime_library)
                missing = {s for s in undefined if not ll.address_of_symbol(s)}
                assert not missing, (name, missing)
                checked += 1
    assert checked >= 5, checked
    # the reader sees what a kernel's Python wrapper calls (it unpacks its arguments)
    assert "PyArg_UnpackTuple" in seen and "NRT_adapt_ndarray_from_python" in seen, seen
    assert np.isfinite(meter.t_s)


_TYPEOF = """
import json
import numpy as np
import dsp.jit
from numba.core.typing.typeof import Purpose, typeof

numbas = dsp.jit._numba_typeof_ndarray
ctx = type("C", (), {"purpose": Purpose.argument})()
ro = np.arange(6.0)
ro.flags.writeable = False
base = np.arange(24.0).reshape(4, 6)
arrays = [np.zeros(3), np.zeros((3, 4), order="F"), base[:, ::2], base[::2], base.T,
          np.array(3.0), ro, np.zeros(5, np.int32), np.zeros(2, np.complex128),
          np.zeros(4, bool), np.zeros(3, np.uint8), np.zeros((2, 0)),
          np.zeros(2, [("a", "<f8"), ("b", "<i4")]), np.arange(3).astype(">f8"),
          np.zeros(2, object)]


def outcome(f, a):
    try:
        return repr(f(a))
    except Exception as exc:
        return type(exc).__name__


ma_before = "numpy.ma" in __import__("sys").modules
ours = [outcome(lambda a: typeof(a, Purpose.argument), a) for a in arrays]
ma_after_plain = "numpy.ma" in __import__("sys").modules
theirs = [outcome(lambda a: numbas(a, ctx), a) for a in arrays]
masked = outcome(lambda a: typeof(a, Purpose.argument), np.ma.masked_array([1.0, 2.0]))
print(json.dumps({"ours": ours, "theirs": theirs, "masked": masked, "ma_before": ma_before,
                  "ma_after_plain": ma_after_plain}))
"""


def test_typeof_of_plain_arrays_as_numbas(tmp_path):
    """In a fresh interpreter: the typeof that skips numpy.ma gives numba's own type (or the
    same error) for every kind of array, without importing numpy.ma, and a masked array is
    still refused as numba refuses it."""
    r = _python(_TYPEOF, tmp_path)
    assert r["ours"] == r["theirs"], r
    assert r["ours"][1].startswith("Array(float64, 2, 'F', False"), r  # Fortran order
    assert r["ours"][6].startswith("Array(float64, 1, 'C', True"), r  # read-only
    assert not r["ma_before"] and not r["ma_after_plain"], r
    assert r["masked"] == "NumbaTypeError", r


_NO_ARRAY_MODULE = """
import json, sys
from vmeter.cli import main
sys.argv = ["vmeter", "run", "--duration", "0.5", "--no-record", "--psd", sys.argv[1]]
rc = main()
print(json.dumps({"rc": rc, "arrayobj": "numba.np.arrayobj" in sys.modules}))
"""


def test_a_warm_run_loads_no_kernel_that_allocates(tmp_path):
    """The kernels of a plain and a shaken run make no array (nor reshape or view one), so
    loading them from the cache does not import numba's array module (~27 ms of a start)."""
    psd = tmp_path / "flat.csv"
    psd.write_text("frequency_hz,psd\n10,1e-3\n500,1e-3\n")
    for _ in range(2):  # the first run may compile; the second loads from the cache
        out = subprocess.run([sys.executable, "-c", _NO_ARRAY_MODULE, str(psd)], cwd=tmp_path,
                             capture_output=True, text=True, timeout=300,
                             env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r == {"rc": 0, "arrayobj": False}, r


def test_scan_casing_against_numpy():
    """The bit-level scan against numpy's isfinite / != 0 (signed zeros, subnormals, ±Inf,
    NaN, one column or several moving)."""
    import numpy as np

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
from numba.core.runtime import rtsys
import kmod
for _ in range(3000):  # 2.4 GB if the arrays were never freed
    a = kmod.halves(100_000)
    s = kmod.copy_sum(a)
with open("/proc/self/status") as f:
    hwm_kb = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
print(json.dumps({"equal": bool(np.array_equal(a, np.arange(100_000) * 0.5)),
                  "sum": float(s), "ref": float(np.sum(np.arange(100_000) * 0.5)),
                  "runtime_compiled": rtsys._init, "hwm_mb": hwm_kb / 1024}))
"""


def test_a_cached_kernel_that_allocates_runs_and_frees_without_the_runtime_library(tmp_path):
    """Kernels that make and return arrays, loaded from the cache with only the runtime's C
    functions registered: right values (against numpy), and their arrays are freed."""
    (tmp_path / "kmod.py").write_text(_ALLOCATING)
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{tmp_path}",
               NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    runs = []
    for _ in range(2):  # compiled into the cache, then loaded from it
        out = subprocess.run([sys.executable, "-c", _CALL_ALLOCATING], cwd=tmp_path, env=env,
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    cold, warm = runs
    assert cold["runtime_compiled"] and not warm["runtime_compiled"], runs
    for r in runs:
        assert r["equal"] and r["sum"] == r["ref"], r
        assert r["hwm_mb"] < 600, r
