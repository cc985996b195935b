#!/usr/bin/env bash
# Where the benchmark fall's ratio to LIGGGHTS comes from: the cloud's first
# steps against the young deposit's later ones.
#   benches/dem_fall_split.sh [N] [FIRST] [STEPS] [REPEATS]
# Each repeat runs LIGGGHTS and dustcake (2 ranks / 2 threads, van der Waals
# off, the adaptive skin) for FIRST steps and for STEPS steps from the same
# random start, alternating the codes; the window FIRST..STEPS costs the
# difference of the two runs' loop times. Prints each repeat's times and the
# median ratios LIGGGHTS time / dustcake time for the first part, the window
# and the whole. Needs what benches/dem_vs_liggghts.sh needs (Debian's liggghts
# and openmpi-bin, python3 with numpy); makes the random start as it does.
set -euo pipefail
HERE=$(cd "$(dirname "$0")/.." && pwd)
BENCH=${BENCH:-$HERE/../shared/bench/liggghts}
N=${1:-3500}; FIRST=${2:-30000}; STEPS=${3:-50000}; REPEATS=${4:-5}; THREADS=${THREADS:-2}
L=$([ "$N" = 28000 ] && echo 40 || echo 20)
OUT=$HERE/target/dem-bench
mkdir -p "$OUT"
command -v liggghts >/dev/null || bash "$BENCH/run.sh" setup
[ -f "$OUT/init_n$N.data" ] || (cd "$OUT" && python3 "$BENCH/gen_init.py" "$N" "$L" 1 "init_n$N" >/dev/null)
awk -f "$HERE/benches/liggghts_to_csv.awk" "$OUT/init_n$N.data" > "$OUT/init_n$N.csv"
cargo build --release --quiet --manifest-path "$HERE/Cargo.toml"
DUSTCAKE=$HERE/target/release/dustcake
dustcake_s() { # steps -> loop seconds
  local dir; dir=$(mktemp -d "$OUT/run.XXXX"); rmdir "$dir"
  "$DUSTCAKE" dem run --preset "$HERE/presets/bench/liggghts-scene.toml" --particles "$N" --box-side "$L" \
    --initial "$OUT/init_n$N.csv" --hamaker 0 --steps "$1" --threads "$THREADS" --quiet --out "$dir" >/dev/null 2>&1 || true
  # A fall of a fixed step count ends "steps-done" and writes its record; no
  # record means the run failed, and a ratio without it would be made up.
  [ -f "$dir/run.toml" ] || { echo "dustcake's run of $1 steps wrote no run.toml" >&2; exit 1; }
  awk -F' = ' -v n="$N" -v s="$1" '/^particle_steps_per_second/ {printf "%.4f", n * s / $2}' "$dir/run.toml"; rm -rf "$dir"
}
liggghts_s() { # steps -> loop seconds
  (cd "$OUT" && STEPS=$1 N=$N OUT=$OUT bash "$BENCH/run.sh" fall "$THREADS" >/dev/null)
  awk '/^Loop time of/ {s += $4} END {printf "%.4f", s}' "$OUT/fall_n$N.log"
}
median() { printf "%s\n" "$@" | sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }
first=(); window=(); whole=()
for r in $(seq "$REPEATS"); do
  if (( r % 2 )); then l1=$(liggghts_s "$FIRST"); d1=$(dustcake_s "$FIRST"); l2=$(liggghts_s "$STEPS"); d2=$(dustcake_s "$STEPS")
  else d1=$(dustcake_s "$FIRST"); l1=$(liggghts_s "$FIRST"); d2=$(dustcake_s "$STEPS"); l2=$(liggghts_s "$STEPS"); fi
  f=$(awk -v l="$l1" -v d="$d1" 'BEGIN {printf "%.3f", l / d}')
  w=$(awk -v l1="$l1" -v d1="$d1" -v l2="$l2" -v d2="$d2" 'BEGIN {printf "%.3f", (l2 - l1) / (d2 - d1)}')
  a=$(awk -v l="$l2" -v d="$d2" 'BEGIN {printf "%.3f", l / d}')
  first+=("$f"); window+=("$w"); whole+=("$a")
  echo "repeat $r: steps 0-$FIRST LIGGGHTS $l1 s dustcake $d1 s (x$f); steps 0-$STEPS LIGGGHTS $l2 s dustcake $d2 s (x$a); window $FIRST-$STEPS x$w"
done
echo "fall N=$N, $THREADS threads/ranks: median LIGGGHTS/dustcake time, steps 0-$FIRST x$(median "${first[@]}"), steps $FIRST-$STEPS x$(median "${window[@]}"), steps 0-$STEPS x$(median "${whole[@]}")"
