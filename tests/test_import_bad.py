"""vmeter import on bad input: one line on stderr, exit code 2, no output file left behind, an
existing output untouched.  Files are written by each format's own library, then damaged."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from vmeter.cli import main as cli_main

FS = 1000.0
N = 3000


def _signal(k=0):
    t = np.arange(N) / FS
    return np.sin(2 * np.pi * (7 + k) * t) * 0.01


def _refused(capsys, tmp_path, src, *args, match=None, out_name="out.mcap"):
    """Run the import; it must fail cleanly.  Returns the one error line."""
    before = set(os.listdir(tmp_path))
    out = tmp_path / out_name
    rc = cli_main(["import", str(src), "--record", str(out), *args])
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.startswith("vmeter import: error")]
    assert rc == 2, cap.err
    assert len(lines) == 1 and "Traceback" not in cap.err, cap.err
    assert set(os.listdir(tmp_path)) == before, "an output or temporary file was left behind"
    if match is not None:
        assert match in lines[0], lines[0]
    return lines[0]


# --- writers ------------------------------------------------------------------------------------

def csv_file(path, rows=None, header="time_s,ax,ay", sep=","):
    t = np.arange(N) / FS
    rows = rows if rows is not None else np.column_stack([t, _signal(0), _signal(1)])
    with open(path, "w") as f:
        f.write(header + "\n")
        for r in rows:
            f.write(sep.join(repr(float(v)) for v in r) + "\n")
    return path


def wav_file(path):
    sf = pytest.importorskip("soundfile")
    sf.write(path, np.column_stack([_signal(0), _signal(1)]), int(FS), subtype="PCM_24")
    return path


def tdms_file(path, props=True):
    nptdms = pytest.importorskip("nptdms")
    p = {"wf_increment": 1 / FS, "unit_string": "m/s^2"} if props else {}
    with nptdms.TdmsWriter(path) as w:
        for a in range(0, N, 1000):
            w.write_segment([nptdms.ChannelObject("g", "ay", _signal(1)[a:a + 1000],
                                                  properties=p)])
    return path


def uff_file(path, binary=1):
    pyuff = pytest.importorskip("pyuff")
    sets = [pyuff.prepare_58(binary=binary, func_type=1, id1=name, rsp_node=1, rsp_dir=k + 1,
                             ref_node=0, ref_dir=0, data=_signal(k), x=np.arange(N) / FS,
                             abscissa_spacing=1, abscissa_min=0.0, abscissa_inc=1 / FS,
                             ordinate_axis_units_lab="m/s^2", abscissa_spec_data_type=17,
                             ordinate_spec_data_type=12, orddenom_spec_data_type=0,
                             z_axis_spec_data_type=0)
            for k, name in enumerate(("ax", "ay"))]
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    return path


def hdf5_file(path, fs=True, data=None):
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as f:
        ds = f.create_dataset("acc/ay", data=_signal(1) if data is None else data)
        if fs:
            ds.attrs["fs"] = FS
    return path


def mcap_file(path):
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("a", "jsonschema", b"{}")
        cid = w.register_channel("/acc", "json", sid)
        for k, v in enumerate(_signal(1)):
            w.add_message(cid, 10**9 + k * 10**6, json.dumps({"y": float(v)}).encode(),
                          10**9 + k * 10**6)
        w.finish()
    return path


WRITERS = {"csv": (csv_file, ".csv", "ay=ay"), "wav": (wav_file, ".wav", "ay=2"),
           "tdms": (tdms_file, ".tdms", "ay=g/ay"), "uff": (uff_file, ".uff", "ay=ay"),
           "hdf5": (hdf5_file, ".h5", "ay=/acc/ay"), "mcap": (mcap_file, ".mcap", "ay=/acc:y")}


@pytest.mark.parametrize("fmt", list(WRITERS))
def test_each_format_imports_when_intact(fmt, tmp_path):
    """The undamaged files used below import (so the refusals are about the damage)."""
    write, ext, m = WRITERS[fmt]
    src = write(tmp_path / f"src{ext}")
    assert cli_main(["import", str(src), "--record", str(tmp_path / "ok.mcap"), "--map", m]) == 0


@pytest.mark.parametrize("fmt", list(WRITERS))
def test_unknown_channel_lists_the_channels(fmt, tmp_path, capsys):
    write, ext, m = WRITERS[fmt]
    src = write(tmp_path / f"src{ext}")
    line = _refused(capsys, tmp_path, src, "--map", "ay=nosuch")
    real = m.split("=", 1)[1].lstrip("/")
    assert "'nosuch'" in line and real in line, line


@pytest.mark.parametrize("fmt", list(WRITERS))
@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_truncated_or_garbage_file(fmt, damage, tmp_path, capsys):
    write, ext, m = WRITERS[fmt]
    good = write(tmp_path / f"good{ext}")
    data = good.read_bytes()
    src = tmp_path / f"bad{ext}"
    if damage == "truncated":
        src.write_bytes(data[: int(len(data) * 0.6)])
    else:
        src.write_bytes(np.random.default_rng(1).bytes(4096))
    good.unlink()
    _refused(capsys, tmp_path, src, "--map", m)


def test_time_column_backwards(tmp_path, capsys):
    t = np.arange(N) / FS
    t[1500] = t[1400]
    src = csv_file(tmp_path / "b.csv", np.column_stack([t, _signal(0), _signal(1)]))
    _refused(capsys, tmp_path, src, match="backwards or repeats at t = 1.4 s")


def test_gap_in_time_column(tmp_path, capsys):
    t = np.arange(N) / FS
    t[2000:] += 0.25
    src = csv_file(tmp_path / "g.csv", np.column_stack([t, _signal(0), _signal(1)]))
    _refused(capsys, tmp_path, src, match="gap of 0.251 s at t = 1.999 s")


def test_nan_is_refused_with_its_time(tmp_path, capsys):
    t = np.arange(N) / FS
    a = _signal(1)
    a[2345] = np.nan
    src = csv_file(tmp_path / "n.csv", np.column_stack([t, _signal(0), a]))
    _refused(capsys, tmp_path, src, match="nan at t = 2.345 s")
    a = _signal(1)
    a[100] = np.inf
    src2 = hdf5_file(tmp_path / "n.h5", data=a)
    (tmp_path / "n.csv").unlink()
    _refused(capsys, tmp_path, src2, "--map", "ay=acc/ay", match="inf at t = 0.1 s")


@pytest.mark.parametrize("fmt", ["csv", "hdf5", "tdms"])
def test_missing_rate(fmt, tmp_path, capsys):
    if fmt == "csv":
        src = csv_file(tmp_path / "r.csv", np.column_stack([_signal(0), _signal(1)]),
                       header="ax,ay")
        args = []
    elif fmt == "hdf5":
        src, args = hdf5_file(tmp_path / "r.h5", fs=False), ["--map", "ay=/acc/ay"]
    else:
        src, args = tdms_file(tmp_path / "r.tdms", props=False), ["--map", "ay=g/ay"]
    _refused(capsys, tmp_path, src, *args, match="--fs")
    # and with --fs it imports
    assert cli_main(["import", str(src), "--record", str(tmp_path / "ok.mcap"), *args,
                     "--fs", "1000"]) == 0


def test_unknown_unit(tmp_path, capsys):
    src = csv_file(tmp_path / "u.csv")
    _refused(capsys, tmp_path, src, "--unit", "ay=furlong", match="unknown unit")
    _refused(capsys, tmp_path, src, "--unit", "ay=mm", match="unknown unit")  # not an accel
    # a unit in the file that is not one of ours needs --unit or --scale
    src2 = csv_file(tmp_path / "v.csv", header="time_s,ax [V],ay [V]")
    src.unlink()
    _refused(capsys, tmp_path, src2, match="'V'")
    assert cli_main(["import", str(src2), "--record", str(tmp_path / "ok.mcap"),
                     "--scale", "ax=0.5", "--scale", "ay=0.5"]) == 0


def test_existing_output_is_kept(tmp_path, capsys):
    src = csv_file(tmp_path / "e.csv")
    out = tmp_path / "out.mcap"
    out.write_bytes(b"precious")
    _refused(capsys, tmp_path, src, match="exists")
    assert out.read_bytes() == b"precious"
    # --force with a failing import keeps the old file too
    _refused(capsys, tmp_path, src, "--force", "--unit", "ay=furlong")
    assert out.read_bytes() == b"precious"
    assert cli_main(["import", str(src), "--record", str(out), "--force"]) == 0
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"


@pytest.mark.parametrize("args,match", [
    (["--map", "speed=ay"], "unknown name 'speed'"),
    (["--map", "s1=ax"], "s1 and s2 go together"),
    (["--scale", "ay=abc"], "not a number"),
    (["--fs", "-5"], "--fs"),
    (["--format", "csv", "--time", "nosuch"], "--time nosuch"),
])
def test_bad_options(args, match, tmp_path, capsys):
    src = csv_file(tmp_path / "o.csv")
    _refused(capsys, tmp_path, src, *args, match=match)


def test_missing_and_empty_source(tmp_path, capsys):
    _refused(capsys, tmp_path, tmp_path / "none.csv", match="no such file")
    (tmp_path / "empty.csv").write_bytes(b"")
    _refused(capsys, tmp_path, tmp_path / "empty.csv", match="empty file")


@pytest.mark.parametrize("fmt", list(WRITERS))
def test_mutated_files_never_crash(fmt, tmp_path, capsys):
    """Seeded truncations, byte flips and cut-out slices of a real file of each format: every
    import either succeeds or fails with one line and exit 2, with no file left behind and no
    warning escaping."""
    import warnings

    write, ext, m = WRITERS[fmt]
    good = write(tmp_path / f"good{ext}").read_bytes()
    (tmp_path / f"good{ext}").unlink()
    rng = np.random.default_rng(12)
    src, out = tmp_path / f"m{ext}", tmp_path / "o.mcap"
    codes = []
    for i in range(30):
        b = bytearray(good)
        if i % 3 == 0:
            b = b[: int(rng.integers(1, len(b)))]
        elif i % 3 == 1:
            for j in rng.integers(0, len(b), int(rng.integers(1, 20))):
                b[j] = int(rng.integers(0, 256))
        else:
            a = int(rng.integers(0, len(b)))
            b = b[:a] + b[a + int(rng.integers(1, 200)):]
        src.write_bytes(bytes(b))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            rc = cli_main(["import", str(src), "--record", str(out), "--map", m])
        err = capsys.readouterr().err
        codes.append(rc)
        assert rc in (0, 2) and "Traceback" not in err
        if rc == 2:
            assert not out.exists() and len([ln for ln in err.splitlines()
                                             if "error" in ln]) == 1, err
        else:
            out.unlink()
        assert sorted(os.listdir(tmp_path)) == [src.name]
    assert 2 in codes  # the damage is seen
