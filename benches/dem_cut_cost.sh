#!/usr/bin/env bash
# What the cut between the two workers' slabs costs the benchmark bed.
#   benches/dem_cut_cost.sh [STEPS] [REPEATS]
# Runs the settled bench bed (N = 3500) and a gapped copy of it on 1 and on 2
# threads, alternating, and prints each run's rate and its pair- and
# particle-pass worker seconds. The gapped copy leaves out every particle
# within 1.5 d of z = 0 and z = 10 d, where the two workers' slot ranges meet
# (slots go by z slab first and the split balances the workers' cost, so
# near there), so that no pair crosses between them: what the passes cost
# more on two threads than on one on the whole bed, and not on the gapped
# one, is the cut's. The host's noise can hide it: in the thirty-second
# session three sets disagreed, so compare several repeats. Needs target/dem-bench/bed_n3500.csv, which
# benches/dem_vs_liggghts.sh 3500 makes. Results: data/bench/dem-timing.txt
# (thirty-second session).
set -euo pipefail
HERE=$(cd "$(dirname "$0")/.." && pwd)
STEPS=${1:-5000}; REPEATS=${2:-3}
OUT=$HERE/target/dem-bench
BED=$OUT/bed_n3500.csv
[ -f "$BED" ] || { echo "no $BED: run benches/dem_vs_liggghts.sh 3500 first" >&2; exit 1; }
GAPPED=$OUT/bed_n3500_gapped.csv
python3 - "$BED" "$GAPPED" <<'EOF'
import csv, sys
d = 10e-6
side = 20 * d
rows = list(csv.reader(open(sys.argv[1])))
z = rows[0].index("z")
def away_from_the_cuts(row):
    h = float(row[z]) % side
    return min(h, side - h) >= 1.5 * d and abs(h - side / 2) >= 1.5 * d
with open(sys.argv[2], "w", newline="") as f:
    csv.writer(f).writerows([rows[0]] + [r for r in rows[1:] if away_from_the_cuts(r)])
EOF
GAPPED_N=$(($(wc -l < "$GAPPED") - 1))
cargo build --release --quiet --manifest-path "$HERE/Cargo.toml"
run() { # initial particles threads
  local dir; dir=$(mktemp -d "$OUT/run.XXXX"); rmdir "$dir"
  "$HERE/target/release/dustcake" dem run --preset "$HERE/presets/bench/liggghts-scene.toml" --particles "$2" \
    --box-side 20 --initial "$1" --hamaker 0 --steps "$STEPS" --threads "$3" --quiet --out "$dir" >/dev/null 2>&1 || true
  [ -f "$dir/run.toml" ] || { echo "the run wrote no run.toml" >&2; rm -rf "$dir"; exit 1; }
  grep -q '^status = "steps-done"' "$dir/run.toml" || { echo "the run did not finish its steps" >&2; rm -rf "$dir"; exit 1; }
  awk -F' = ' '/^particle_steps_per_second/ {r = $2} /^pair_pass_worker_s/ {p = $2} /^particle_pass_worker_s/ {q = $2}
    END {printf "%.4g particle-steps/s, pair pass %.3f worker-s, particle pass %.3f worker-s\n", r, p, q}' "$dir/run.toml"
  rm -rf "$dir"
}
for r in $(seq "$REPEATS"); do
  for threads in 1 2; do
    # An assignment, so that a failed run stops the script (set -e).
    whole=$(run "$BED" 3500 "$threads")
    echo "whole bed (3500), $threads thread(s): $whole"
    gapped=$(run "$GAPPED" "$GAPPED_N" "$threads")
    echo "gapped bed ($GAPPED_N), $threads thread(s): $gapped"
  done
done
