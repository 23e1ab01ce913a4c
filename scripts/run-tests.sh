#!/usr/bin/env bash
# The whole test suite (unit and end-to-end), after installing what it needs.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
exec python -m pytest -q -p no:cacheprovider "$@"
