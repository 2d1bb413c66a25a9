#!/usr/bin/env bash
# Run the trials listed in a file (one per line: VARIANT SEED [key=value ...]), at most two
# at once (the machine has 2 cores shared with other work), with the code frozen in $CODE.
# usage: CODE=$(measure/freeze.sh) REST=1 measure/queue.sh LIST
set -euo pipefail
cd "$(dirname "$0")/.."
grep -v '^#' "$1" | grep . | xargs -P 2 -L 1 bash -c 'v=$0; s=$1; shift 1; sets=(); for x in "$@"; do sets+=("$x"); done; measure/run_trial.sh "$v" "$s" "${sets[@]}" || echo "FAILED $v $s"'
