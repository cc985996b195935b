#!/usr/bin/env bash
# dustcake against LIGGGHTS on the DEM benchmark scene (shared/bench/liggghts),
# same particles, time step and steps, van der Waals off, 2 threads / 2 ranks.
#   benches/dem_vs_liggghts.sh [N] [STEPS] [REPEATS]
# N is 3500 (box 20 d) or 28000 (box 40 d). Phases: `fall` from the random
# start (gen_init.py), `bed` on LIGGGHTS's settled packing (run.sh settle,
# done once and kept in target/dem-bench). Runs alternate (A B A B ...) as the
# bench README asks, and the median ratio is printed; also the cost of van
# der Waals (Ha = 6.5e-20 J) in dustcake on the same bed. THREADS=1 compares
# one dustcake thread with one LIGGGHTS rank (per-core speed; the goal is
# stated for 2). Each repeat runs dustcake twice, with its adaptive skin (the
# engine's default; at most the deck's 0.1 d) and with the deck's fixed skin
# of 0.1 d (--adaptive-skin off), against one LIGGGHTS run; both ratios are
# printed, the fixed one being the like-for-like scene.
# Needs: Debian's liggghts and openmpi-bin (run.sh setup), python3 with numpy.
set -euo pipefail
HERE=$(cd "$(dirname "$0")/.." && pwd)
BENCH=${BENCH:-$HERE/../shared/bench/liggghts}
N=${1:-3500}; STEPS=${2:-20000}; REPEATS=${3:-2}; THREADS=${THREADS:-2}
L=$([ "$N" = 28000 ] && echo 40 || echo 20)
export OUT=$HERE/target/dem-bench N STEPS
mkdir -p "$OUT"
command -v liggghts >/dev/null || bash "$BENCH/run.sh" setup
python3 -c "import numpy" 2>/dev/null || pip install -q numpy
cargo build --release --quiet --manifest-path "$HERE/Cargo.toml"
DUSTCAKE=$HERE/target/release/dustcake

to_csv() { awk -f "$HERE/benches/liggghts_to_csv.awk" "$1" > "$2"; }
[ -f "$OUT/init_n$N.data" ] || (cd "$OUT" && python3 "$BENCH/gen_init.py" "$N" "$L" 1 "init_n$N" >/dev/null)
to_csv "$OUT/init_n$N.data" "$OUT/init_n$N.csv"
if [ ! -f "$OUT/bed_n$N.data" ]; then
  echo "settling the bed in LIGGGHTS once (N=$N)..." >&2
  bash "$BENCH/run.sh" settle 2 >/dev/null
fi
to_csv "$OUT/bed_n$N.data" "$OUT/bed_n$N.csv"

dustcake_rate() { # phase hamaker [adaptive skin: on|off]
  local initial=$OUT/$1_n$N.csv; [ "$1" = fall ] && initial=$OUT/init_n$N.csv
  local dir; dir=$(mktemp -d "$OUT/run.XXXX"); rmdir "$dir"
  "$DUSTCAKE" dem run --preset "$HERE/presets/bench/liggghts-scene.toml" --particles "$N" --box-side "$L" \
    --initial "$initial" --hamaker "$2" --adaptive-skin "${3:-on}" --steps "$STEPS" --threads "$THREADS" \
    --quiet --out "$dir" >/dev/null || true
  awk -F' = ' '/^particle_steps_per_second/ {print $2}' "$dir/run.toml"; rm -rf "$dir"
}
liggghts_rate() { bash "$BENCH/run.sh" "$1" "$THREADS" | awk '{print $1}'; }
# CPU time the hypervisor gave to others while our vCPUs wanted it (steal, all
# vCPUs, in seconds): a shared host can take half of each core for an hour,
# and spinning workers (dustcake's barriers, MPI's polling) then wait on a
# descheduled peer. Each repeat's line shows what it lost.
steal_s() { awk '/^cpu / {printf "%.1f", $9 / 100}' /proc/stat; }

median() { printf "%s\n" "$@" | sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }
for phase in fall bed; do
  ratios=(); fixed_ratios=()
  for r in $(seq "$REPEATS"); do
    s0=$(steal_s); d=$(dustcake_rate "$phase" 0 on); f=$(dustcake_rate "$phase" 0 off); s1=$(steal_s)
    l=$(liggghts_rate "$phase"); s2=$(steal_s)
    ratios+=("$(awk -v d="$d" -v l="$l" 'BEGIN {print d / l}')")
    fixed_ratios+=("$(awk -v d="$f" -v l="$l" 'BEGIN {print d / l}')")
    printf "%-4s N=%-5s repeat %s: dustcake %.3e (fixed 0.1 d skin %.3e), LIGGGHTS %.3e particle-steps/s (%s thread/rank; steal %.1f s, %.1f s)\n" \
      "$phase" "$N" "$r" "$d" "$f" "$l" "$THREADS" "$(awk -v a="$s0" -v b="$s1" 'BEGIN {print b - a}')" "$(awk -v a="$s1" -v b="$s2" 'BEGIN {print b - a}')"
  done
  echo "$phase N=$N: median dustcake/LIGGGHTS = $(median "${ratios[@]}"), with the fixed 0.1 d skin $(median "${fixed_ratios[@]}") (goal >= 2)"
done
vdw=$(dustcake_rate bed 6.5e-20); novdw=$(dustcake_rate bed 0)
echo "bed N=$N in dustcake: van der Waals on $vdw, off $novdw particle-steps/s (cost $(awk -v a="$vdw" -v b="$novdw" 'BEGIN {printf "%.0f", 100 * (b / a - 1)}') %)"
