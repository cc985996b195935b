#!/usr/bin/env python3
"""DEM validation (issue 5): runs dustcake's own commands and writes the
results to data/validation/dem-validation.md. Runs are kept in
target/validation-runs, so an interrupted validation resumes.

  python3 benches/dem_validation.py [--only noncohesive|cohesive|elliptical]

1. Non-cohesive limit: the LIGGGHTS benchmark scene (Ha = 0, d = 10 um,
   E = 1e5 V/m, N = 3500, box 20 d) settled by dustcake from gen_init.py's
   start, against LIGGGHTS's settled bed (both analysed by dustcake analyze,
   so the core and contact rule are the same) and the bench README's figures.
2. Cohesive: d in {1, 10, 100} um x E in {1e4, 1e5, 1e6} V/m at the thesis's
   defaults (N = 3500, box 15 d, Ha = 6.5e-20 J): packing fraction against
   Eq. 6.8 and coordination against Eq. 6.9 (thesis coefficients).
3. Non-uniform: an elliptical field (k = 0.4, aspect 2, peak 1e6 V/m, floor
   5 %), in the default scene and in a 30 d box of 14000 particles (about 4
   min): the correlation of local field with local packing fraction and
   height over columns of the plate, and the packing fraction of Section
   4.3.4's probe spheres by local field against Eq. 6.8.
"""
import csv
import gzip
import json
import math
import os
import signal
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "dustcake")
RUNS = os.path.join(ROOT, "target", "validation-runs")
OUT = os.path.join(ROOT, "data", "validation")
BENCH = os.path.join(ROOT, "target", "dem-bench")


def sh(*args):
    return subprocess.run(args, check=True, capture_output=True, text=True).stdout


WALL_CAP = float(os.environ.get("WALL_CAP_S", "600"))


def run(name, *args):
    """dem run into RUNS/name unless it is there. A run past WALL_CAP_S
    (default 600 s) gets Ctrl-C and is recorded as cancelled."""
    folder = os.path.join(RUNS, name)
    if not os.path.isdir(folder):
        start = time.time()
        child = subprocess.Popen([BIN, "dem", "run", "--quiet", "--out", folder, *args])
        try:
            child.wait(timeout=WALL_CAP)
        except subprocess.TimeoutExpired:
            child.send_signal(signal.SIGINT)
            child.wait()
        print(f"{name}: {time.time() - start:.0f} s", file=sys.stderr)
    return folder


def record(folder):
    if not os.path.exists(os.path.join(folder, "run.toml")):
        sys.exit(f"{folder} has no run.toml: the run did not start (see its error above)")
    values = {}
    for line in open(os.path.join(folder, "run.toml")):
        if line.startswith("["):
            break
        if " = " in line:
            key, value = line.split(" = ", 1)
            values[key.strip()] = value.strip().strip('"')
    return values


def analyze(*args):
    return json.loads(sh(BIN, "analyze", *args, "--format", "json"))


def eq_6_9(rho):
    z0, m, n = 2.056, 156.609, 52.802
    return z0 * (1 + m * rho**4) / (1 + n * rho**4)


def predict(d, e):
    return json.loads(sh(BIN, "predict", "--diameter", d, "--field", e, "--format", "json"))


def particles_by_id(folder):
    """id -> (x, y, z) of a run folder's particles.csv.gz."""
    with gzip.open(os.path.join(folder, "particles.csv.gz"), "rt") as f:
        return {int(r["id"]): (float(r["x"]), float(r["y"]), float(r["z"])) for r in csv.DictReader(f)}


def elliptical_field(x, z, side, k=0.4, aspect=2.0, floor=0.05, peak=1e6):
    """Table 4.2's ellipse with the corner quarters (as src/dem local_field)."""
    a, b = k * side, k * side / aspect

    def shape(dx, dz):
        return max(1.0 - dx * dx / (a * a) - dz * dz / (b * b), 0.0)

    centre = shape(x - side / 2, z - side / 2)
    corner = shape(x if x < side / 2 else x - side, z if z < side / 2 else z - side)
    return peak * max(centre, corner, floor)


