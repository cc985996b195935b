#!/usr/bin/env python3
"""How the weak-field corner of the cohesive grid depends on choices the
thesis does not state (issue 5): the van der Waals cut-off, the
coefficient of restitution, the rolling friction's load and coefficient, and
the start. Each variant reruns a stored calibration scene
(data/runs) with one value changed; the stored run is the baseline.

  python3 benches/weak_field_sensitivity.py     (about 2.5 h on 2 cores from nothing; the rows record each run's wall time)

Runs are kept in target/validation-runs/weak-field, so an interrupted pass
resumes. The results go to data/validation/weak-field-sensitivity.md.
"""
import json
import math
import os
import subprocess
import sys
import time
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "dustcake")
STORE = os.path.join(ROOT, "data", "runs")
RUNS = os.path.join(ROOT, "target", "validation-runs", "weak-field")
OUT = os.path.join(ROOT, "data", "validation", "weak-field-sensitivity.md")
EPS0 = 8.854e-12

GRID = [f"calibration-d{d}-E{e}-s1" for e in ("1e6", "1e5", "1e4") for d in ("1um", "10um", "100um")]
# (stored run, label of the change, extra dem-run arguments)
VARIANTS = (
    [("calibration-d1um-E1e4-s1", f"cut-off fraction {f}", ["--vdw-cutoff-fraction", f]) for f in ("1e-4", "1e-5", "1e-6")]
    + [("calibration-d1um-E1e5-s1", "cut-off fraction 1e-5", ["--vdw-cutoff-fraction", "1e-5"])]
    + [("calibration-d100um-E1e4-s1", "cut-off fraction 1e-5", ["--vdw-cutoff-fraction", "1e-5"])]
    + [(run, "restitution 0.9", ["--restitution", "0.9"]) for run in ("calibration-d100um-E1e4-s1", "calibration-d1um-E1e5-s1", "calibration-d10um-E1e5-s1")]
    + [(run, "field cut-off 5 %", ["--vdw-field-cutoff-fraction", "0.05"]) for run in GRID]
    + [("calibration-d1um-E1e4-s1", "field cut-off 1 %", ["--vdw-field-cutoff-fraction", "0.01"])]
    + [("calibration-d1um-E1e5-s1", "rolling friction 0", ["--rolling-friction", "0"])]
    + [("calibration-d1um-E1e5-s1", "initial solid fraction 0.02", ["--solid-fraction", "0.02"])]
    + [(run, "rolling load net", ["--rolling-load", "net"]) for run in GRID]
    + [("calibration-d1um-E1e5-s1", f"rolling friction {mu}", ["--rolling-friction", mu]) for mu in ("0.01", "0.005")]
    + [(run, "rolling friction 0.005", ["--rolling-friction", "0.005"]) for run in GRID if run != "calibration-d1um-E1e5-s1"]
    + [
        (run, "rolling friction 0.005, field cut-off 5 %", ["--rolling-friction", "0.005", "--vdw-field-cutoff-fraction", "0.05"])
        for run in GRID
        if run != "calibration-d1um-E1e4-s1"
    ]
    + [(run, "minimum separation 2 nm", ["--min-separation", "2nm"]) for run in GRID]
    + [("calibration-d1um-E1e4-s1", "rolling friction 0.005, field cut-off 1 %", ["--rolling-friction", "0.005", "--vdw-field-cutoff-fraction", "0.01"])]
    + [("calibration-d1um-E1e4-s1", "rolling friction 0.005, field cut-off 5 %", ["--rolling-friction", "0.005", "--vdw-field-cutoff-fraction", "0.05"])]
    # The same two changes on the stored second seeds: is the match a seed's luck?
    + [
        (run, "rolling friction 0.005, field cut-off 5 %", ["--rolling-friction", "0.005", "--vdw-field-cutoff-fraction", "0.05"])
        for run in (
            "calibration-d1um-E1e5-s2",
            "calibration-d10um-E1e4-s2",
            "calibration-d10um-E1e5-s2",
            "calibration-d100um-E1e5-s2",
            "calibration-d10um-E1e6-s2",
        )
    ]
    # And off the 3 x 3 grid: the intermediate fields, and 2 and 5 um at 1e5 V/m.
    + [
        (run, "rolling friction 0.005, field cut-off 5 %", ["--rolling-friction", "0.005", "--vdw-field-cutoff-fraction", "0.05"])
        for run in [f"calibration-d{d}-E{e}-s1" for e in ("5e5", "5e4") for d in ("1um", "10um", "100um")]
        + ["calibration-d2um-E1e5-s1", "calibration-d5um-E1e5-s1"]
    ]
)


def load(folder):
    with open(os.path.join(folder, "run.toml"), "rb") as f:
        return tomllib.load(f)


def scene_preset(stored_folder, path):
    """The stored run's [scene] tables as a preset file."""
    with open(os.path.join(stored_folder, "run.toml")) as f:
        text = f.read()
    with open(path, "w") as f:
        f.write(text[text.index("\n[scene]\n") :].replace("\n[scene]\n", "\n").replace("[scene.", "["))


def analyse(folder):
    out = subprocess.run([BIN, "analyze", "--format", "json", folder], check=True, capture_output=True, text=True)
    structure = json.loads(out.stdout)
    return structure["packing_fraction"], structure["coordination_number"]


def vdw_spheres(hamaker, ri, rj, h):
    """Eq. 2.7, the magnitude of the attraction between two spheres at surface gap h."""
    a = h * h + 2.0 * ri * h + 2.0 * rj * h
    return hamaker / 6.0 * 64.0 * ri**3 * rj**3 * (h + ri + rj) / (a * a * (a + 4.0 * ri * rj) ** 2)


