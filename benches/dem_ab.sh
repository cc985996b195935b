#!/usr/bin/env bash
# Two dustcake binaries on the DEM benchmark scene, interleaved (A B A B ...),
# 2 threads, van der Waals off; with LIGGGHTS=1 also run.sh's LIGGGHTS after
# each pair. For checking one change: the machine's speed drifts by 20-30 %
# within an hour, so only interleaved runs compare.
#   benches/dem_ab.sh BINARY_A BINARY_B PHASE STEPS REPEATS   (PHASE fall or bed)
# N=3500 by default (N=28000 for the larger box). Needs the inputs that
# benches/dem_vs_liggghts.sh prepares in target/dem-bench.
set -euo pipefail
HERE=$(cd "$(dirname "$0")/.." && pwd)
A=$1; B=$2; PHASE=$3; STEPS=$4; REPEATS=${5:-4}
N=${N:-3500}; L=$([ "$N" = 28000 ] && echo 40 || echo 20)
DATA=$HERE/target/dem-bench
initial=$DATA/bed_n$N.csv; [ "$PHASE" = fall ] && initial=$DATA/init_n$N.csv
[ -f "$initial" ] || { echo "no $initial: run benches/dem_vs_liggghts.sh $N first" >&2; exit 1; }
rate() {
  local dir; dir=$(mktemp -d); rmdir "$dir"
  "$1" dem run --preset "$HERE/presets/bench/liggghts-scene.toml" --particles "$N" --box-side "$L" \
    --initial "$initial" --hamaker 0 --steps "$STEPS" --threads 2 --quiet --out "$dir" >/dev/null 2>&1 || true
  awk -F' = ' '/^particle_steps_per_second/ {printf "%.4g", $2}' "$dir/run.toml"; rm -rf "$dir"
}
for r in $(seq "$REPEATS"); do
  line="$PHASE N=$N $STEPS steps, repeat $r: A $(rate "$A"), B $(rate "$B")"
  if [ "${LIGGGHTS:-0}" = 1 ]; then
    line="$line, LIGGGHTS $(N=$N STEPS=$STEPS OUT=$DATA bash "$HERE/../shared/bench/liggghts/run.sh" "$PHASE" 2 | awk '{print $1}')"
  fi
  echo "$line particle-steps/s"
done
