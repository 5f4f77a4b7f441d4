"""tools/bench's entry point (``tools/bench [--json] [--quick] [--only STEP,...]``); the
benchmarks are in ``bench_steps.py``.

It is kept this small because it is the run's ``__main__`` module, which multiprocessing's
workers (the ensemble's pool, the Dask clusters') run again as they start: its size would
weigh on every worker's start, as ``vmeter``'s own console script, a few lines, does not.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_steps import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
