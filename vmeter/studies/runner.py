"""Run a study on Dask: one task per point, results appended as they arrive, resumable.

* Cluster: :func:`~vmeter.studies.cluster.dask_client` starts an in-process
  ``distributed.LocalCluster`` (worker processes, one thread each) or connects to an existing
  scheduler, checked and under a deadline.
* Robustness: each point is a ``client.submit`` with retries; the scheduler reschedules the
  tasks of a worker that dies, and any future that still ends in error (``KilledWorker``, a lost
  connection) is resubmitted under a new key, up to :data:`MAX_ATTEMPTS` times.
* Results: ``results.csv`` in the output directory, one row per point, flushed after each row.
  A rerun reads it, keeps every finished row and computes only the missing keys.  A half-written
  last line (the study was killed mid-write) is cut off before appending.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from vmeter.errors import require
from vmeter.files import make_dirs
from vmeter.studies.cluster import SCHEDULER_TIMEOUT_S, StudyRunError, dask_client
from vmeter.studies.evaluate import evaluate_point, result_columns
from vmeter.studies.floor_spectra import Spectrum, load_spectra
from vmeter.studies.spec import StudySpec, point_key

#: How often one point may fail (worker lost, …) before the study gives up.
MAX_ATTEMPTS = 5
RESULTS_FILE = "results.csv"
COMPUTE_LOG = "compute.log"


class ResultsTable:
    """``results.csv``: a header, then one row per finished point, appended and flushed."""

    def __init__(self, path: str | Path, columns: list[str], create: bool = True):
        self.path = Path(path)
        self.columns = list(columns)
        self.rows: dict[str, dict] = {}
        self._torn_at: int | None = None  # where a half-written last line starts
        if self.path.exists():
            self._load()
        if create:
            self.create()

    def create(self) -> None:
        """Make the file ready for appending: written with its header when it does not exist,
        a half-written last line cut off when it does (``create=False`` defers this)."""
        if not self.path.exists():
            make_dirs(self.path.parent)
            with open(self.path, "w", newline="") as fh:
                csv.writer(fh).writerow(self.columns)
        elif self._torn_at is not None:
            with open(self.path, "r+b") as fh:
                fh.truncate(self._torn_at)
            self._torn_at = None

    def _load(self) -> None:
        raw = self.path.read_bytes()
        text = raw.decode("utf-8", errors="replace")
        good_end = text.rfind("\n") + 1  # drop a half-written last line
        lines = text[:good_end]
        reader = csv.reader(io.StringIO(lines))
        header = next(reader, None)
        if header is None:
            raise StudyRunError(f"{self.path}: empty results file (delete it or use another `out_dir`)")
        if header != self.columns:
            raise StudyRunError(
                f"{self.path}: results of a different study (other columns); use another `out_dir`"
            )
        good = len(lines.encode("utf-8"))
        for r in reader:
            if len(r) != len(self.columns):
                raise StudyRunError(f"{self.path}: damaged row {r[:1]}; use another `out_dir`")
            row = dict(zip(self.columns, r, strict=True))
            self.rows[row["key"]] = parse_row(row)
        if good < len(raw):
            self._torn_at = good

    def append(self, row: dict) -> None:
        """Append one result row to the table file."""
        with open(self.path, "a", newline="") as fh:
            csv.writer(fh).writerow([_fmt(row.get(c, "")) for c in self.columns])
            fh.flush()
        self.rows[row["key"]] = row


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def parse_row(row: dict) -> dict:
    """Numbers back from a CSV row (``valid`` as bool, text columns as text)."""
    out = {}
    for k, v in row.items():
        if k in ("key", "run_id", "reason"):
            out[k] = v
        elif k == "valid":
            out[k] = v == "true"
        else:
            try:
                out[k] = float(v) if v != "" else math.nan
            except ValueError:
                out[k] = v
    return out


@dataclass
class StudyResult:
    """Where a study wrote its results, and its rows and Pareto front."""

    out_dir: Path
    results_path: Path
    n_points: int
    n_done_before: int
    n_computed: int
    run_id: str
    rows: list[dict] = field(default_factory=list)
    pareto: list[dict] = field(default_factory=list)
    plots: list[Path] = field(default_factory=list)
    primary: str = ""

    def summary(self) -> dict:
        """Plain-data summary: counts, the best design and the files written."""
        valid = [r for r in self.rows if r.get("valid")]
        col = f"flow_error_kg_s:{self.primary}"
        best = min(valid, key=lambda r: r[col]) if valid else None
        return {
            "out_dir": str(self.out_dir),
            "results": str(self.results_path),
            "points": self.n_points,
            "already_done": self.n_done_before,
            "computed": self.n_computed,
            "valid": len(valid),
            "run_id": self.run_id,
            "primary_spectrum": self.primary,
            "pareto": [r["key"] for r in self.pareto],
            "best": None if best is None else {k: best[k] for k in best if not k.startswith("f") or k == col},
            "plots": [str(p) for p in self.plots],
        }


def study_points(spec: StudySpec, spectra: list[Spectrum]) -> list[tuple[str, dict]]:
    """(key, overrides) of every distinct point of the spec."""
    ids = tuple(s.source_id for s in spectra)
    seen, out = set(), []
    for ov in spec.points():
        k = point_key(spec.base, ov, ids, spec.axis, spec.min_separation_hz,
                      (spec.compensate, spec.compensate_youngs_error))
        if k not in seen:
            seen.add(k)
            out.append((k, ov))
    return out


def run_study(spec: StudySpec, out_dir: str | Path, client=None, scheduler: str | None = None,
              workers: int = 2, progress: bool = True, plots: bool = True,
              scheduler_timeout_s: float = SCHEDULER_TIMEOUT_S) -> StudyResult:
    """Evaluate every point of ``spec`` on Dask; write results, Pareto front and plots.

    Parameters
    ----------
    spec : StudySpec
    out_dir : path
        Gets ``results.csv`` (appended as points finish), ``compute.log`` (one line per
        evaluation: key, run id, worker pid), ``pareto.csv``, ``study.json`` and PNG plots.
    client : distributed.Client, optional
        Use this client; otherwise :func:`dask_client` (``scheduler`` / ``workers`` /
        ``scheduler_timeout_s``), connected before anything is written to ``out_dir``.
    """
    from vmeter.model import build_model
    from vmeter.studies.pareto import pareto_front, write_outputs

    spectra = load_spectra(spec.spectra, spec.axis, (build_model(spec.base),))
    names = [s.name for s in spectra]
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise StudyRunError(f"`out_dir` {out}: exists and is not a directory")
    param_keys = [p.key for p in spec.parameters]
    points = study_points(spec, spectra)
    table, done_before, computed, run_id = evaluate_points(
        spec, spectra, points, result_columns(param_keys, names), out, {
            "name": spec.name, "axis": spec.axis, "spectra": list(spec.spectra),
            "spectrum_names": names, "parameters": param_keys, "method": spec.method,
            "n": spec.n, "seed": spec.seed, "min_separation_hz": spec.min_separation_hz,
            "points": len(points), "compensate": spec.compensate,
            "compensate_youngs_error": spec.compensate_youngs_error,
            "base_design": spec.base.to_dict(),
        }, client, scheduler, workers, progress, scheduler_timeout_s)
    rows = [table.rows[k] for k, _ in points]
    primary = names[0]
    front = pareto_front(rows, primary)
    res = StudyResult(out_dir=out, results_path=table.path, n_points=len(points),
                      n_done_before=done_before, n_computed=computed, run_id=run_id,
                      rows=rows, pareto=front, primary=primary)
    res.plots = write_outputs(out, rows, front, param_keys, names, primary, plots=plots)
    return res


def evaluate_points(spec, spectra: list[Spectrum], points: list[tuple[str, dict]],
                    columns: list[str], out_dir: str | Path, meta: dict, client=None,
                    scheduler: str | None = None, workers: int = 2, progress: bool = True,
                    scheduler_timeout_s: float = SCHEDULER_TIMEOUT_S
                    ) -> tuple[ResultsTable, int, int, str]:
    """Evaluate the ``points`` (key, overrides) of a study on Dask, resuming ``results.csv``.

    Parameters
    ----------
    spec
        What every point shares: ``name``, ``base`` (a Design), ``axis``,
        ``min_separation_hz``, ``compensate`` and ``compensate_youngs_error``
        (a :class:`StudySpec`, or a tolerance spec with the same fields).
    spectra : list of Spectrum
    points : list of (key, overrides)
        Distinct keys; a key already in ``out_dir/results.csv`` is not computed again.
    columns : list of str
        The results table's columns (:func:`~vmeter.studies.evaluate.result_columns`).
    out_dir : path
        Gets ``results.csv``, ``compute.log`` and ``study.json`` (``meta``); nothing is
        written there before the cluster has answered.

    Returns
    -------
    (ResultsTable, int, int, str)
        The table, the points already done before, the points computed and the run id.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise StudyRunError(f"`out_dir` {out}: exists and is not a directory")
    table = ResultsTable(out / RESULTS_FILE, columns, create=False)
    keys = {k for k, _ in points}
    done_before = sum(1 for k in keys if k in table.rows)
    todo = [(k, ov) for k, ov in points if k not in table.rows]
    run_id = uuid.uuid4().hex[:8]
    computed = 0
    with contextlib.ExitStack() as stack:
        if todo and client is None:
            client = stack.enter_context(dask_client(scheduler, workers, scheduler_timeout_s))
        make_dirs(out)
        table.create()
        (out / "study.json").write_text(json.dumps(meta, indent=2))
        if todo:
            computed = _compute(client, spec, spectra, todo, table, run_id, out, progress,
                                done_before, len(points))
    return table, done_before, computed, run_id


