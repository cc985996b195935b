#!/usr/bin/env python3
"""Would neighbour lists with per-particle reference paths last longer in the
benchmark fall's young deposit than the common-drift list does?

A list stays valid while every particle stays within its allowance of its
reference path; a pair is listed if the two reference paths come within
contact plus both allowances before the horizon H. Three rules are measured on
snapshots of one run (particles.csv after FIRST, FIRST + 20, ... steps):

  mid drift   today's rule: every particle referenced to the mid-range y
              velocity at the build, the skin shared (half-skin 0.05 d);
  own paths   free particles (touching nothing) on their own ballistic path
              (own velocity, the drive's acceleration), touching ones at rest
              (or moving on at their velocity); allowances a_free, a_dep;
  landers     as own paths, but a free particle whose path meets something
              or the plate within H gets the allowance of its whole travel.

For each rule: steps until the first particle leaves its allowance (the
list's lifetime; snapshots 20 steps apart) and the listed pairs at the build.

Snapshots (about 2 minutes on 2 cores), then the analysis:
  for s in $(seq 49000 20 50000); do target/release/dustcake dem run \
    --preset presets/bench/liggghts-scene.toml --particles 3500 --box-side 20 \
    --initial target/dem-bench/init_n3500.csv --hamaker 0 --steps $s \
    --threads 1 --quiet --out /tmp/snaps/s$s; done
  python3 benches/fall_list_references.py /tmp/snaps 49000 50000
"""
import re
import sys

import numpy as np

root, first, last = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
steps = list(range(first, last + 1, 20))


def load(s):
    p = np.genfromtxt(f"{root}/s{s}/particles.csv.gz", delimiter=",", names=True)
    p = p[np.argsort(p["id"])]
    return np.stack([p["x"], p["y"], p["z"]], 1), np.stack([p["vx"], p["vy"], p["vz"]], 1), p["radius"]


record = open(f"{root}/s{first}/run.toml").read()
box_x = float(re.search(r"box_x_m = ([0-9.e+-]+)", record).group(1))
box_z = float(re.search(r"box_z_m = ([0-9.e+-]+)", record).group(1))
dt = 8.635853e-8  # the deck's time step (0.2 of the Rayleigh time)
snaps = [load(s) for s in steps]
X = np.array([s[0] for s in snaps])
V = np.array([s[1] for s in snaps])
radius = snaps[0][2]
R = radius[0]
d = 2 * R
n = len(radius)
T = (np.array(steps) - first) * dt


def minimum_image(delta):
    delta = delta.copy()
    delta[..., 0] -= box_x * np.round(delta[..., 0] / box_x)
    delta[..., 2] -= box_z * np.round(delta[..., 2] / box_z)
    return delta


x0, v0 = X[0], V[0]
separation = minimum_image(x0[None, :, :] - x0[:, None, :])  # x_j - x_i
distance = np.sqrt((separation**2).sum(-1))
np.fill_diagonal(distance, np.inf)
touching = (distance < 2 * R).any(1) | (x0[:, 1] < R * 1.0001)
free = ~touching
values, counts = np.unique(v0[free, 1], return_counts=True)
common_vy = values[np.argmax(counts)]
k = np.where(free & (v0[:, 1] == common_vy))[0][0]
drive = (V[-1, k, 1] - V[0, k, 1]) / (T[-1])
displacement = minimum_image(X - x0[None])
print(f"after {first} steps: {touching.sum()} touching (or on the plate), {free.sum()} free, "
      f"{counts.max()} of them at the common vy {common_vy:.4f} m/s; drive {drive:.3f} m/s^2")


def lifetime(deviation, allowance, horizon):
    past = (deviation > allowance[None, :]).any(1)
    if not past.any():
        return min(horizon, 10**9), "none"
    at = int(np.argmax(past))
    who = int(np.argmax(deviation[at] > allowance))
    return min(steps[at] - first, horizon), ("touching" if touching[who] else "free")


mid = 0.5 * (v0[:, 1].min() + v0[:, 1].max())
deviation = np.sqrt(((displacement - np.stack([0 * T, mid * T, 0 * T], 1)[:, None, :]) ** 2).sum(-1))
life, who = lifetime(deviation, np.full(n, 0.05 * d), 10**9)
print(f"mid drift ({mid:.4f} m/s), skin 0.1 d: lifetime {life} steps (first past: {who}), "
      f"listed {int((distance < 2 * R + 0.1 * d).sum() // 2)}")

acceleration = np.zeros((n, 3))
acceleration[free, 1] = drive
for rule in ["own paths", "landers"]:
    for horizon in [100, 200, 400]:
        reference_v = v0.copy()
        reference_v[touching] = 0.0
        path = reference_v[None] * T[:, None, None] + 0.5 * acceleration[None] * T[:, None, None] ** 2
        deviation = np.sqrt(((displacement - path) ** 2).sum(-1))
        closest = np.full((n, n), np.inf)
        for t in np.linspace(0, horizon * dt, 41):
            relative = separation + (reference_v[None] - reference_v[:, None]) * t + \
                0.5 * (acceleration[None] - acceleration[:, None]) * t * t
            closest = np.minimum(closest, np.sqrt((minimum_image(relative) ** 2).sum(-1)))
        np.fill_diagonal(closest, np.inf)
        lowest = x0[:, 1] + np.minimum(0, reference_v[:, 1] * horizon * dt + 0.5 * acceleration[:, 1] * (horizon * dt) ** 2)
        for a_dep in [0.01, 0.02, 0.03, 0.05]:
            for a_free in [0.005, 0.01]:
                allowance = np.where(touching, a_dep * d, a_free * d)
                landers = 0
                if rule == "landers":
                    meets = (closest < 2 * R + 2 * a_free * d).any(1) | (lowest - R < a_free * d)
                    lander = free & meets
                    landers = int(lander.sum())
                    travel = (np.linalg.norm(reference_v, axis=1) + abs(drive) * horizon * dt) * horizon * dt
                    allowance = np.where(lander, travel + a_dep * d, allowance)
                life, who = lifetime(deviation, allowance, horizon)
                listed = int((closest < 2 * R + allowance[:, None] + allowance[None, :]).sum() // 2)
                print(f"{rule}, H {horizon}: a_dep {a_dep} d, a_free {a_free} d: lifetime {life} steps "
                      f"(first past: {who}), listed {listed}" + (f", landers {landers}" if rule == "landers" else ""))
