"""Reading MCAP recordings of a virtual meter: :func:`open_recording`, :class:`Recording`,
:func:`info`.

Streaming.  Opening a file reads it once, record by record, without keeping any data: it
checks every record (lengths, CRCs, UTF-8, the schema of every vmeter topic) and every message
(it decodes, its arrays agree in length, its times are sane) and keeps a small index (per
stream: where each message is, its ``seq``, ``t0_ns``, ``dt_ns`` and sample count).  The data is
read again, chunk by chunk, when it is asked for (:meth:`Recording.iter_stream`,
:meth:`Recording.blocks`), so memory stays bounded by one chunk plus what the caller keeps.

Damage.  Every byte is untrusted.  The reader does not need the summary section or the footer:
a file cut off by a killed writer, or damaged in the middle, is read up to the last whole and
sound record before the damage, and :func:`open_recording` warns
(:class:`RecoveredRecordingWarning`) with what was recovered and why it stopped.  Damaged
metadata or a design attachment that fails its CRC is set aside with a warning while the data
is still read.  Messages that go back in time (a duplicated chunk) are skipped, and said.  A
file with nothing sound in it raises :class:`~vmeter.errors.RecordingError` with one line.
Files are opened read-only.
"""

from __future__ import annotations

import collections
import json
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from vmeter.errors import RecordingError, RecoveredRecordingWarning
from vmeter.instrument.block import CompensationBlock, MeterBlock, MeterEvent
from vmeter.io import _mcap
from vmeter.io import schema as _schema
from vmeter.io._scan import _check_channel, _one_line, _read, _Scan, _scan
from vmeter.io.fields import REQUIRED, SAMPLED, block_arrays
from vmeter.io.schema import BY_TOPIC, STREAMS, TopicSpec
from vmeter.io.writer import DESIGN_ATTACHMENT, METADATA_NAME, metadata_crc

__all__ = ["Recording", "RecoveredRecordingWarning", "info", "open_recording"]


#: Decompressed chunks kept per open recording (bounded memory: a few MB).
_CACHED_CHUNKS = 4


def open_recording(path) -> Recording:
    """Open a recording for reading (read-only; the file is never changed).

    The file is read once to check and index it; no data is kept (see the module notes).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    Recording

    Raises
    ------
    RecordingError
        Missing, empty, not MCAP, not a vmeter recording, a vmeter topic with another schema,
        or nothing sound in it.

    Warns
    -----
    RecoveredRecordingWarning
        The file is truncated (a killed writer) or damaged: it was read up to its last sound
        record, or damaged metadata was set aside; the message says what was recovered.
    """
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    if not p.is_file():
        raise RecordingError(f"{p}: not a regular file")
    try:
        size = p.stat().st_size
        if size == 0:
            raise RecordingError(f"{p}: empty file, not a recording")
        with open(p, "rb") as f:
            if f.read(8) != _mcap.MAGIC:
                raise RecordingError(f"{p}: not an MCAP file (wrong magic bytes)")
            scan = _scan(p, f, size)
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read: {exc.strerror}") from None
    rec = Recording(p, scan)
    if not rec.complete:
        warnings.warn(rec.recovered_note, RecoveredRecordingWarning, stacklevel=2)
    return rec


