"""WAV files (multichannel), read with soundfile (libsndfile).

Channels are numbered ``1`` ... ``N``.  Integer PCM is read as float64 scaled to full scale 1
(soundfile's convention: a 24-bit sample ``k`` is ``k / 2**23``), so a physical unit needs
``--scale`` (the full-scale value).  Float and double WAV files hold their values as written.
A WAV file whose RIFF or data chunk runs past the end of the file is refused as truncated
(libsndfile would silently read the part that is there).
"""

from __future__ import annotations

import struct

import numpy as np

from vmeter.io.foreign import ChannelInfo, Source, require


def open(path, *, time_column=None):  # noqa: A001
    """Open a WAV file (``time_column`` is not used: the header gives the rate)."""
    return WavSource(path)


def _check_riff(path, size: int) -> str | None:
    """What is truncated about a RIFF/WAVE file, or None (other containers are not checked)."""
    with path.open("rb") as f:
        head = f.read(12)
        if len(head) < 12 or head[:4] != b"RIFF" or head[8:12] != b"WAVE":
            return None
        riff = struct.unpack("<I", head[4:8])[0]
        if riff + 8 > size:
            return f"RIFF header says {riff + 8} bytes, the file has {size}"
        pos = 12
        while pos + 8 <= size:
            f.seek(pos)
            cid, n = struct.unpack("<4sI", f.read(8))
            if cid == b"data":
                if pos + 8 + n > size:
                    return f"data chunk says {n} bytes, {size - pos - 8} are there"
                return None
            pos += 8 + n + (n & 1)
        return "no data chunk"


class WavSource(Source):
    """WAV file (soundfile): channels ``1`` … ``n``, full scale 1."""

    format = "wav"

    def __init__(self, path, **_):
        super().__init__(path)
        sf = require("soundfile", "WAV files")
        with self.path.open("rb") as f:
            magic = f.read(4)
        if magic not in (b"RIFF", b"RIFX", b"RF64", b"BW64"):
            # checked here: libsndfile would try every codec on it and print to the terminal
            raise self.error("not a WAV file (no RIFF header)")
        problem = _check_riff(self.path, self.path.stat().st_size)
        if problem:
            raise self.error(f"truncated or damaged WAV file ({problem})")
        try:
            self._f = sf.SoundFile(str(self.path))
        except Exception as exc:  # noqa: BLE001 - libsndfile errors of many kinds
            raise self.error(f"not a readable WAV file ({_first_line(exc)})") from None
        self.fs_hz = float(self._f.samplerate)
        self.n = int(self._f.frames)
        self.subtype = self._f.subtype
        if not self.fs_hz > 0:
            raise self.error(f"sample rate {self.fs_hz} Hz")

    def close(self):
        """Close the sound file."""
        f = getattr(self, "_f", None)
        if f is not None:
            f.close()

    def channels(self):
        """The channels ``1`` … ``n`` with the header's rate and sample format."""
        note = (f"{self.subtype}: full scale 1, use `scales`" if self.subtype.startswith("PCM")
                else self.subtype)
        return [ChannelInfo(str(i + 1), self.n, self.fs_hz, "", note)
                for i in range(self._f.channels)]

    def blocks(self, names, block_samples):
        """Stream the channels ``names`` in blocks of frames (see :meth:`Source.blocks`)."""
        have = [c.name for c in self.channels()]
        for n in names:
            if n not in have:
                raise self.unknown_channel(n)
        cols = [have.index(n) for n in names]
        self._f.seek(0)
        start = 0
        while True:
            try:
                x = self._f.read(block_samples, dtype="float64", always_2d=True)
            except Exception as exc:  # noqa: BLE001
                raise self.error(f"cannot read samples after {start} ({_first_line(exc)})") from None
            if not len(x):
                return
            yield [{"name": n, "data": np.ascontiguousarray(x[:, c]), "fs": self.fs_hz,
                    "start_s": start / self.fs_hz, "unit_str": ""} for n, c in zip(names, cols)]
            start += len(x)


def _first_line(exc) -> str:
    s = str(exc).strip().splitlines()
    return s[0] if s else type(exc).__name__
