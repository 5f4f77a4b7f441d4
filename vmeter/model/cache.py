"""On-disk cache of built models, so that a warm ``vmeter run`` does not redo the FE assembly
and the eigen-solution (a meter builds three models: its own and the air and water models of
its density calibration).

A cache entry is an uncompressed ``.npz`` file (no pickles) named by the SHA-256 of everything
it depends on (:func:`platform_facts`: the vmeter, numpy and scipy versions, the machine's
architecture, the SIMD extensions numpy found and the CPU's vendor and model; then the source of
the model layer and of the calibration code, and the design: its TOML and its ``repr``, exact
floats).  That key is enough because a model's arrays are what numpy and scipy compute, with the
OpenBLAS each one's wheel bundles (pinned by their versions), on this kind of CPU: numpy picks
its loops by the SIMD extensions it found, OpenBLAS picks its kernels by the CPU's vendor,
family and model, so two machines with the same key run the same code on the same inputs.
Inside, a SHA-256 over every array's name, dtype, shape and bytes is stored beside the arrays
and checked on every read.  A file that is missing, truncated, altered or not ours is ignored
(the model is built and the entry rewritten); entries are written to a temporary file in the
same directory and renamed into place, so a reader never sees a half-written one.  Every
failure of the cache only costs the build.

The directory is ``$VMETER_CACHE_DIR``, else ``$XDG_CACHE_HOME/vmeter``, else
``~/.cache/vmeter``; ``VMETER_CACHE_DIR=off`` (or empty) turns the cache off.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import platform
import tempfile
from pathlib import Path

import numpy as np

from vmeter.model.design import Design

_FORMAT = "vmeter-model-cache-1"
#: The sources an entry depends on (relative to the vmeter package): the model layer, and the
#: frequency-domain and calibration code behind the cached density-calibration points.
_SOURCES = ("model/design.py", "model/fe.py", "model/modal.py", "model/mount.py", "model/cache.py",
            "model/geometry.py", "frequency/transfer.py", "instrument/density.py")


def cache_dir() -> Path | None:
    """The cache directory, or None when the cache is off."""
    env = os.environ.get("VMETER_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in ("", "0", "off", "no", "false") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "vmeter"


def _fingerprint(label: str, paths):
    """SHA-256 (open, to be updated further) over the cache format, ``label``, the
    :func:`platform_facts` (a cache shared by two kinds of machine keeps an entry for each) and
    the contents of ``paths``."""
    h = hashlib.sha256(f"{_FORMAT}\0{label}\0".encode())
    h.update(repr(sorted(platform_facts().items())).encode())
    for path in paths:
        try:
            h.update(Path(path).read_bytes())
        except OSError:
            h.update(b"?")
        h.update(b"\0")
    return h


@functools.lru_cache(maxsize=1)
def _source_fingerprint() -> str:
    package = Path(__file__).resolve().parents[1]
    return _fingerprint("", [package / name for name in _SOURCES]).hexdigest()


def entry_key(kind: str, design: Design) -> str:
    """Hex SHA-256 naming the entry of ``kind`` for ``design``."""
    h = hashlib.sha256(f"{kind}\0{_source_fingerprint()}\0".encode())
    h.update(design.to_toml().encode())
    h.update(b"\0")
    h.update(repr(design).encode())
    return h.hexdigest()


def _digest(key: str, arrays: dict) -> str:
    h = hashlib.sha256(key.encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"\0{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def platform_facts() -> dict:
    """What a built model's bits depend on besides its design and vmeter's sources.

    Returns
    -------
    dict
        ``vmeter``, ``numpy``, ``scipy``: the versions; ``machine``: :func:`platform.machine`;
        ``simd``: the SIMD extensions numpy found on this CPU and dispatches on
        (:func:`numpy.show_config`, sorted); ``cpu``: the CPU's vendor, family and model as the
        operating system reports them (``/proc/cpuinfo``; else :func:`platform.processor`).
    """
    import scipy

    from vmeter import __version__

    try:
        simd = sorted(np.show_config(mode="dicts")["SIMD Extensions"]["found"])
    except Exception:  # noqa: BLE001  (a numpy built without the section: no SIMD dispatch)
        simd = []
    return {"vmeter": __version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "machine": platform.machine(), "simd": simd, "cpu": _cpu_model()}


def _cpu_model() -> str:
    """The first CPU's vendor, family and model (``/proc/cpuinfo``), else
    :func:`platform.processor`."""
    wanted = ("vendor_id", "cpu family", "model", "cpu implementer", "cpu part", "CPU part")
    found = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, sep, value = line.partition(":")
                key = key.strip()
                if not line.strip() and found:
                    break  # the first processor's block is enough
                if sep and key in wanted and key not in found:
                    found[key] = value.strip()
    except OSError:
        pass
    return repr(sorted(found.items())) if found else platform.processor()


def keyed(kind: str, text: str, sources: tuple[Path, ...] = ()) -> str:
    """Hex SHA-256 naming an entry of ``kind`` that is not a design's: ``text`` says everything
    it depends on besides the :func:`platform_facts` and the contents of ``sources``."""
    h = _fingerprint(kind, sources)
    h.update(text.encode())
    return h.hexdigest()


def load_arrays(kind: str, design: Design) -> dict | None:
    """The arrays of the design's valid entry of ``kind``, or None (missing, damaged, not
    ours, cache off)."""
    return load_entry(entry_key(kind, design))


def load_entry(key: str) -> dict | None:
    """The arrays of the valid entry named ``key`` (:func:`entry_key`, :func:`keyed`), or None."""
    d = cache_dir()
    if d is None:
        return None
    try:
        with np.load(d / f"{key}.npz", allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        stored = arrays.pop("__sha256__")
        if stored.dtype.kind != "U" or stored.shape != () or str(stored) != _digest(key, arrays):
            return None
    except Exception:  # noqa: BLE001  (any damage: the cache only costs the build)
        return None
    return arrays


def store_arrays(kind: str, design: Design, arrays: dict) -> None:
    """Write the design's entry of ``kind`` (see :func:`store_entry`)."""
    store_entry(entry_key(kind, design), arrays)


