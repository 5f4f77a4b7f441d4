"""Write a long four-channel lab log in a foreign format, for `vmeter import` at scale.

    .venv/bin/python tools/make_long_log.py OUT.tdms [--duration 3600] [--fs 10000]

Channels (as a lab's acquisition system would hold them): ``meter/s1`` and ``meter/s2``, two
displacement sensors in mm (an 88 Hz drive, 70 µm, in opposition as the twist mode moves them, with
a 3 mrad phase difference, as a flow would give),
``casing/ay`` and ``casing/az``, casing acceleration in g (noise).  The format follows the
extension: ``.tdms`` (npTDMS, one segment per 10 s), ``.h5`` (h5py, chunked datasets with an
``fs`` attribute), ``.csv`` (time column, written row block by row block) or ``.wav``
(soundfile, float32).  Written block by block: memory stays small at any length.  Not shipped:
the file is made where it is needed (one hour at 10 kHz is 1.15 GB as TDMS).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

NAMES = ("meter/s1", "meter/s2", "casing/ay", "casing/az")
UNITS = ("mm", "mm", "g", "g")


def blocks(duration_s: float, fs_hz: float, block_s: float = 10.0, seed: int = 0):
    """(t_s, columns (n, 4)) blocks of the log."""
    rng = np.random.default_rng(seed)
    n_total = int(round(duration_s * fs_hz))
    step = int(round(block_s * fs_hz))
    w = 2 * np.pi * 88.0
    for a in range(0, n_total, step):
        k = np.arange(a, min(a + step, n_total))
        t = k / fs_hz
        x = np.empty((k.size, 4))
        x[:, 0] = 0.070 * np.sin(w * t + 1.5e-3) + 1e-5 * rng.standard_normal(k.size)
        # the twist (actuation) mode moves the two sensors in opposition: y_act = (s1 - s2)/2
        x[:, 1] = -0.070 * np.sin(w * t - 1.5e-3) + 1e-5 * rng.standard_normal(k.size)
        x[:, 2] = 0.002 * rng.standard_normal(k.size)
        x[:, 3] = 0.001 * rng.standard_normal(k.size)
        yield t, x


def write(out: Path, duration_s: float, fs_hz: float) -> Path:
    ext = out.suffix.lower()
    if ext == ".tdms":
        from nptdms import ChannelObject, TdmsWriter

        with TdmsWriter(out) as w:
            for _, x in blocks(duration_s, fs_hz):
                w.write_segment([ChannelObject(*name.split("/"), x[:, i], properties={
                    "wf_increment": 1.0 / fs_hz, "wf_start_offset": 0.0,
                    "unit_string": UNITS[i]}) for i, name in enumerate(NAMES)])
    elif ext in (".h5", ".hdf5"):
        import h5py

        n = int(round(duration_s * fs_hz))
        with h5py.File(out, "w") as f:
            f.attrs["fs"] = fs_hz
            ds = [f.create_dataset(name, shape=(n,), dtype="f8", chunks=(65536,))
                  for name in NAMES]
            for d, u in zip(ds, UNITS):
                d.attrs["unit"] = u
            a = 0
            for _, x in blocks(duration_s, fs_hz):
                for i, d in enumerate(ds):
                    d[a:a + len(x)] = x[:, i]
                a += len(x)
    elif ext == ".csv":
        # pyarrow's CSV writer: shortest round-trip decimals (the numbers np.savetxt's "%.17g"
        # gives, in a third of its time; an hour at 10 kHz is 3.4 GB)
        import pyarrow as pa
        import pyarrow.csv as pacsv

        header = ["time_s"] + [f"{n.split('/')[1]} [{u}]" for n, u in zip(NAMES, UNITS)]
        opts = pacsv.WriteOptions(include_header=False, quoting_style="none")
        with open(out, "wb") as f:
            f.write((",".join(header) + "\n").encode())
            for t, x in blocks(duration_s, fs_hz):
                cols = [pa.array(t)] + [pa.array(x[:, i]) for i in range(x.shape[1])]
                pacsv.write_csv(pa.Table.from_arrays(cols, names=header), f, opts)
    elif ext == ".wav":
        import soundfile as sf

        with sf.SoundFile(out, "w", samplerate=int(fs_hz), channels=4, subtype="FLOAT") as f:
            for _, x in blocks(duration_s, fs_hz):
                f.write(x)
    else:
        raise SystemExit(f"{out}: extension must be .tdms, .h5, .csv or .wav")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("--duration", type=float, default=3600.0, help="seconds (default 3600)")
    p.add_argument("--fs", type=float, default=10000.0, help="Hz (default 10000)")
    p.add_argument("--force", action="store_true")
    a = p.parse_args(argv)
    if a.out.exists() and not a.force:
        print(f"{a.out} exists (use --force)", file=sys.stderr)
        return 2
    write(a.out, a.duration, a.fs)
    print(f"{a.out}: {a.duration:g} s at {a.fs:g} Hz, 4 channels, "
          f"{a.out.stat().st_size / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
