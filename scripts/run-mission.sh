#!/usr/bin/env bash
# The main job: a default mission on the default scenario, after installing what it needs.
# flight-sim, rc-station and the uav-agents run as processes in lockstep; the mission goes to
# out/<mission>-<seed>/ (mission.jsonl, summary.json, tlogs, logs). Arguments go to `d3arc run`
# (--scenario FILE, --set section.key=value, --out DIR).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/bootstrap.sh"
cd "$ROOT"
exec d3arc run "$@"