def store_entry(key: str, arrays: dict) -> None:
    """Write the entry named ``key`` atomically (temporary file + rename); failures are
    ignored."""
    d = cache_dir()
    if d is None:
        return
    tmp = None
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, prefix=f".{key[:16]}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            np.savez(f, __sha256__=np.array(_digest(key, arrays)), **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, d / f"{key}.npz")
        tmp = None
    except Exception:  # noqa: BLE001  (a read-only or full disk: run without the cache)
        pass
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


# ------------------------------------------------------------------------------ models

_MESH = ("nodes_m", "actuator_nodes", "sensor_nodes", "tube_starts", "n_manifold_nodes")
_FE = ("mesh", "free", "M", "K", "G_per_flow", "N_per_flow2", "R", "b_act", "c_s1", "c_s2",
       "fluid_mass_per_m")
_RED = ("design", "fe", "V", "omega_rad_s", "zeta", "G_red", "N_red", "B_act", "B_a0", "C_s",
        "modes", "act_mode")
_MODE = ("index", "frequency_hz", "plane", "symmetry", "role", "tubes")


def _layout_known() -> bool:
    """The dataclasses have exactly the fields this module stores (else: no caching)."""
    from vmeter.model.fe import FEModel, Mesh
    from vmeter.model.modal import ModeInfo, ReducedModel

    names = lambda c: tuple(f.name for f in dataclasses.fields(c))  # noqa: E731
    return (names(Mesh), names(FEModel), names(ReducedModel), names(ModeInfo)) == (
        _MESH, _FE, _RED, _MODE)


#: The FE matrices are < 1 % non-zero (banded beam elements): stored as (flat index, value), so
#: an entry is ~1 MB instead of 23 MB and reads in a few ms.
_SPARSE = ("M", "K", "G_per_flow", "N_per_flow2")


