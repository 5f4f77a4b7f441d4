# Sourced by tools/demo, tools/test and tools/bench: create .venv if missing and install the
# project into it.  Needs only python3 on the machine.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv" >&2
  python3 -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip >&2
fi
# Reinstall when pyproject.toml changed since the last install.
stamp=.venv/.vmeter-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "[setup] installing vmeter and its dependencies into .venv" >&2
  .venv/bin/python -m pip install -q -e '.[test,formats]' >&2
  touch "$stamp"
fi
export PATH="$ROOT/.venv/bin:$PATH"
# Small eigen-solves and FIR work are fastest single-threaded on small machines.
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"
