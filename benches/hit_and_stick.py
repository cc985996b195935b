#!/usr/bin/env python3
"""The hit-and-stick limit of the DEM against ballistic deposition (issue 5).

  python3 benches/hit_and_stick.py        (about a minute; needs numpy and a release build)

At 1e4 V/m the van der Waals force at contact is 6.5e3 (d = 100 um) to 6.5e5
(d = 1 um) times the field force q E, and the stored runs come out with a
mean coordination of 2.0-2.3: every particle sticks where it first touches.
That limit has an answer that needs no DEM: ballistic deposition (BD), in which
each sphere moves on a straight line along -y and stops at its first contact
with the plate or the deposit. This script builds BD packings with an
independent geometric algorithm (below, about 20 lines) and analyses them with
`dustcake analyze`, the same core and contact rule as the stored DEM runs:

1. BD from the DEM's own start: the lateral positions of the scene's initial
   cloud (`dem run --steps 1`, a first step moves a particle by 1e-14 d),
   arriving in order of height. Without drag every particle of the cloud has
   the same acceleration, so the cloud falls rigidly and this is the
   deposition the DEM performs if nothing but first contact matters.
2. BD with independent uniform arrivals (the textbook process; Lubachevsky,
   Privman and Roy 1993 report a bulk solid fraction of about 0.15 and z = 2).
3. BD from the DEM's start at other initial solid fractions (d = 1 um scene,
   `--solid-fraction`): how much of the hit-and-stick packing the start sets.

The results go to data/validation/hit-and-stick.md.
"""
import gzip
import json
import os
import subprocess
import sys
import tempfile
import tomllib

import numpy as np

from weak_field_sensitivity import scene_preset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "dustcake")
RUNS = os.path.join(ROOT, "data", "runs")
OUT = os.path.join(ROOT, "data", "validation", "hit-and-stick.md")
DIAMETERS_UM = [1, 2, 5, 10, 20, 50, 100]
START_FRACTIONS = [0.005, 0.02, 0.04, 0.0814, 0.15]


def ballistic_deposition(lateral, side, radius):
    """Equal spheres of `radius` dropped in order at lateral (x, z) positions
    onto y = 0 in a periodic square of `side`; each stops where it first
    touches the plate or a deposited sphere. Returns centres (n, 3)."""
    centres = np.zeros((len(lateral), 3))
    reach = (2.0 * radius) ** 2
    for k, (x, z) in enumerate(lateral):
        height = radius
        if k:
            dx = centres[:k, 0] - x
            dz = centres[:k, 2] - z
            dx -= side * np.round(dx / side)
            dz -= side * np.round(dz / side)
            lateral_sq = dx * dx + dz * dz
            under = lateral_sq < reach
            if under.any():
                # Touching sphere j from above: centre at y_j + sqrt((2R)^2 - r_lat^2).
                height = max(height, float((centres[:k, 1][under] + np.sqrt(reach - lateral_sq[under])).max()))
        centres[k] = (x, height, z)
    return centres


def write_particles(path, centres, radius):
    with open(path, "w") as f:
        f.write("x,y,z,radius\n")
        for x, y, z in centres:
            f.write(f"{x:.12e},{y:.12e},{z:.12e},{radius:.12e}\n")


def analyse(args):
    out = subprocess.run([BIN, "analyze", "--format", "json", *args], check=True, capture_output=True, text=True)
    structure = json.loads(out.stdout)
    return structure["packing_fraction"], structure["coordination_number"], structure["height_m"]


def deposit_from_start(preset, scratch, name, side, extra=()):
    """BD of the DEM's initial cloud for `preset`: lateral positions in order of height."""
    start = os.path.join(scratch, f"start-{name}")
    subprocess.run([BIN, "dem", "run", "--preset", preset, *extra, "--steps", "1", "--quiet", "--out", start], check=True, capture_output=True)
    cloud = np.loadtxt(gzip.open(os.path.join(start, "particles.csv.gz"), "rt"), delimiter=",", skiprows=1)
    radius = cloud[0, 4]
    order = np.argsort(cloud[:, 2])
    centres = ballistic_deposition(cloud[order][:, [1, 3]], side, radius)
    path = os.path.join(scratch, f"bd-{name}.csv")
    write_particles(path, centres, radius)
    return analyse(["--particles", path, "--box", f"{side},{side}"])