def main():
    only = sys.argv[2] if len(sys.argv) > 2 and sys.argv[1] == "--only" else None
    os.makedirs(RUNS, exist_ok=True)
    os.makedirs(OUT, exist_ok=True)
    subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
    lines = [
        "# DEM validation",
        "",
        f"Made by `python3 benches/dem_validation.py` on {time.strftime('%Y-%m-%d')}, 2 cores, dustcake "
        + sh(BIN, "--version").split()[-1] + ".",
        "",
    ]
    if only in (None, "noncohesive"):
        lines += ["## Non-cohesive limit against LIGGGHTS", ""]
        init = os.path.join(BENCH, "init_n3500.csv")
        args = ["--preset", os.path.join(ROOT, "presets/bench/liggghts-scene.toml")]
        if os.path.exists(init):
            args += ["--initial", init]
        folder = run("noncohesive-n3500", *args)
        r = record(folder)
        mine = analyze(folder)
        lines += [
            "| packing | status | steps | packing fraction | coordination |",
            "|---|---|---|---|---|",
            f"| dustcake | {r['status']} | {r['steps']} | {mine['packing_fraction']:.4f} | {mine['coordination_number']:.3f} |",
        ]
        bed = os.path.join(BENCH, "bed_n3500.csv")
        if os.path.exists(bed):
            theirs = analyze("--particles", bed, "--box", "200um,200um")
            lines.append(
                f"| LIGGGHTS 3.8.0 bed, analysed by dustcake | settled | - | {theirs['packing_fraction']:.4f} | {theirs['coordination_number']:.3f} |"
            )
        lines += ["| LIGGGHTS, bench README | settled | about 148,000 | 0.613 | 5.93 |", ""]
    if only in (None, "cohesive"):
        lines += [
            "## Cohesive grid against Eqs. 6.8 and 6.9 (thesis coefficients)",
            "",
            "Eq. 6.9 is evaluated at the measured packing fraction (it relates z to rho).",
            "",
            "Runs past the wall cap (WALL_CAP_S) were cancelled; their packing is analysed as it stood.",
            "",
            "| d | E [V/m] | status | steps | wall [s] | rho | Eq. 6.8 | error | z | Eq. 6.9 at rho | error |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for e in ["1e6", "1e5", "1e4"]:
            for d in ["1um", "10um", "100um"]:
                folder = run(f"cohesive-d{d}-E{e}", "--diameter", d, "--field", e + "V/m")
                r = record(folder)
                try:
                    mine = analyze(folder)
                except subprocess.CalledProcessError as error:
                    lines.append(f"| {d} | {e} | {r['status']} | {r['steps']} | - | analysis failed: {error.stderr.strip()} |")
                    continue
                model = predict(d, e + "V/m")
                rho, z = mine["packing_fraction"], mine["coordination_number"]
                rho_model, z_model = model["packing_fraction"], eq_6_9(rho)
                lines.append(
                    f"| {d} | {e} | {r['status']} | {r['steps']} | {float(r['wall_time_s']):.0f} | {rho:.4f} | {rho_model:.4f} | "
                    f"{100 * (rho / rho_model - 1):+.1f} % | {z:.3f} | {z_model:.3f} | {100 * (z / z_model - 1):+.1f} % |"
                )
        lines.append("")
    if only in (None, "elliptical"):
        lines += [
            "## Non-uniform (elliptical) field",
            "",
            "Table 4.2's ellipse (k = 0.4, aspect 2, 1e6 V/m at the centres, floor 5 %), d = 10 um. Two local measures:",
            "columns of the plate (5 x 5; a column's core runs from 2 d above the plate to 2 d below its highest particle,",
            "so a column that straddles a slope counts the void above the low side), and Section 4.3.4's probe spheres of",
            "radius 20 um (2 d), kept 1 d clear of the plate and of the lowest surface near them, binned by the local field",
            "against Eq. 6.8 at each bin's mean field (thesis coefficients; the thesis's Fig. 4.10 draws the same line).",
            "",
        ]
        scenes = [
            ("elliptical-d10um-E1e6", "the default scene: N = 3500, box 15 d", []),
            ("elliptical-d10um-E1e6-n14000-box30", "N = 14000, box 30 d", ["--particles", "14000", "--box-side", "30"]),
        ]
        uniform = os.path.join(ROOT, "data", "runs", "calibration-d10um-E5e4-s1")
        if os.path.isdir(uniform):
            lines += [
                f"For comparison, the stored uniform-field run at (10 um, 5e4 V/m), `data/runs/calibration-d10um-E5e4-s1`, "
                f"has a core packing fraction of {analyze(uniform)['packing_fraction']:.4f} (Eq. 6.8 there: "
                f"{predict('10um', '5e4V/m')['packing_fraction']:.4f}).",
                "",
            ]
        for name, label, extra in scenes:
            scene_args = [
                "--diameter", "10um", "--field", "1e6V/m", "--field-shape", "elliptical",
                "--arrangement", "0.4", "--aspect", "2", *extra,
            ]
            folder = run(name, *scene_args)
            r = record(folder)
            mine = analyze(folder, "--cells", "5")
            local = mine["local"]
            spheres = local["spheres"]
            lines += [
                f"### {label}",
                "",
                f"Status {r['status']} after {r['steps']} steps ({float(r['wall_time_s']):.0f} s on 2 threads).",
                "",
                f"- Columns: the correlation of the local field with the local packing fraction is "
                f"{local['field_packing_correlation']:.3f}, and with the local height {local['field_height_correlation']:.3f} "
                "(Chapter 4: dense and thin where the field is strong, so positive and negative).",
                f"- Probe spheres: {len(spheres['packing_fraction'])} probes; the correlation of the local field with "
                f"their packing fraction is {spheres['field_packing_correlation']:.3f}.",
                "",
                "| field [V/m] | probes | mean field [V/m] | packing fraction | Eq. 6.8 at the mean field | error |",
                "|---|---|---|---|---|---|",
            ]
            for b in spheres["by_field"]:
                phi, sd = b["packing_fraction"]
                model = b["eq_6_8"].get("Ok")
                shown = f"{model:.4f} | {100 * (phi / model - 1):+.1f} %" if model is not None else f"none ({b['eq_6_8'].get('Err')}) | -"
                lines.append(
                    f"| {b['field_v_per_m'][0]:.3g} to {b['field_v_per_m'][1]:.3g} | {b['probes']} | {b['mean_field_v_per_m']:.3g} | "
                    f"{phi:.4f} +- {sd:.4f} | {shown} |"
                )
            lines.append("")
            # The weakest bin by height: where in the deposit its probes stand.
            weakest = spheres["by_field"][0]
            low, high = weakest["field_v_per_m"]
            levels = {}
            for c, f, phi in zip(spheres["centres_m"], spheres["field_v_per_m"], spheres["packing_fraction"]):
                if low <= f <= high:
                    levels.setdefault(round(c[1] / mine["median_diameter_m"]), []).append(phi)
            lines += [
                f"The weakest bin's probes by height (centre above the plate, in d): "
                + ", ".join(f"{y} d {sum(v) / len(v):.3f} ({len(v)})" for y, v in sorted(levels.items()))
                + ".",
                "",
            ]
            # Where the weak field's particles came from: the same scene after one step is its start.
            start = particles_by_id(run(name + "-start", *scene_args, "--steps", "1"))
            end = particles_by_id(folder)
            side = float(r["box_x_m"])
            d_m = mine["median_diameter_m"]
            strong = 0.2 * 1e6
            layers = []
            for low_d, high_d in [(0, 6), (6, 12), (12, 1e9)]:
                ids = [
                    i
                    for i, (x, y, z) in end.items()
                    if elliptical_field(x, z, side) < high and low_d <= y / d_m < high_d
                ]
                came = sum(1 for i in ids if elliptical_field(start[i][0], start[i][2], side) >= strong)
                span = f"{low_d}-{high_d} d" if high_d < 1e9 else f"{low_d} d and up"
                layers.append(f"{span}: {len(ids)} particles, {100 * came / max(len(ids), 1):.0f} % from over the strong field")
            lines += [
                f"Where the weakest bin's particles (field below {high:.3g} V/m) started, by their final height: "
                + "; ".join(layers)
                + f" (\"strong\": {strong:.3g} V/m or more at the start's x, z).",
                "",
            ]
    path = os.path.join(OUT, "dem-validation.md" if only is None else f"dem-validation-{only}.md")
    open(path, "w").write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
