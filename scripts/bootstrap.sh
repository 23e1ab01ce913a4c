#!/usr/bin/env bash
# Creates .venv beside the project and installs the project into it, once; reinstalls when
# pyproject.toml changes. Sourced by run-mission.sh and run-tests.sh.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3.11}"
command -v "$PY" >/dev/null 2>&1 || PY=python3
if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV" >&2
  "$PY" -m venv "$VENV"
fi
STAMP="$VENV/.d3arc-installed"
WANT="$(sha256sum "$ROOT/pyproject.toml" | cut -d' ' -f1)"
if [ "$(cat "$STAMP" 2>/dev/null)" != "$WANT" ]; then
  echo "[setup] installing the project and its dependencies into $VENV (first run: about a minute)" >&2
  # torch first and pinned: 2.13.0 is the CPU build here; letting a resolver pick torch pulls CUDA.
  "$VENV/bin/pip" install --quiet --disable-pip-version-check "torch==2.13.0"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check -e "$ROOT[test]"
  # The world's and the flight controller's compiled loops (numba), into their cache beside the
  # source, once rather than in the first mission's start-up.
  "$VENV/bin/python" -c "import flight_sim.world.kernels as w, flight_sim.control.kernels as c; w.compile_all(); c.compile_all()"
  echo "$WANT" > "$STAMP"
fi
export PATH="$VENV/bin:$PATH"