def gap_for_force(hamaker, radius, force, start):
    """Where Eq. 2.7 falls to `force`, by bisection (an independent copy of the rule)."""
    if force <= 0.0 or vdw_spheres(hamaker, radius, radius, start) <= force:
        return start
    near, far = start, 2.0 * start
    while vdw_spheres(hamaker, radius, radius, far) > force:
        near, far = far, 2.0 * far
    for _ in range(200):
        middle = math.sqrt(near * far)
        if vdw_spheres(hamaker, radius, radius, middle) > force:
            near = middle
        else:
            far = middle
    return far


def cutoff_ratio(scene):
    """The cut-off gap, and the van der Waals force there over the field force q E."""
    material = scene["material"]
    radius = scene["sizes"]["diameter_m"] / 2.0
    field = scene["field"]["field_v_per_m"]
    kp = material["dielectric_constant"]
    field_force = 4.0 * math.pi * EPS0 * (2.0 * (kp - 1.0) / (kp + 2.0) + 1.0) * radius**2 * field * field
    gap = material["minimum_separation_m"] / math.sqrt(material["vdw_cutoff_fraction"])
    gap = gap_for_force(material["hamaker_j"], radius, material.get("vdw_field_cutoff_fraction", 0.0) * field_force, gap)
    return gap, vdw_spheres(material["hamaker_j"], radius, radius, gap) / field_force


def eq_6_8(d, e):
    """Eq. 6.8 with the thesis coefficients (physics.md section 1)."""
    phi = 1.0 + (0.140 * math.log(e) - 2.307) * math.exp(-0.919 * (e * d) ** 0.306)
    return 0.619 * phi


def main():
    if not os.path.exists(BIN):
        sys.exit(f"{BIN} is missing: run `cargo build --release` first")
    os.makedirs(RUNS, exist_ok=True)
    rows = []
    baselines = []
    for stored, label, extra in VARIANTS:
        stored_folder = os.path.join(STORE, stored)
        base = load(stored_folder)
        if stored not in baselines:
            baselines.append(stored)
            rows.append((stored, "none: the stored run", base, analyse(stored_folder)))
        if extra[:1] == ["--vdw-field-cutoff-fraction"] and len(extra) == 2:
            scene = json.loads(json.dumps(base["scene"]))
            scene["material"]["vdw_field_cutoff_fraction"] = float(extra[extra.index("--vdw-field-cutoff-fraction") + 1])
            if cutoff_ratio(scene)[0] == cutoff_ratio(base["scene"])[0]:
                # The contact rule already reaches further: the same run.
                rows.append((stored, label + " (the stored run's cut-off: not rerun)", base, analyse(stored_folder)))
                continue
        name = stored + "-" + label.replace(",", "").replace(" ", "-").replace("%", "pc")
        folder = os.path.join(RUNS, name)
        if not os.path.isdir(folder):
            preset = os.path.join(RUNS, stored + ".toml")
            scene_preset(stored_folder, preset)
            start = time.time()
            # Exit status 1 is a run that ended without settling (its folder is
            # written and says so); anything else is a failure.
            status = subprocess.run([BIN, "dem", "run", "--quiet", "--threads", "2", "--preset", preset, *extra, "--out", folder]).returncode
            if status not in (0, 1) or not os.path.isdir(folder):
                sys.exit(f"{name}: dem run failed with status {status}")
            print(f"{name}: {time.time() - start:.0f} s", file=sys.stderr)
        rows.append((stored, label, load(folder), analyse(folder)))
    with open(OUT, "w") as f:
        f.write("# The weak-field corner: sensitivity to the van der Waals cut-off, the restitution, rolling friction and the start\n\n")
        f.write("Made by `python3 benches/weak_field_sensitivity.py` (each variant reruns a stored calibration scene with one value changed;\n")
        f.write("the DEM's bits do not depend on the thread count, so runs made on 1 thread are the same runs).\n")
        f.write("Analysed by `dustcake analyze` (core packing fraction rho, mean coordination z). Eq. 6.8 with the thesis coefficients.\n")
        f.write("`cut-off fraction f`: the gap where the near-contact law has fallen to f of its value at h_min = 1 nm (default 1e-2: 10 nm).\n")
        f.write("`field cut-off 5 %`: also out to where Eq. 2.7 has fallen to 5 % of the field force q E (`--vdw-field-cutoff-fraction 0.05`).\n")
        f.write("`F_vdw/qE at cut-off`: the force left out at the cut-off gap, over the field force on the particle.\n\n")
        f.write("| scene | change | status | steps | wall [s] | threads | cut-off gap | F_vdw/qE at cut-off | rho | Eq. 6.8 | error | z |\n")
        f.write("|---|---|---|---|---|---|---|---|---|---|---|---|\n")
        # Grouped by scene: field, then diameter; the stored run first.
        rows.sort(key=lambda row: (row[2]["scene"]["field"]["field_v_per_m"], row[2]["scene"]["sizes"]["diameter_m"]))
        for stored, label, run, (rho, z) in rows:
            gap, ratio = cutoff_ratio(run["scene"])
            model = eq_6_8(run["scene"]["sizes"]["diameter_m"], run["scene"]["field"]["field_v_per_m"])
            f.write(
                f"| {stored.removeprefix('calibration-').removesuffix('-s1')} | {label} | {run['status']} | {run['steps']} | "
                f"{run['wall_time_s']:.0f} | {run['threads']} | {gap * 1e9:.0f} nm | {ratio:.3g} | {rho:.4f} | "
                f"{model:.4f} | {100 * (rho / model - 1):+.1f} % | {z:.3f} |\n"
            )
    print(f"wrote {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
