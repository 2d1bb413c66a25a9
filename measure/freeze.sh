#!/usr/bin/env bash
# A frozen copy of the committed softarm_cli for measurement runs; prints its folder.
set -euo pipefail
cd "$(dirname "$0")/.."
sha=$(git rev-parse --short HEAD)
dir=${TMPDIR:-/tmp}/softarm-code-$sha
[ -d "$dir" ] || { mkdir -p "$dir.part" && git archive HEAD softarm_cli | tar -x -C "$dir.part" && mv "$dir.part" "$dir"; }
echo "$dir"
