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
# Install the exact versions of requirements.lock (tools/lock regenerates it from
# pyproject.toml), then vmeter itself without letting pip pick other versions.
# Reinstall when pyproject.toml or the lock changed since the last install.
stamp=.venv/.vmeter-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ requirements.lock -nt "$stamp" ]; then
  echo "[setup] installing the locked dependencies (requirements.lock) and vmeter into .venv" >&2
  .venv/bin/python -m pip install -q -r requirements.lock >&2
  .venv/bin/python -m pip install -q --no-deps -e . >&2
  touch "$stamp"
fi
export PATH="$ROOT/.venv/bin:$PATH"
# Small eigen-solves and FIR work are fastest single-threaded on small machines.
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"