def main():
    if not os.path.exists(BIN):
        sys.exit(f"{BIN} is missing: run `cargo build --release` first")
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for d_um in DIAMETERS_UM:
            run = os.path.join(RUNS, f"calibration-d{d_um}um-E1e4-s1")
            with open(os.path.join(run, "run.toml"), "rb") as f:
                stored = tomllib.load(f)
            scene = stored["scene"]
            side = stored["box_x_m"]
            preset = os.path.join(scratch, f"scene{d_um}.toml")
            # The stored run's scene, as a preset: the same start as the DEM run.
            scene_preset(run, preset)
            bd = deposit_from_start(preset, scratch, f"{d_um}um", side)
            dem = analyse([run])
            rows.append((d_um, scene["seed"], dem, bd))
            print(f"d = {d_um} um: DEM {dem[0]:.4f}, BD from its start {bd[0]:.4f}", file=sys.stderr)
        starts = []
        preset = os.path.join(scratch, "scene1.toml")
        for fraction in START_FRACTIONS:
            starts.append((fraction, deposit_from_start(preset, scratch, f"start{fraction}", 15e-6, ("--solid-fraction", str(fraction)))))
        uniform = []
        side, radius = 15e-6, 0.5e-6
        for seed in (1, 2, 3, 4, 5):
            rng = np.random.default_rng(seed)
            centres = ballistic_deposition(rng.uniform(0.0, side, (3500, 2)), side, radius)
            path = os.path.join(scratch, f"uniform{seed}.csv")
            write_particles(path, centres, radius)
            uniform.append((seed, analyse(["--particles", path, "--box", f"{side},{side}"])))
    with open(OUT, "w") as f:
        f.write("# The hit-and-stick limit: DEM against ballistic deposition\n\n")
        f.write("Made by `python3 benches/hit_and_stick.py` (numpy, and a release build for `dem run --steps 1` and `analyze`).\n")
        f.write("Every packing is analysed by `dustcake analyze` (core: 2 d left out at the plate and below the top; contact within 1.01 (Ri + Rj)).\n\n")
        f.write("## The stored 1e4 V/m runs against BD from the same start\n\n")
        f.write("| d | seed | DEM rho | DEM z | DEM height | BD rho | BD z | BD height | DEM - BD |\n|---|---|---|---|---|---|---|---|---|\n")
        for d_um, seed, dem, bd in rows:
            f.write(
                f"| {d_um} um | {seed} | {dem[0]:.4f} | {dem[1]:.3f} | {dem[2] / (d_um * 1e-6):.1f} d | "
                f"{bd[0]:.4f} | {bd[1]:.3f} | {bd[2] / (d_um * 1e-6):.1f} d | {100 * (dem[0] / bd[0] - 1):+.1f} % |\n"
            )
        f.write("\n## BD with independent uniform arrivals (N = 3500, box 15 d)\n\n")
        f.write("| seed | rho | z | height |\n|---|---|---|---|\n")
        for seed, (rho, z, height) in uniform:
            f.write(f"| {seed} | {rho:.4f} | {z:.3f} | {height / 1e-6:.1f} d |\n")
        mean = sum(u[1][0] for u in uniform) / len(uniform)
        f.write(f"\nMean over the seeds: rho = {mean:.4f}.\n")
        f.write("\n## BD from the DEM's start at other initial solid fractions (d = 1 um scene, seed 1)\n\n")
        f.write("| initial solid fraction | rho | z | height |\n|---|---|---|---|\n")
        for fraction, (rho, z, height) in starts:
            f.write(f"| {fraction} | {rho:.4f} | {z:.3f} | {height / 1e-6:.1f} d |\n")
    print(f"wrote {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
