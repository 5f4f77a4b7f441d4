"""The on-disk model cache: bit-identical models, and a damaged entry never crashes or misleads."""

import dataclasses

import numpy as np
import pytest

from vmeter.instrument import density
from vmeter.model import build_model, cache, default_design


def _assert_same_model(a, b):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "fe":
            for g in dataclasses.fields(x):
                u, v = getattr(x, g.name), getattr(y, g.name)
                if g.name == "mesh":
                    assert u.actuator_nodes == v.actuator_nodes and u.sensor_nodes == v.sensor_nodes
                    np.testing.assert_array_equal(u.nodes_m, v.nodes_m)
                elif isinstance(u, np.ndarray):
                    assert u.dtype == v.dtype and u.shape == v.shape
                    assert np.array_equal(u, v), g.name  # bit for bit (no NaN in a model)
                else:
                    assert u == v, g.name
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name


@pytest.fixture()
def cdir(tmp_path, monkeypatch):
    monkeypatch.setenv("VMETER_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture(scope="module")
def built():
    return build_model(default_design())


def _entry(cdir, kind="model"):
    return cdir / f"{cache.entry_key(kind, default_design())}.npz"


def test_cached_model_is_the_built_model(cdir, built):
    first = cache.cached_model(default_design())  # builds and stores
    assert _entry(cdir).is_file()
    again = cache.cached_model(default_design())  # reads the entry
    _assert_same_model(first, built)
    _assert_same_model(again, built)
    assert not [p for p in cdir.iterdir() if p.suffix != ".npz"]  # no temporary files left


def test_key_follows_the_design(cdir):
    d = default_design()
    keys = {cache.entry_key("model", x) for x in
            (d, d.with_fluid("water"), dataclasses.replace(d, name="other"))}
    assert len(keys) == 3
    assert cache.entry_key("model", d) == cache.entry_key("model", default_design())


def _truncate(p):
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _flip_middle(p):
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0x40
    p.write_bytes(bytes(b))


def _flip_every_value(p):
    # the last byte of each stored float of a value array: a change the zip layer cannot see
    with np.load(p) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["fe.M.value"] = arrays["fe.M.value"] * (1 + 1e-12)
    with open(p, "wb") as f:
        np.savez(f, **arrays)


def _garbage(p):
    p.write_bytes(b"PK\x03\x04" + b"\x00" * 100)


def _other_design(p):
    # a valid entry of another design, under this design's name
    other = default_design().with_fluid("water")
    cache.cached_model(other)
    p.write_bytes((p.parent / f"{cache.entry_key('model', other)}.npz").read_bytes())


def _empty(p):
    p.write_bytes(b"")


def _directory(p):
    p.unlink()
    p.mkdir()


@pytest.mark.parametrize("damage", [_truncate, _flip_middle, _flip_every_value, _garbage,
                                    _other_design, _empty, _directory])
def test_damaged_entry_is_rebuilt(cdir, built, damage):
    cache.cached_model(default_design())
    p = _entry(cdir)
    damage(p)
    _assert_same_model(cache.cached_model(default_design()), built)
    if p.is_file():  # rewritten valid
        assert cache.load_arrays("model", default_design()) is not None


def test_cache_off_and_unwritable(tmp_path, monkeypatch, built):
    monkeypatch.setenv("VMETER_CACHE_DIR", "off")
    assert cache.cache_dir() is None
    _assert_same_model(cache.cached_model(default_design()), built)
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("x")
    monkeypatch.setenv("VMETER_CACHE_DIR", str(blocker / "cache"))  # mkdir fails
    _assert_same_model(cache.cached_model(default_design()), built)


def test_xdg_cache_home(tmp_path, monkeypatch):
    monkeypatch.delenv("VMETER_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache.cache_dir() == tmp_path / "vmeter"


@pytest.mark.parametrize("damage", [_truncate, _flip_middle, _garbage, _empty])
def test_density_point_entry(cdir, damage):
    d = density._as_fluid(default_design(), "water")
    expect = density._point_model(d)  # computed, no cache
    density._cached_model_point.cache_clear()
    assert density._cached_model_point(d) == expect  # computed and stored
    p = cdir / f"{cache.entry_key('density_point', d)}.npz"
    assert p.is_file()
    density._cached_model_point.cache_clear()
    assert density._cached_model_point(d) == expect  # read back exactly
    damage(p)
    density._cached_model_point.cache_clear()
    assert density._cached_model_point(d) == expect
    density._cached_model_point.cache_clear()


@pytest.mark.parametrize("fact,other", [("simd", ["AVX512F"]), ("cpu", "another CPU"),
                                        ("numpy", "0.0"), ("scipy", "0.0"),
                                        ("machine", "aarch64")])
def test_keys_follow_the_platform(monkeypatch, fact, other):
    """Another kind of machine (other SIMD extensions for numpy to dispatch on, another CPU
    model for OpenBLAS, other library versions) names other entries, for models and for keyed
    entries alike: a cache shared by two kinds of machine keeps both."""
    d = default_design()
    here = (cache.entry_key("model", d), cache.keyed("x", "text"))
    facts = dict(cache.platform_facts(), **{fact: other})
    monkeypatch.setattr(cache, "platform_facts", lambda: facts)
    cache._source_fingerprint.cache_clear()
    try:
        moved = (cache.entry_key("model", d), cache.keyed("x", "text"))
    finally:
        monkeypatch.undo()
        cache._source_fingerprint.cache_clear()
    assert moved[0] != here[0] and moved[1] != here[1]
    assert (cache.entry_key("model", d), cache.keyed("x", "text")) == here


def test_platform_facts_are_the_installed_ones():
    """The facts against what the installers and the OS say (package metadata, uname)."""
    import importlib.metadata
    import os

    import vmeter

    f = cache.platform_facts()
    assert f["numpy"] == importlib.metadata.version("numpy")
    assert f["scipy"] == importlib.metadata.version("scipy")
    assert f["vmeter"] == vmeter.__version__
    assert f["machine"] == os.uname().machine
    assert isinstance(f["simd"], list) and f["simd"] == sorted(f["simd"])
    if os.path.exists("/proc/cpuinfo") and os.uname().machine == "x86_64":
        with open("/proc/cpuinfo") as fh:
            vendor = next(line.split(":", 1)[1].strip() for line in fh
                          if line.startswith("vendor_id"))
        assert vendor in f["cpu"]
