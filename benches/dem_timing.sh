#!/usr/bin/env bash
# Where the DEM's wall time goes on the benchmark scene: runs the free flight,
# the fall and the bed at N (default 3500) on 1 and 2 threads and prints each run's [timing]
# (run.toml) beside its wall time. Needs the inputs benches/dem_vs_liggghts.sh
# prepares in target/dem-bench, and a release build.
#   bash benches/dem_timing.sh
# data/bench/dem-timing.txt holds the sessions' records of its output and of
# every lever tried; add to it by hand rather than redirecting over it.
set -euo pipefail
HERE=$(cd "$(dirname "$0")/.." && pwd)
BIN=${BIN:-$HERE/target/release/dustcake}
N=${N:-3500}; L=$([ "$N" = 28000 ] && echo 40 || echo 20)
DATA=$HERE/target/dem-bench
echo "# dustcake $("$BIN" --version | awk '{print $2}') ($(git -C "$HERE" rev-parse --short HEAD)), $(date -u +%Y-%m-%dT%H:%MZ), $(nproc) cores"
echo "# bash benches/dem_timing.sh; benchmark scene, van der Waals off; passes and waits in worker-seconds"
printf '%-5s %6s %7s %3s %8s %12s %8s %8s %8s %8s %8s\n' phase N steps thr wall_s p-steps/s build_s setup_s pair_ws part_ws wait_ws
# `free` is the fall's first 6000 steps: pure free flight, nothing has reached the plate yet.
for phase in free fall bed; do
  initial=$DATA/bed_n$N.csv; steps=10000
  [ "$phase" = fall ] && { initial=$DATA/init_n$N.csv; steps=50000; }
  [ "$phase" = free ] && { initial=$DATA/init_n$N.csv; steps=6000; }
  for threads in 1 2; do
    dir=$(mktemp -d); rmdir "$dir"
    "$BIN" dem run --preset "$HERE/presets/bench/liggghts-scene.toml" --particles "$N" --box-side "$L" \
      --initial "$initial" --hamaker 0 --steps "$steps" --threads "$threads" --quiet --out "$dir" >/dev/null
    awk -F' = ' -v phase="$phase" -v n="$N" -v steps="$steps" -v thr="$threads" '
      /^\[/ {section=$0}
      section=="" && $1=="wall_time_s" {wall=$2}
      section=="" && $1=="particle_steps_per_second" {rate=$2}
      section=="[timing]" {t[$1]=$2}
      END {printf "%-5s %6d %7d %3d %8.3f %12.4g %8.3f %8.3f %8.3f %8.3f %8.3f\n", phase, n, steps, thr, wall, rate,
           t["neighbour_build_s"], t["segment_setup_s"], t["pair_pass_worker_s"], t["particle_pass_worker_s"], t["barrier_wait_worker_s"]}' \
      "$dir/run.toml"
    rm -rf "$dir"
  done
done
