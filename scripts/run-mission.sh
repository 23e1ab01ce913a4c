#!/usr/bin/env bash
# The main job: a default mission on the default scenario, after installing what it needs.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
exec d3arc config show "$@"