def _compute(client, spec, spectra, todo, table, run_id, out, progress, done_before, total) -> int:
    as_completed = require("distributed", "dask", "vmeter study").as_completed
    from tqdm import tqdm

    spec_tuples = [(s.name, s.f_hz, s.psd, s.log) for s in spectra]
    log_path = str((out / COMPUTE_LOG).resolve())
    attempts: dict[str, int] = {}
    overrides = dict(todo)

    def submit(k):
        attempts[k] = attempts.get(k, 0) + 1
        return client.submit(
            evaluate_point, spec.base, overrides[k], spec_tuples, spec.axis,
            spec.min_separation_hz, k, run_id, log_path, spec.compensate,
            spec.compensate_youngs_error, key=f"vmeter-point-{k}-{run_id}-{attempts[k]}", pure=False, retries=2,
        )

    live = {}  # dask key -> (future, point key); holding the future keeps the task alive
    for k, _ in todo:
        f = submit(k)
        live[f.key] = (f, k)
    computed = 0
    bar = tqdm(total=total, initial=done_before, unit="pt", desc=spec.name,
               disable=not progress or None, leave=False)
    try:
        ac = as_completed([f for f, _ in live.values()])
        for fut in ac:
            _, k = live.pop(fut.key)
            row, err = None, None
            if fut.status == "finished":
                try:
                    row = fut.result()
                except Exception as exc:  # data lost between finishing and gathering
                    err = exc
            if row is None:
                if err is None:
                    try:
                        err = fut.exception()
                    except Exception as exc:  # cancelled futures raise here
                        err = exc
                if attempts[k] >= MAX_ATTEMPTS:
                    raise StudyRunError(f"point {k} failed {attempts[k]} times: {type(err).__name__}: {err}")
                nf = submit(k)
                live[nf.key] = (nf, k)
                ac.add(nf)
                fut.release()
                continue
            table.append(row)
            computed += 1
            bar.update(1)
            fut.release()
    finally:
        bar.close()
    return computed
