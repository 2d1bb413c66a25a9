#!/usr/bin/env bash
# One measured trial of issue 11 item 4: train VARIANT with SEED at the paper-scale defaults
# (1500 steps), `softarm report --json` it, then (with REST=1) the one-hour pause
# (`train --resume RUN --at-step 1000 --steps 1100 --rest-s 3600`, `report --compare`).
# Keeps only measure/results/VARIANT-sSEED.json (the report numbers and the wall time);
# the ~817 MB recordings are deleted once their numbers are out.
# usage: measure/run_trial.sh VARIANT SEED [rest] [steps=N] [key=value ...]
#   rest (or env REST=1): the pause; steps=N: N learning steps instead of run.steps (1500)
set -euo pipefail
cd "$(dirname "$0")/.."
variant=$1; seed=$2; shift 2
sets=()
steps=()
for a in "$@"; do
  case $a in rest) REST=1 ;; steps=*) steps=(--steps "${a#steps=}") ;; *) sets+=("$a") ;; esac
done
tmp=${TMPDIR:-/tmp}/softarm-measure-$variant-s$seed
res=measure/results/$variant-s$seed${steps[1]:+-${steps[1]}}.json
mkdir -p measure/results
[ -s "$res" ] && { echo "have $res"; exit 0; }
# ADOPT=1: the trial's recording is already complete in $tmp (its queue was killed after
# training): report it as it is (its wall time is unknown)
if [ "${ADOPT:-0}" != 1 ]; then rm -rf "$tmp"; mkdir -p "$tmp"; fi
args=(--set "run.seed=$seed")
for s in "${sets[@]}"; do args+=(--set "$s"); done
code=${CODE:?set CODE to a frozen copy of softarm_cli (measure/freeze.sh)}
sa=".venv/bin/python measure/softarm_at.py $code"
if [ "${ADOPT:-0}" = 1 ]; then
  t0=nan; t1=nan
else
  t0=$(date +%s.%N)
  nice -n 10 $sa train --out "$tmp/run.mcap" "${steps[@]}" "${args[@]}" > "$tmp/train.log" 2>&1
  t1=$(date +%s.%N)
fi
nice -n 10 $sa report "$tmp/run.mcap" --out "$tmp/fig" --json > "$tmp/report.json"
rest=null
if [ "${REST:-0}" = 1 ]; then
  nice -n 10 $sa train --resume "$tmp/run.mcap" --at-step 1000 --steps 1100 --rest-s 3600 \
      --out "$tmp/rest.mcap" > "$tmp/rest.log" 2>&1
  nice -n 10 $sa report "$tmp/rest.mcap" --compare "$tmp/run.mcap" --out "$tmp/figrest" --json \
      > "$tmp/rest.json"
  rest=$(cat "$tmp/rest.json")
fi
python3 - "$variant" "$seed" "$t0" "$t1" "$tmp/report.json" "$rest" "${sets[*]:-}" > "$res.part" <<'PY'
import json, sys
variant, seed, t0, t1, rep, rest, sets = sys.argv[1:]
out = {"variant": variant, "seed": int(seed), "sets": sets.split() if sets else [],
       "train_wall_s": float(t1) - float(t0), "report": json.load(open(rep)),
       "rest": json.loads(rest)}
print(json.dumps(out, indent=1))
PY
mv "$res.part" "$res"
rm -rf "$tmp"
echo "done $res"
