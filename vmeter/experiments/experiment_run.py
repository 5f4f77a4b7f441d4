"""Running one virtual-meter experiment: a casing source on one axis, an optional full-rate MCAP
recording (:class:`vmeter.io.Recorder`) and the series the analyses need."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from vmeter.errors import VmeterError
from vmeter.files import save_figure, write_text_atomic  # noqa: F401  (re-exported)
from vmeter.instrument.block import AXES, AxisChunk, MeterBlock
from vmeter.instrument.meter import MeterConfig, VirtualMeter
from vmeter.instrument.simulation import RunResult
from vmeter.io.record_run import record_run
from vmeter.model.design import Design


class DelayedSource:
    """Zeros for ``start_n`` samples, then ``gen.generate`` on one axis (a casing source)."""

    #: Worth drawing ahead on the run's background thread (see ``run_meter``'s ``background``).
    draw_ahead = True

    def __init__(self, gen, start_n: int = 0, axis: str = "ay"):
        self._gen = gen
        self._left = int(start_n)
        self._col = AXES.index(axis)

    def next(self, n: int) -> np.ndarray:
        """The next ``n`` samples of casing acceleration, shape (n, 6), m/s²."""
        return self.next_axes(n).full()

    def next_axes(self, n: int) -> AxisChunk:
        """The next ``n`` samples of the one axis (the same numbers as :meth:`next`)."""
        v = np.zeros((n, 1))
        z = min(n, self._left)
        self._left -= z
        if n > z:
            v[z:, 0] = self._gen.generate(n - z)
        return AxisChunk((self._col,), v)


def run_experiment(design: Design, duration_s: float, source_of: Callable[[VirtualMeter], object],
                   *, model=None, seed: int = 0, record: Path | None = None,
                   excitation: dict | None = None, command: str = "", force: bool = False,
                   progress: bool | None = None,
                   on_block: Callable[[MeterBlock], None] | None = None,
                   ) -> tuple[RunResult, VirtualMeter]:
    """Run a fresh meter of ``design`` for ``duration_s`` with the casing ``source_of(meter)``
    (through the one run-and-record path, :func:`vmeter.io.record_run.record_run`).

    Parameters
    ----------
    record : Path, optional
        Write the full-rate MCAP here (refused if it exists, unless ``force``).
    excitation : dict
        Goes into the recorded configuration as ``run.excitation`` (kind, parameters).
    """
    meter = VirtualMeter(design, MeterConfig(seed=seed), model=model)
    source = source_of(meter)
    run = {"duration_s": float(duration_s), "flow_kg_s": design.flow.mass_flow_kg_s,
           "axis": (excitation or {}).get("axis", "ay"), "seed": seed,
           "realtime": False, "excitation": excitation or {}, "fluid_changes": []}
    result, _ = record_run(meter, duration_s, run=run, record=record if record is not None
                           else False, command=command, force=force,
                           flow_kg_s=design.flow.mass_flow_kg_s, casing=source,
                           progress=progress, on_block=on_block)
    return result, meter


def check_writable(paths, force: bool) -> None:
    """Refuse (one line) before anything runs if an output exists and ``force`` is not given."""
    for p in paths:
        p = Path(p)
        if p.is_dir():
            raise VmeterError(f"{p} is a folder, not a file")
        if p.exists() and not force:
            raise VmeterError(f"{p} exists; refusing to overwrite it (use `force=True` or another `out`)")


def write_csv(path: Path, columns: dict[str, np.ndarray], comment: str = "") -> None:
    """A CSV with a header row of column names (numbers in %.9g), written atomically."""
    names = list(columns)
    cols = [np.asarray(columns[k]) for k in names]
    n = max((c.shape[0] for c in cols), default=0)
    lines = [f"# {line}" for line in comment.splitlines()] if comment else []
    lines.append(",".join(names))
    for i in range(n):
        cells = []
        for c in cols:
            if i >= c.shape[0]:
                cells.append("")
            elif c.dtype == bool:
                cells.append(str(int(c[i])))
            elif np.issubdtype(c.dtype, np.number):
                cells.append(f"{c[i]:.9g}")
            else:
                cells.append(str(c[i]))
        lines.append(",".join(cells))
    write_text_atomic(path, "\n".join(lines) + "\n")
