"""Ensembles on forked processes and on threads give the single runs' numbers exactly."""

import pytest

from vmeter import analysis
from vmeter.instrument.run import simulate, simulate_ensemble


@pytest.mark.parametrize("pool", ["process", "thread"])
def test_pool_gives_the_single_runs(air, pool):
    d = air.design
    psd = analysis.flat_psd(0.1)
    seeds = (7, 8, 9)
    e = simulate_ensemble(d, 3.0, 0.0, psd=psd, seeds=seeds, workers=2, model=air, pool=pool)
    alone = [simulate(d, 3.0, 0.0, psd=psd, seed=s, model=air) for s in seeds]
    assert list(e.rms_error_kg_s) == [r.reading_rms_error_kg_s for r in alone]
    assert list(e.dphi_rms_rad) == [r.dphi_rms_rad for r in alone]
    assert e.workers == 2


def test_bad_pool(air):
    with pytest.raises(ValueError, match="pool"):
        simulate_ensemble(air.design, 1.0, seeds=(0, 1), workers=2, model=air, pool="gpu")


def test_forked_map_order_and_errors():
    from vmeter.instrument.run import _forked_map

    assert _forked_map(lambda x: x * x, list(range(7)), 3) == [x * x for x in range(7)]

    def boom(x):
        if x == 3:  # a share of a child (this process takes 0, 2, 4)
            raise ValueError("seed 3")
        return x

    with pytest.raises(RuntimeError, match="seed 3"):
        _forked_map(boom, [0, 1, 2, 3, 4], 2)