def _model_arrays(m) -> dict:
    fe, mesh = m.fe, m.fe.mesh
    out = {"mesh." + k: np.asarray(getattr(mesh, k)) for k in _MESH}
    out.update({"fe." + k: np.asarray(getattr(fe, k)) for k in _FE
                if k not in ("mesh",) + _SPARSE})
    for k in _SPARSE:
        a = np.asarray(getattr(fe, k))
        idx = np.flatnonzero(a)
        out[f"fe.{k}.shape"] = np.array(a.shape, dtype=np.int64)
        out[f"fe.{k}.index"] = idx.astype(np.int64)
        out[f"fe.{k}.value"] = a.ravel()[idx]
    out.update({k: np.asarray(getattr(m, k)) for k in _RED if k not in ("design", "fe", "modes")})
    for k in _MODE:
        out["modes." + k] = np.array([getattr(mi, k) for mi in m.modes])
    return out


def _model_from(design: Design, a: dict):
    from vmeter.model.fe import FEModel, Mesh
    from vmeter.model.modal import ModeInfo, ReducedModel

    def ints(x, *n):
        x = np.asarray(x)
        if x.dtype.kind not in "iu" or x.ndim != 1 or x.shape[0] not in n:
            raise ValueError("bad index field")
        return tuple(int(v) for v in x)

    def dense(k):
        shape, idx, val = (a[f"fe.{k}.{p}"] for p in ("shape", "index", "value"))
        if shape.shape != (2,) or idx.dtype != np.int64 or val.dtype != np.float64 \
                or idx.shape != val.shape or idx.ndim != 1:
            raise ValueError("bad sparse field")
        out = np.zeros((int(shape[0]), int(shape[1])))
        if idx.size and not (idx.min() >= 0 and idx.max() < out.size):
            raise ValueError("index out of range")
        out.ravel()[idx] = val
        return out

    starts = ints(a["mesh.tube_starts"], 1, 2)
    n_pts = 2 * len(starts)
    mesh = Mesh(nodes_m=a["mesh.nodes_m"], actuator_nodes=ints(a["mesh.actuator_nodes"], n_pts),
                sensor_nodes=ints(a["mesh.sensor_nodes"], n_pts), tube_starts=starts,
                n_manifold_nodes=ints(a["mesh.n_manifold_nodes"].reshape(1), 1)[0])
    fe = FEModel(mesh=mesh, **{k: a["fe." + k] for k in _FE
                               if k not in ("mesh", "fluid_mass_per_m") + _SPARSE},
                 **{k: dense(k) for k in _SPARSE}, fluid_mass_per_m=float(a["fe.fluid_mass_per_m"]))
    n = int(a["omega_rad_s"].shape[0])
    nf = int(fe.free.shape[0])
    shapes = {"V": (nf, n), "zeta": (n,), "G_red": (n, n), "N_red": (n, n), "B_act": (n,),
              "B_a0": (n, 6), "C_s": (2, n)}
    if (any(a[k].shape != s for k, s in shapes.items())
            or any(getattr(fe, k).shape != (nf, nf) for k in ("M", "K", "G_per_flow", "N_per_flow2"))
            or not 0 <= int(a["act_mode"]) < n):
        raise ValueError("inconsistent shapes")
    cols = [a["modes." + k] for k in _MODE]
    if any(c.shape != (n,) for c in cols):
        raise ValueError("bad mode table")
    modes = tuple(ModeInfo(int(i), float(f), str(p), str(s), str(r), str(t))
                  for i, f, p, s, r, t in zip(*cols))
    return ReducedModel(design=design, fe=fe, modes=modes, act_mode=int(a["act_mode"]),
                        **{k: a[k] for k in _RED if k not in ("design", "fe", "modes", "act_mode")})


def cached_model(design: Design):
    """``build_model(design)``, from the on-disk cache when a valid entry exists (bit-identical
    to a fresh build: the arrays are stored exactly)."""
    from vmeter.model.modal import build_model

    if cache_dir() is None or not _layout_known():
        return build_model(design)
    a = load_arrays("model", design)
    if a is not None:
        try:
            return _model_from(design, a)
        except Exception:  # noqa: BLE001  (an entry of another layout: rebuild it)
            pass
    m = build_model(design)
    store_arrays("model", design, _model_arrays(m))
    return m