class Recording:
    """A recording opened by :func:`open_recording`.

    Attributes
    ----------
    path : Path
    complete : bool
        True for a sound file with its footer; False for a truncated (killed writer) or
        damaged one, read up to its last sound record.
    recovered_note : str or None
        When not complete: what was recovered (seconds of data, messages, chunks) and why
        the reading stopped or what was set aside.  One line.
    config : dict
        The resolved configuration of the run ({} when the metadata is missing or damaged).
    design_toml : str or None
        The design file's text (None when absent or damaged).
    seed : int or None
    version : str or None
        The vmeter version that wrote the file.
    command : str
    created_utc : str or None
    kernel_target : str or None
        numba and the CPU kind the meter's kernels ran on (simulated runs; None in older files
        and imports).
    streams : tuple of str
        The streams whose topics the file holds (some may hold no samples; see
        :meth:`has_stream`).
    """

    def __init__(self, path: Path, scan: _Scan):
        self.path = path
        self._s = scan
        self._cache: collections.OrderedDict = collections.OrderedDict()
        for cid in scan.channels:  # topics with no messages are checked too
            if cid not in scan.cid_stream:
                ch = scan.channels[cid]
                if BY_TOPIC.get(ch.topic) is None:
                    scan.foreign.add(ch.topic)
                else:
                    scan.cid_stream[cid] = _check_channel(path, scan, cid)
        if not scan.streams:
            why = f" ({_one_line(scan.stop)})" if scan.stop and not scan.truncated else ""
            if scan.foreign:
                shown = ", ".join(sorted(scan.foreign)[:5]) + (
                    ", ..." if len(scan.foreign) > 5 else "")
                raise RecordingError(_one_line(f"{path}: not a vmeter recording (topics: "
                                               f"{shown}){why}", 1000))
            raise RecordingError(f"{path}: no vmeter topics (empty or truncated before any "
                                 f"data){why}")
        if scan.stop and not scan.truncated and scan.n_data_messages == 0:
            raise RecordingError(f"{path}: {_one_line(scan.stop)}")
        self.streams: tuple[str, ...] = tuple(s for s in STREAMS if s in scan.streams)
        notes = list(scan.notes)
        self._read_metadata(notes)
        for s, ix in scan.streams.items():
            if ix.skipped:
                notes.append(f"{ix.skipped} message(s) on {STREAMS[s].topic} going back in "
                             "time (duplicated?) skipped")
        if scan.footer_ok and scan.stats_count is not None and \
                scan.stats_count != scan.n_messages:
            notes.append(f"the summary counts {scan.stats_count} messages, the data section "
                         f"holds {scan.n_messages}")
        self.complete: bool = scan.footer_ok and scan.stop is None and not notes
        self.recovered_note: str | None = None
        if not self.complete:
            if scan.stop is not None:
                head = ("incomplete recording (no footer: was the writer killed?)"
                        if scan.truncated else "damaged recording")
                notes.insert(0, f"stopped at: {scan.stop}")
            else:
                head = "damaged recording"
            self.recovered_note = _one_line(
                f"{path}: {head}; recovered {self.duration_s():.3f} s of data, "
                f"{scan.n_data_messages} messages in {scan.n_chunks} complete chunks; "
                + "; ".join(notes), limit=1000)

    def _read_metadata(self, notes: list[str]) -> None:
        meta = self._s.metadata.get(METADATA_NAME)
        if meta is not None and "crc32" in meta and meta["crc32"] != metadata_crc(meta):
            notes.append("the vmeter metadata fails its CRC check: set aside")
            meta = None
        meta = meta or {}
        self.config: dict = {}
        text = meta.get("config_json")
        if text is not None:
            try:
                cfg = json.loads(text)
            except (ValueError, RecursionError):
                cfg = None
            if isinstance(cfg, dict):
                self.config = cfg
            else:
                notes.append("metadata config_json is not a JSON object: set aside")
        seed = meta.get("seed", "")
        try:
            self.seed: int | None = int(seed) if seed.strip() else None
        except ValueError:
            self.seed = None
            notes.append(f"metadata seed {_one_line(seed, 40)!r} is not an integer: set aside")
        self.version: str | None = meta.get("version")
        self.command: str = meta.get("command", "")
        self.created_utc: str | None = meta.get("created_utc")
        self.kernel_target: str | None = meta.get("kernel_target")
        att = self._s.attachments.get(DESIGN_ATTACHMENT)
        self.design_toml: str | None = None
        if att is not None:
            try:
                self.design_toml = att.data.decode("utf-8")
            except UnicodeDecodeError:
                notes.append(f"attachment {DESIGN_ATTACHMENT} is not UTF-8 text: set aside")

    # -- what the file holds -----------------------------------------------------------------
    def _spec(self, name: str) -> TopicSpec:
        spec = STREAMS.get(name) or BY_TOPIC.get(name)
        if spec is None:
            raise RecordingError(f"unknown stream {name!r}; streams: {', '.join(STREAMS)}")
        if spec.stream not in self._s.streams:
            raise RecordingError(f"{self.path}: has no topic {spec.topic}")
        return spec

    def has_stream(self, name: str) -> bool:
        """Whether the recording holds samples of a stream.

        Parameters
        ----------
        name : str
            A stream name of :data:`vmeter.io.schema.STREAMS` (``"sensors"``, ``"accel"``,
            ...) or its topic (``"/casing/accel"``).

        Returns
        -------
        bool
            True when the stream's topic is in the file and holds at least one sample (one
            event for ``"events"``); False otherwise (see :attr:`streams` for the topics
            present, empty or not).

        Raises
        ------
        RecordingError
            ``name`` is not a stream of the schema.
        """
        spec = STREAMS.get(name) or BY_TOPIC.get(name)
        if spec is None:
            raise RecordingError(f"unknown stream {name!r}; streams: {', '.join(STREAMS)}")
        ix = self._s.streams.get(spec.stream)
        if ix is None:
            return False
        return bool(ix.events) if spec.rate == "event" else any(ix.n)

    # -- reading data ------------------------------------------------------------------------
    def _segments(self, wanted: dict[int, list]) -> Iterator[tuple[int, list]]:
        """(segment number, its messages) for the segments in ``wanted``, in file order."""
        cache = self._cache  # the last few chunks: iterators zipped over streams share them
        with open(self.path, "rb") as f:
            for seg in sorted(wanted):
                msgs = cache.get(seg)
                if msgs is None:
                    body, length, is_chunk = self._s.segments[seg]
                    try:
                        buf = _read(f, body, length)
                        if is_chunk:
                            msgs, _ = _mcap.chunk_messages(buf)
                        else:
                            msgs = [_mcap.parse_message(buf)]
                    except (ValueError, OSError) as exc:
                        raise RecordingError(f"{self.path}: changed since it was opened "
                                             f"({_one_line(exc)})") from None
                    cache[seg] = msgs
                    while len(cache) > _CACHED_CHUNKS:
                        cache.popitem(last=False)
                yield seg, msgs

    def _iter_messages(self, spec: TopicSpec) -> Iterator[tuple[int, dict]]:
        """(index number, decoded message) of the kept messages of one stream, in order."""
        ix = self._s.streams[spec.stream]
        by_seg: dict[int, list[tuple[int, int]]] = {}
        for k, (seg, pos) in enumerate(zip(ix.seg, ix.pos)):
            by_seg.setdefault(seg, []).append((k, pos))
        for seg, msgs in self._segments(by_seg):
            for k, pos in by_seg[seg]:
                try:
                    yield k, _schema.decode(spec, msgs[pos].data)
                except (ValueError, IndexError):
                    raise RecordingError(f"{self.path}: changed since it was opened") from None

    def _empty(self, spec: TopicSpec) -> dict[str, np.ndarray]:
        d = {name: _schema._DEFAULTS[kind] for name, kind in spec.fields}
        if spec.stream == "modal":
            ix = self._s.streams[spec.stream]
            d["n_modes"] = ix.n_modes or 0
            d["z_modal"] = np.empty(0)
        out = {"t_ns": np.empty(0, np.int64)}
        out.update({k: np.array(v) for k, v in block_arrays(spec.stream, d).items()})
        return out

    def iter_stream(self, name: str, block_samples: int | None = None
                    ) -> Iterator[dict[str, np.ndarray]]:
        """The samples of one stream, in time order, a block at a time, in bounded memory.

        Parameters
        ----------
        name : str
            A stream (``"sensors"``, ``"drive"``, ``"drive_status"``, ``"accel"``,
            ``"demod"``, ``"reading"``, ``"flow_true"``, ``"modal"``, ``"events"``) or its
            topic.
        block_samples : int, optional
            Samples per yielded block (the last one may be shorter).  By default one block per
            recorded message (the meter's blocks; their lengths vary).

        Yields
        ------
        dict of str to ndarray
            Shaped like :meth:`stream`: ``t_ns`` (int64) plus arrays named like the attributes
            of :class:`~vmeter.instrument.block.MeterBlock` (``s1_m``, ``s2_m``; ``a0`` of
            shape (n, 6); ``y_act``/``y_cor`` complex; ``z_modal`` (n, n_modes); ...).  For
            ``"events"``: ``t_ns``, ``seq``, ``kind`` and ``detail``.  The arrays are new
            (the caller may keep or change them).

        Raises
        ------
        RecordingError
            Unknown stream, a topic the file does not hold, or a file changed since it was
            opened.

        Notes
        -----
        Memory: one decompressed chunk plus one block.  Messages that went back in time were
        skipped when the file was opened (see ``recovered_note``), so ``t_ns`` increases.
        """
        spec = self._spec(name)
        if block_samples is not None and (int(block_samples) != block_samples
                                          or block_samples < 1):
            raise ValueError(f"block_samples must be a positive integer, not {block_samples!r}")
        return self._iter_stream(spec, block_samples)

    def _iter_stream(self, spec: TopicSpec, block_samples: int | None):
        if spec.rate == "event":
            yield from _rebuffer(self._iter_events(spec), block_samples)
            return
        ix = self._s.streams[spec.stream]

        def parts():
            for k, d in self._iter_messages(spec):
                n = ix.n[k]
                if not n:
                    continue
                out = {"t_ns": ix.t0[k] + ix.dt[k] * np.arange(n, dtype=np.int64)}
                out.update(block_arrays(spec.stream, d))
                yield out

        yield from _rebuffer(parts(), block_samples)

    def _iter_events(self, spec: TopicSpec):
        ev = self._s.streams[spec.stream].events
        for i in range(0, len(ev), 1024):
            part = ev[i:i + 1024]
            yield {"t_ns": np.array([e[1] for e in part], dtype=np.int64),
                   "seq": np.array([e[0] for e in part], dtype=np.uint64).astype(np.int64),
                   "kind": np.array([e[2] for e in part], dtype=object),
                   "detail": np.array([e[3] for e in part], dtype=object)}

    def stream(self, name: str) -> dict[str, np.ndarray]:
        """All samples of one stream, concatenated, plus their times ``t_ns``.

        ``name`` is a stream (``"sensors"``, ``"drive"``, ``"drive_status"``, ``"accel"``,
        ``"demod"``, ``"reading"``, ``"flow_true"``, ``"modal"``, ``"events"``) or its topic.
        Arrays are named like the attributes of :class:`MeterBlock` (``a0`` is (n, 6),
        ``y_act``/``y_cor`` complex, ``z_modal`` (m, n_modes)).  ``events`` gives ``t_ns``,
        ``seq``, ``kind`` and ``detail``.  This holds the whole stream in memory; see
        :meth:`iter_stream` for a bounded-memory read.
        """
        spec = self._spec(name)
        parts = list(self.iter_stream(spec.stream))
        if not parts:
            if spec.rate == "event":
                return {"t_ns": np.empty(0, np.int64), "seq": np.empty(0, np.int64),
                        "kind": np.empty(0, object), "detail": np.empty(0, object)}
            return self._empty(spec)
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    def acceleration_rate_hz(self) -> float:
        """Sample rate of the casing acceleration, Hz.

        Raises
        ------
        RecordingError
            No ``/casing/accel`` topic, no samples, or a sample interval that is not constant.
        """
        self._spec("accel")
        ix = self._s.streams["accel"]
        dts = {dt for dt, n in zip(ix.dt, ix.n) if n}
        if not dts:
            raise RecordingError(f"{self.path}: no casing acceleration samples")
        if len(dts) != 1:
            raise RecordingError(f"{self.path}: casing acceleration sample interval is not "
                                 f"constant ({sorted(dts)[:5]} ns)")
        return 1e9 / dts.pop()

    def iter_acceleration(self, block_samples: int | None = None
                          ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """The casing acceleration in blocks, bounded memory: ``(t_ns, a0 (n, 6))`` each.

        Parameters
        ----------
        block_samples : int, optional
            Samples per block (the last may be shorter); by default one per recorded message.

        Returns
        -------
        iterator of (ndarray, ndarray)
            Sample times (int64 ns) and the acceleration, columns as in
            :data:`vmeter.instrument.block.AXES`.  The rate is :meth:`acceleration_rate_hz`.

        Raises
        ------
        RecordingError
            At the call (not at the first block), as :meth:`acceleration_rate_hz`.
        """
        self.acceleration_rate_hz()
        return ((d["t_ns"], d["a0"]) for d in self.iter_stream("accel", block_samples))

    def acceleration(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The casing acceleration: ``(t_ns, a0 (n, 6), fs_hz)``; columns as in ``AXES``."""
        fs = self.acceleration_rate_hz()
        d = self.stream("accel")
        return d["t_ns"], d["a0"], fs

    def blocks(self) -> Iterator[MeterBlock]:
        """Rebuild the meter blocks in order, streaming (one chunk at a time).

        Blocks missing a topic's message are skipped.

        Raises
        ------
        RecordingError
            The file lacks one of the sampled topics.
        """
        for spec in REQUIRED:
            self._spec(spec.stream)
        return self._blocks()

    def _blocks(self) -> Iterator[MeterBlock]:
        idx = self._s.streams
        # per segment: (stream, index number, position) of the kept messages
        by_seg: dict[int, list] = {}
        # the density stream joins when the file has it, the compensation ones when they
        # have messages
        used = [s for s in SAMPLED if s.stream in idx
                and (s.stream not in _schema.COMPENSATION or idx[s.stream].n)]
        for spec in used:
            ix = idx[spec.stream]
            for k, (seg, pos) in enumerate(zip(ix.seg, ix.pos)):
                by_seg.setdefault(seg, []).append((spec, k, pos))
        ev = idx.get("events")
        events: dict[int, list[MeterEvent]] = {}
        if ev is not None:
            for seq, t, kind, detail in ev.events:
                events.setdefault(seq, []).append(MeterEvent(t, kind, detail))
        pending: dict[int, dict] = {}
        order: list[int] = []
        n_streams = len(used)
        run = self.config.get("run") if isinstance(self.config, dict) else None
        comp_kind = str(run.get("compensate", "")) if isinstance(run, dict) else ""
        for seg, msgs in self._segments(by_seg):
            for spec, k, pos in by_seg[seg]:
                ixs = idx[spec.stream]
                seq = ixs.seq[k]
                got = pending.get(seq)
                if got is None:
                    got = pending[seq] = {}
                    order.append(seq)
                if spec.stream in got:
                    continue
                d = _schema.decode(spec, msgs[pos].data)
                d = {**d, **block_arrays(spec.stream, d)}
                got[spec.stream] = (ixs.t0[k], ixs.dt[k], d)
            done = [s for s in order if len(pending[s]) == n_streams]
            if done:
                last = max(order.index(s) for s in done)
                for s in order[:last + 1]:
                    got = pending.pop(s)
                    if len(got) == n_streams:
                        yield _make_block(s, got, events.get(s, ()), comp_kind)
                del order[:last + 1]

    def raw_messages(self) -> Iterator[tuple[str, int, int, bytes]]:
        """The messages of the vmeter topics as they are in the file, in file order, streaming.

        Yields
        ------
        (topic, log_time_ns, sequence, data)
            ``data`` is the message's protobuf bytes.  Messages that went back in time were
            skipped when the file was opened (see ``recovered_note``), as were foreign topics.

        Raises
        ------
        RecordingError
            The file changed since it was opened.
        """
        wanted: dict[int, list[tuple[int, str]]] = {}
        for stream, ix in self._s.streams.items():
            topic = STREAMS[stream].topic
            for seg, pos in zip(ix.seg, ix.pos):
                wanted.setdefault(seg, []).append((pos, topic))
        for seg, msgs in self._segments(wanted):
            for pos, topic in sorted(wanted[seg]):
                m = msgs[pos]
                yield topic, m.log_time, m.sequence, bytes(m.data)

    # -- description -------------------------------------------------------------------------
    def topics(self) -> dict[str, dict]:
        """Per topic: ``stream``, ``schema``, ``messages``, ``samples``, ``rate_hz``, ``t0_ns``,
        ``t1_ns`` (first and last sample) and ``duration_s`` (samples × interval)."""
        out = {}
        for stream in self.streams:
            spec = STREAMS[stream]
            ix = self._s.streams[stream]
            e = {"stream": stream, "schema": spec.schema_name}
            if spec.rate == "event":
                ts = [t for _, t, _, _ in ix.events]
                e.update(messages=len(ix.events), samples=len(ix.events), rate_hz=None,
                         t0_ns=min(ts, default=None), t1_ns=max(ts, default=None),
                         duration_s=None)
            else:
                full = [k for k, n in enumerate(ix.n) if n]
                e.update(messages=len(ix.n), samples=int(sum(ix.n)),
                         rate_hz=1e9 / ix.dt[full[0]] if full else None,
                         t0_ns=ix.t0[full[0]] if full else None,
                         t1_ns=(ix.t0[full[-1]] + ix.dt[full[-1]] * (ix.n[full[-1]] - 1)
                                if full else None),
                         duration_s=sum(ix.n[k] * ix.dt[k] for k in full) / 1e9)
            out[spec.topic] = e
        return out

    def time_range_ns(self) -> tuple[int, int] | None:
        """(start, end) of the full-rate data (of the output-rate data when there is none):
        first sample time, last sample time + interval."""
        present = [s for s in SAMPLED if s.stream in self._s.streams]
        full_rate = [s for s in present if s.rate == "full"]
        spans = []
        for spec in full_rate or present:
            ix = self._s.streams[spec.stream]
            full = [k for k, n in enumerate(ix.n) if n]
            if full:
                a, b = full[0], full[-1]
                spans.append((ix.t0[a], ix.t0[b] + ix.dt[b] * ix.n[b]))
        if not spans:
            return None
        return min(s for s, _ in spans), max(e for _, e in spans)

    def duration_s(self) -> float:
        """Length of the recorded data, seconds (0 when there is none)."""
        span = self.time_range_ns()
        return 0.0 if span is None else (span[1] - span[0]) / 1e9

    @property
    def n_chunks(self) -> int:
        """Sound chunks read."""
        return self._s.n_chunks


def _pins(v: np.ndarray) -> bool:
    """True for a view into a decompressed chunk (it keeps the whole chunk in memory)."""
    b = v.base
    while isinstance(b, np.ndarray):
        b = b.base
    return b is not None


def _rebuffer(parts: Iterator[dict], block_samples: int | None) -> Iterator[dict]:
    """Re-cut a stream of dicts of equally long arrays into blocks of ``block_samples``.

    Every yielded array is new, and every sample is copied once.
    """
    if block_samples is None:
        for p in parts:
            yield {k: np.array(v) for k, v in p.items()}
        return
    held: collections.deque = collections.deque()  # views, in order
    have = 0
    for p in parts:
        n = p["t_ns"].shape[0]
        if not n:
            continue
        held.append(p)
        have += n
        while have >= block_samples:
            take, need = [], block_samples
            while need:
                h = held[0]
                m = h["t_ns"].shape[0]
                if m <= need:
                    take.append(held.popleft())
                    need -= m
                else:
                    take.append({k: v[:need] for k, v in h.items()})
                    held[0] = {k: v[need:] for k, v in h.items()}
                    need = 0
            have -= block_samples
            yield {k: np.concatenate([t[k] for t in take]) for k in take[0]}
        for i, h in enumerate(held):  # what waits for the next message must not pin its chunk
            if any(_pins(v) for v in h.values()):
                held[i] = {k: v.copy() if _pins(v) else v for k, v in h.items()}
    if have:
        yield {k: np.concatenate([h[k] for h in held]) for k in held[0]}


def _make_block(seq: int, got: dict, events, comp_kind: str = "") -> MeterBlock:
    def f(stream):
        return got[stream][2]

    t0, dt, s = got["sensors"]
    o_t0, o_dt, o = got["reading"]
    st = f("drive_status")
    return MeterBlock(
        seq=seq, t0_ns=t0, dt_ns=dt,
        s1_m=s["s1_m"].copy(), s2_m=s["s2_m"].copy(),
        m_act_nm=f("drive")["m_act_nm"].copy(), a0=f("accel")["a0"],
        flow_true_kg_s=f("flow_true")["flow_true_kg_s"].copy(),
        out_t0_ns=o_t0, out_dt_ns=o_dt,
        drive_freq_hz=st["drive_freq_hz"].copy(), drive_gain_nm=st["drive_gain_nm"].copy(),
        locked=st["locked"].copy(),
        y_act=f("demod")["y_act"], y_cor=f("demod")["y_cor"],
        dphi_rad=o["dphi_rad"].copy(), flow_reading_kg_s=o["flow_reading_kg_s"].copy(),
        z_modal=f("modal")["z_modal"].copy(),
        events=tuple(events), comp=_make_comp(got, comp_kind),
        density_kg_m3=f("density")["density_kg_m3"].copy() if "density" in got else None,
        reading_valid=(o["reading_valid"].copy()  # (a file from before the field: None)
                       if 0 < o["reading_valid"].size == o["dphi_rad"].size else None),
    )


def _make_comp(got: dict, kind: str) -> CompensationBlock | None:
    """The compensation streams of one block (None when the file has none)."""
    if not all(s in got for s in _schema.COMPENSATION):
        return None
    r, w = got["comp_residual"][2], got["comp_filter"][2]
    return CompensationBlock(kind=kind, s1_pred_m=r["s1_pred_m"].copy(),
                             s2_pred_m=r["s2_pred_m"].copy(),
                             y_cor_residual_m=r["y_cor_residual_m"].copy(),
                             weights=w["weights"].copy())


def info(path) -> dict:
    """What ``vmeter info --json`` prints: completeness, run metadata and per-topic counts.

    Keys: ``path``, ``size_bytes``, ``complete``, ``recovered_note``, ``version``, ``seed``,
    ``command``, ``created_utc``, ``kernel_target``, ``duration_s``, ``t0_ns``, ``t1_ns``,
    ``messages``, ``chunks``, ``has_design_toml``, ``streams`` (those with samples), ``missing_streams``
    (sampled streams without a topic or samples), ``topics`` and ``config``.
    """
    rec = open_recording(path)
    span = rec.time_range_ns()
    topics = rec.topics()
    present = [s for s in STREAMS if rec.has_stream(s)]
    return {
        "path": str(rec.path),
        "size_bytes": rec.path.stat().st_size,
        "complete": rec.complete,
        "recovered_note": rec.recovered_note,
        "version": rec.version,
        "seed": rec.seed,
        "command": rec.command,
        "created_utc": rec.created_utc,
        "kernel_target": rec.kernel_target,
        "duration_s": rec.duration_s(),
        "t0_ns": None if span is None else span[0],
        "t1_ns": None if span is None else span[1],
        "messages": sum(t["messages"] for t in topics.values()),
        "chunks": rec.n_chunks,
        "has_design_toml": rec.design_toml is not None,
        "streams": present,
        "missing_streams": [s.stream for s in REQUIRED if s.stream not in present],
        "topics": topics,
        "config": rec.config,
    }

