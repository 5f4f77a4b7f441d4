"""numba for vmeter's kernels (their one import of it), without what a warm start does not need.

Costs of a warm ``vmeter run`` on a 2-core machine that are numba's, not the kernels':

- When numba is imported, and when it first builds its registries of implementations, it
  imports three optional packages only to learn whether a feature is available: PyYAML (for a
  ``.numba_config.yaml`` in the working folder), cffi (to type cffi functions; cffi then builds
  a C parser) and scipy.linalg (whose ``cython_blas`` tells :mod:`numba.np.arraymath` that
  ``np.dot`` and ``np.linalg`` can be compiled).  No vmeter kernel uses any of them; they cost
  ~0.25 s (1.30 → 1.03 s, medians of 12 interleaved; docs/notes.md, "Performance, round 6").
  They are hidden from the import system (``sys.modules[name] = None`` makes ``import name``
  raise ImportError) while numba imports and while it builds its registries, then importable
  again.  Only numba's own record that they were missing stays.
- numba's cache builds the registries (~40 modules of implementations) before it looks a
  kernel up, though a kernel loaded from the cache needs only numba's runtime.  A kernel made
  by :func:`njit` here looks itself up first and builds them only on a miss (0.85 → 0.70 s,
  medians of 12 interleaved; "Performance, round 7").  And numba's ``typeof`` of an array
  imports numpy.ma to rule out a masked array; a plain ndarray is typed here without it.
- Before that lookup numba compiles its runtime's own LLVM functions (``rtsys.initialize``,
  ~30 ms) and scans the installed packages for extensions (``entrypoints.init_all``), whose
  ``importlib.metadata`` it imports with numba.  A cached kernel needs neither: only the
  runtime's C functions are registered (:class:`_Runtime`), the scan waits for the first
  miss, and ``importlib.metadata`` is imported lazily (0.73 → 0.62 s, medians of 14
  interleaved; "Performance, round 8").

What that means:

- a kernel here cannot call ``np.dot``, ``@`` or ``np.linalg`` (numba would say BLAS needs
  scipy); ``tests/test_jit.py`` keeps the kernels free of them;
- a package already imported is not hidden (numba then sees it as usual), nor is PyYAML when a
  ``.numba_config.yaml`` is in the working folder, nor anything when numba was imported before
  vmeter;
- numba's extensions (``numba_extensions`` entry points) are loaded when the first kernel is
  compiled, by vmeter or anyone, not when numba is imported.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys

#: The optional packages numba probes for at start-up and vmeter's kernels never use.
PROBED = ("yaml", "cffi", "scipy.linalg")
#: What numba imports when it is imported only to check its version (scipy >= 1.0, which
#: vmeter requires anyway): hidden then, as the probes are (~12 ms of a warm start that
#: needs no scipy).
VERSION_CHECKED = ("scipy",)


@contextlib.contextmanager
def _hidden(names):
    """A context in which ``import name`` raises ImportError for each of ``names`` not loaded
    already (``sys.modules[name] = None``); afterwards they import as before."""
    hide = [m for m in names if m not in sys.modules]
    for m in hide:
        sys.modules[m] = None
    try:
        yield
    finally:
        for m in hide:
            if m in sys.modules and sys.modules[m] is None:
                del sys.modules[m]


def _probed() -> list[str]:
    if os.path.exists(".numba_config.yaml"):  # numba reads it from the working folder
        return [m for m in PROBED if m != "yaml"]
    return list(PROBED)


#: Modules numba imports at start-up only to use later, if at all: made lazy (executed on first
#: use) while numba imports.  importlib.metadata (with email, socket, ...: ~15-20 ms of a warm
#: start here) serves only numba's scan for extensions, which a cached kernel skips
#: (:func:`_entry_points_later`).
LAZY = ("importlib.metadata",)


def _lazy(names) -> None:
    """Put each of ``names`` not loaded already in ``sys.modules`` as a module that runs its
    code when an attribute is first used (:class:`importlib.util.LazyLoader`)."""
    import importlib.util

    for name in names:
        if name in sys.modules:
            continue
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            continue
        spec.loader = importlib.util.LazyLoader(spec.loader)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        parent, _, child = name.rpartition(".")
        if parent:  # as the import system binds a submodule to its package
            setattr(sys.modules[parent], child, module)


def _import_numba():
    if "numba" in sys.modules:  # loaded before vmeter: leave it as it is
        import numba

        return numba, False
    _lazy(LAZY)
    with _hidden(_probed() + list(VERSION_CHECKED)):
        import numba
    return numba, True


numba, _ours = _import_numba()


def _typeof_plain_ndarray():
    """numba's ``typeof`` of an ndarray, without importing numpy.ma for a plain ndarray.

    numba's own asks ``isinstance(val, np.ma.MaskedArray)`` first, and numpy imports
    ``numpy.ma`` on that first access (~20 ms of a warm start here).  An array of exact type
    ``np.ndarray`` is no MaskedArray: it is typed here as numba types it; anything else goes to
    numba's function.  ``tests/test_jit.py`` compares the two on many arrays.
    """
    import numpy as np
    from numba.core import errors, types
    from numba.core.typing.typeof import typeof_impl
    from numba.np import numpy_support

    numbas = typeof_impl.dispatch(np.ndarray)

    def typeof_ndarray(val, c):
        if type(val) is not np.ndarray:
            return numbas(val, c)
        try:
            dtype = numpy_support.from_dtype(val.dtype)
        except errors.NumbaNotImplementedError:
            raise errors.NumbaValueError(f"Unsupported array dtype: {val.dtype}") from None
        layout = numpy_support.map_layout(val)
        return types.Array(dtype, val.ndim, layout, readonly=not val.flags.writeable)

    typeof_impl.register(np.ndarray)(typeof_ndarray)
    return numbas


#: numba's own ``typeof`` of an ndarray (replaced by :func:`_typeof_plain_ndarray`'s).
_numba_typeof_ndarray = _typeof_plain_ndarray() if _ours else None


class _Registries:
    """numba's registries, built once, the first time a kernel is compiled.

    numba's cache builds them (``target_context.refresh()``: ~40 modules of implementations,
    0.15-0.3 s here) before it looks a kernel up, though a cached kernel needs only the runtime
    (NRT) to run.  :func:`_load_cached` looks up first; on the first miss the registries are
    built here, with the probed packages hidden, then numba compiles as usual.
    """

    built = False

    @classmethod
    def build(cls, target_context) -> None:
        if not cls.built:
            from numba.core import entrypoints

            with _hidden(_probed() if _ours else []):
                target_context.refresh()  # initialises the runtime (rtsys) as numba does
            cls.built = True
            entrypoints.init_all()  # deferred by _entry_points_later until now


class _Runtime:
    """What a kernel loaded from the cache calls into: the C functions of numba's runtime (NRT).

    ``rtsys.initialize`` registers them with LLVM (cheap) and then compiles the runtime's
    LLVM functions (reference counts with atomic operations, the data pointer of a MemInfo):
    ~30 ms of every warm start here.  A cached kernel does not use that compiled library:
    numba links those functions into every kernel it compiles (``CPUContext.post_lowering``:
    they are defined in the kernel's own object code), so a cached kernel needs only the
    C functions.  Only those are registered here; numba's own ``rtsys.initialize`` runs as
    before once anything is compiled (``_Registries.build``).
    """

    registered = False

    @classmethod
    def register(cls) -> None:
        if cls.registered:
            return
        from llvmlite import binding as ll
        from numba.core import config
        from numba.core.runtime import _nrt_python as nrt_c

        if config.NRT_STATS:
            nrt_c.memsys_enable_stats()
        for py_name, address in nrt_c.c_helpers.items():  # as rtsys.initialize names them
            ll.add_symbol(py_name if py_name.startswith("_") else "NRT_" + py_name, address)
        cls.registered = True


def _load_cached(cache, sig, target_context):
    """``Cache.load_overload`` that builds the registries only when the kernel is not cached."""
    from numba.core.caching import Cache

    if not _Registries.built:
        try:
            _Runtime.register()  # what a cached kernel's code calls into
            data = cache._load_overload(sig, target_context)
        except Exception:  # noqa: BLE001 - any doubt: numba's own path below
            data = None
        if data is not None:
            return data
        _Registries.build(target_context)
    return Cache.load_overload(cache, sig, target_context)


def _entry_points_later(dispatcher):
    """The dispatcher's hook before every compile (``entrypoints.init_all``: numba scans the
    installed packages' metadata for ``numba_extensions``, ~6-9 ms here) deferred to the first
    kernel that is not in the cache: no vmeter kernel takes an extension's type, and a
    cached one compiles nothing."""
    from numba.core import entrypoints

    def hook():
        if _Registries.built:
            entrypoints.init_all()

    dispatcher._compilation_chain_init_hook = hook


def _lazy_registries(dispatcher):
    from numba.core.caching import Cache

    cache = getattr(dispatcher, "_cache", None)
    if isinstance(cache, Cache):
        cache.load_overload = functools.partial(_load_cached, cache)
        _entry_points_later(dispatcher)
    return dispatcher


def njit(*args, **kwargs):
    """``numba.njit``; a kernel with ``cache=True`` loaded from the cache skips numba's
    registries (see :class:`_Registries`)."""
    if len(args) == 1 and callable(args[0]) and not kwargs:
        return _lazy_registries(numba.njit(args[0]))
    decorate = numba.njit(*args, **kwargs)

    def wrap(fn):
        return _lazy_registries(decorate(fn))

    return wrap


__all__ = ["njit", "PROBED", "LAZY", "VERSION_CHECKED"]
