#!/usr/bin/env python3
"""The 3 x 3 cohesive grid (d in 1, 10, 100 um; E in 1e4, 1e5, 1e6 V/m) rerun
with a patched DEM, for readings of the thesis that are not worth an option
because the runs refute them (issue 5). The stored calibration runs
(data/runs) give each scene and the baseline.

  python3 benches/patched_grid.py benches/patches/charge-eq-3-6-as-printed.diff   (about 3 min on 2 cores)

The patch is applied to a worktree of HEAD in target/patched/NAME/src and
built into target/patched/NAME/target; runs are kept in
target/patched/NAME/runs, so an interrupted pass resumes. The unpatched
release binary analyses every run. The table goes to
data/validation/patched-NAME.md.
"""
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from weak_field_sensitivity import BIN, GRID, ROOT, STORE, analyse, eq_6_8, load, scene_preset  # noqa: E402


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    patch = os.path.abspath(sys.argv[1])
    name = os.path.basename(patch).removesuffix(".diff")
    work = os.path.join(ROOT, "target", "patched", name)
    source, target, runs = (os.path.join(work, part) for part in ("src", "target", "runs"))
    if not os.path.exists(BIN):
        sys.exit(f"{BIN} is missing: run `cargo build --release` first")
    commit = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], check=True, capture_output=True, text=True).stdout.strip()
    if not os.path.isdir(source):
        subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", source, "HEAD"], check=True)
        subprocess.run(["git", "-C", source, "apply", patch], check=True)
    subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=source, env={**os.environ, "CARGO_TARGET_DIR": target}, check=True)
    patched = os.path.join(target, "release", "dustcake")
    base_commit = subprocess.run(["git", "-C", source, "rev-parse", "--short", "HEAD"], check=True, capture_output=True, text=True).stdout.strip()
    os.makedirs(runs, exist_ok=True)
    rows = []
    for stored in GRID:
        stored_folder = os.path.join(STORE, stored)
        folder = os.path.join(runs, stored)
        if not os.path.isdir(folder):
            preset = os.path.join(runs, stored + ".toml")
            scene_preset(stored_folder, preset)
            start = time.time()
            status = subprocess.run([patched, "dem", "run", "--quiet", "--threads", "2", "--preset", preset, "--out", folder]).returncode
            # Exit status 1 is a run that ended without settling (written, and says so).
            if status not in (0, 1) or not os.path.isdir(folder):
                sys.exit(f"{stored}: dem run failed with status {status}")
            print(f"{stored}: {time.time() - start:.0f} s", file=sys.stderr)
        rows.append((stored, load(stored_folder), analyse(stored_folder), load(folder), analyse(folder)))
    out = os.path.join(ROOT, "data", "validation", f"patched-{name}.md")
    with open(out, "w") as f:
        f.write(f"# The cohesive grid with `benches/patches/{name}.diff`\n\n")
        f.write(f"Made by `python3 benches/patched_grid.py benches/patches/{name}.diff` (patch on {base_commit}; table written at {commit}).\n")
        f.write("Each stored calibration scene rerun with the patched build; analysed by the unpatched `dustcake analyze`\n")
        f.write("(core packing fraction rho, mean coordination z); Eq. 6.8 with the thesis coefficients.\n\n")
        f.write("| scene | Eq. 6.8 | stored rho | error | stored z | patched status | steps | wall [s] | patched rho | error | patched z |\n")
        f.write("|---|---|---|---|---|---|---|---|---|---|---|\n")
        for stored, base, (rho_base, z_base), run, (rho, z) in rows:
            model = eq_6_8(run["scene"]["sizes"]["diameter_m"], run["scene"]["field"]["field_v_per_m"])
            f.write(
                f"| {stored.removeprefix('calibration-').removesuffix('-s1')} | {model:.4f} | {rho_base:.4f} | "
                f"{100 * (rho_base / model - 1):+.1f} % | {z_base:.3f} | {run['status']} | {run['steps']} | "
                f"{run['wall_time_s']:.0f} | {rho:.4f} | {100 * (rho / model - 1):+.1f} % | {z:.3f} |\n"
            )
    print(f"wrote {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
