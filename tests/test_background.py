"""Drawing ahead on a background thread changes no number.

``run_meter(background=True)`` draws the next chunk's sensor noise
(:class:`dsp.generators.NormalStream`) and PSD casing excitation on one thread while a chunk
runs; the numbers must be those of the same run drawn in line, bit for bit, whatever the chunk
cuts (a fluid change between two samples' instants cuts a chunk off the usual length).
"""

import concurrent.futures

import numpy as np
import pytest

from dsp._kernels import normal_fill
from dsp.blocks import gaussian_state
from dsp.generators import NormalStream
from vmeter.frequency import transfer
from vmeter.instrument import MeterConfig, VirtualMeter, run_meter
from vmeter.instrument.simulation import PsdCasing, _chunk_plan
from vmeter.model import build_model, default_design


def test_normal_stream_is_one_sequence_however_it_is_cut():
    """Pieces of odd and even sizes, with and without drawing ahead on a thread, against one
    fill of the same seeded state (the pairs a kernel draws in turn)."""
    ref = np.empty(20000)
    normal_fill(gaussian_state(7), ref)
    cuts = [1, 2, 3, 1000, 999, 1, 4096, 5000, 2, 8896]
    assert sum(cuts) == ref.size
    for executor in (None, concurrent.futures.ThreadPoolExecutor(1)):
        s = NormalStream(7, executor)
        got = np.concatenate([s.take(n) for n in cuts])
        assert np.array_equal(got, ref)
        s.reset()  # back to the start, a block drawn ahead dropped
        assert np.array_equal(s.take(5), ref[:5])
        s.reset()  # a first block fetched ahead of another size than the pieces
        s.prefetch(777)
        assert np.array_equal(np.concatenate([s.take(n) for n in cuts]), ref)
        if executor is not None:
            executor.shutdown()


def test_chunk_plan_cuts_at_fluid_changes():
    # 10 kHz: a change at 0.25005 s falls between samples 2500 and 2501; round() takes 2500,
    # and the change waits one sample (t = 0.25 s < 0.25005 s): a one-sample chunk
    assert _chunk_plan(10000, 3000, 1e4, [0.25005, 0.7]) == [2500, 1, 3000, 1499, 3000]
    assert _chunk_plan(7, 3, 1e4, []) == [3, 3, 1]


@pytest.fixture(scope="module")
def water_design_model():
    """The default design filled with water, and its model: a (design, model) pair."""
    d = default_design().with_fluid("water")
    return d, build_model(d)


@pytest.mark.parametrize("changes", [(), ((0.25005, "air"), (0.6, "water"))])
def test_run_in_background_is_bit_identical(water_design_model, changes):
    d, m = water_design_model
    f, p = transfer.flat_psd(0.15)
    out = {}
    for bg in (False, True):
        meter = VirtualMeter(d, MeterConfig(seed=4), model=m)
        casing = PsdCasing(f, p, meter.fs_hz, seed=4)
        s1 = []
        res = run_meter(meter, 1.0, flow_kg_s=1e-3, casing=casing, chunk_s=0.3,
                        fluid_changes=changes, background=bg, progress=False,
                        on_block=lambda b, s1=s1: s1.append(b.s1_m.copy()))
        out[bg] = (np.concatenate(s1), res.reading_kg_s, res.drive_freq_hz)
    for a, b in zip(out[False], out[True]):
        assert np.array_equal(a, b)


def test_blocks_reach_the_sinks_in_order_and_whole(water_design_model):
    """With the demodulation one chunk behind, every block still reaches a sink once, in
    order, and the last one too."""
    d, m = water_design_model
    seen = []
    meter = VirtualMeter(d, MeterConfig(seed=2), model=m)
    res = run_meter(meter, 0.95, flow_kg_s=1e-3, chunk_s=0.2, background=True, progress=False,
                    on_block=lambda b: seen.append((b.seq, b.t0_ns, b.n_samples)))
    assert [s for s, _, _ in seen] == list(range(5))
    assert sum(n for _, _, n in seen) == round(0.95 * meter.fs_hz)
    assert all(t1 == t0 + n * 100_000 for (_, t0, n), (_, t1, _) in zip(seen, seen[1:]))
    assert res.t_s.size == round(0.95 * 100)
