#!/usr/bin/env python3
"""Every stored calibration scene (data/runs, 40 runs) rerun with the two
changes of presets/dem/matched-to-eq-6-8.toml, gathered as a second run store,
and the reduced models refitted to it (issue 5: should the preset's two
changes become the defaults?).

  python3 benches/matched_preset_store.py     (about 25 min on 2 cores from nothing; resumable)

The reruns share their folders with benches/weak_field_sensitivity.py
(target/validation-runs/weak-field, same names), so scenes that script already
ran are not run again. The store is data/runs-matched-to-eq-6-8 (copies of
those folders, committed); `dustcake calibrate --data` refits every relation to
it and to data/runs. The results go to data/validation/matched-preset-store.md.
"""
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import weak_field_sensitivity as wfs  # noqa: E402  (shared run, preset and analysis helpers)
from dem_validation import eq_6_9  # noqa: E402  (Eq. 6.9 with the thesis coefficients)

LABEL = "rolling friction 0.005, field cut-off 5 %"
PRESET = os.path.join(wfs.ROOT, "presets", "dem", "matched-to-eq-6-8.toml")
STORE = os.path.join(wfs.ROOT, "data", "runs-matched-to-eq-6-8")
OUT = os.path.join(wfs.ROOT, "data", "validation", "matched-preset-store.md")


def preset_changes():
    """The preset's [material] values, as `dem run` flags (the preset is the reference)."""
    with open(PRESET, "rb") as f:
        material = tomllib.load(f)["material"]
    assert set(material) == {"rolling_friction", "vdw_field_cutoff_fraction"}, material
    return ["--rolling-friction", str(material["rolling_friction"]), "--vdw-field-cutoff-fraction", str(material["vdw_field_cutoff_fraction"])]


def calibrate(store):
    out = subprocess.run([wfs.BIN, "calibrate", "--data", store, "--format", "json"], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def stats(errors):
    rms = (sum(e * e for e in errors) / len(errors)) ** 0.5
    return max(abs(e) for e in errors), rms, sum(abs(e) <= 0.15 for e in errors)


def main():
    if not os.path.exists(wfs.BIN):
        sys.exit(f"{wfs.BIN} is missing: run `cargo build --release` first")
    extra = preset_changes()
    os.makedirs(wfs.RUNS, exist_ok=True)
    os.makedirs(STORE, exist_ok=True)
    stored_runs = sorted(n for n in os.listdir(wfs.STORE) if os.path.isfile(os.path.join(wfs.STORE, n, "run.toml")))
    rows = []
    for stored in stored_runs:
        stored_folder = os.path.join(wfs.STORE, stored)
        name = stored + "-" + LABEL.replace(",", "").replace(" ", "-").replace("%", "pc")
        folder = os.path.join(wfs.RUNS, name)
        if not os.path.isdir(folder):
            preset = os.path.join(wfs.RUNS, stored + ".toml")
            wfs.scene_preset(stored_folder, preset)
            start = time.time()
            # Exit status 1 is a run that ended without settling (written, and says so).
            status = subprocess.run([wfs.BIN, "dem", "run", "--quiet", "--threads", "2", "--preset", preset, *extra, "--out", folder]).returncode
            if status not in (0, 1) or not os.path.isdir(folder):
                sys.exit(f"{name}: dem run failed with status {status}")
            print(f"{name}: {time.time() - start:.0f} s", file=sys.stderr)
        copy = os.path.join(STORE, name)
        if not os.path.isdir(copy):
            shutil.copytree(folder, copy)
        base, run = wfs.load(stored_folder), wfs.load(folder)
        rows.append((stored, base, wfs.analyse(stored_folder), run, wfs.analyse(folder)))

    fits = {"defaults (data/runs)": calibrate(wfs.STORE), "matched preset": calibrate(STORE)}
    with open(OUT, "w") as f:
        f.write("# The 40 stored calibration scenes with the matched preset's two changes\n\n")
        f.write("Made by `python3 benches/matched_preset_store.py`. Each stored scene (data/runs, thesis defaults) rerun with\n")
        f.write(f"`{' '.join(extra)}` (presets/dem/matched-to-eq-6-8.toml), same seed and start.\n")
        f.write("rho: core packing fraction and z: mean coordination (`dustcake analyze`); Eq. 6.8 and Eq. 6.9 (at the measured rho)\n")
        f.write("with the thesis coefficients.\n\n")
        f.write("| scene | defaults rho | error | preset status | steps | wall [s] | preset rho | Eq. 6.8 | error | z | Eq. 6.9 at rho | error |\n")
        f.write("|---|---|---|---|---|---|---|---|---|---|---|---|\n")
        rows.sort(key=lambda r: (r[1]["scene"]["field"]["field_v_per_m"], r[1]["scene"]["sizes"]["diameter_m"], r[0]))
        base_errors, preset_errors, z_errors, unsettled = [], [], [], []
        for stored, base, (rho_b, _), run, (rho, z) in rows:
            scene = run["scene"]
            model = wfs.eq_6_8(scene["sizes"]["diameter_m"], scene["field"]["field_v_per_m"])
            e_b, e_p, e_z = rho_b / model - 1, rho / model - 1, z / eq_6_9(rho) - 1
            base_errors.append(e_b)
            preset_errors.append(e_p)
            z_errors.append(e_z)
            if run["status"] != "settled":
                unsettled.append(stored)
            f.write(
                f"| {stored.removeprefix('calibration-')} | {rho_b:.4f} | {100 * e_b:+.1f} % | {run['status']} | {run['steps']} | "
                f"{run['wall_time_s']:.0f} | {rho:.4f} | {model:.4f} | {100 * e_p:+.1f} % | {z:.3f} | {eq_6_9(rho):.3f} | {100 * e_z:+.1f} % |\n"
            )
        f.write("\n## Summary against Eq. 6.8 (thesis coefficients)\n\n")
        f.write("| runs | scenes | largest miss | root mean square | within +-15 % |\n|---|---|---|---|---|\n")
        for label, errors in (("defaults", base_errors), ("matched preset", preset_errors)):
            worst, rms, inside = stats(errors)
            f.write(f"| {label} | {len(errors)} | {100 * worst:.1f} % | {100 * rms:.1f} % | {inside} of {len(errors)} |\n")
        worst, rms, inside = stats(z_errors)
        f.write(f"\nCoordination of the preset's runs against Eq. 6.9: largest miss {100 * worst:.1f} %, root mean square {100 * rms:.1f} %.\n")
        f.write(f"Preset runs not settled: {', '.join(unsettled) if unsettled else 'none'}.\n")
        f.write("\n## Reduced models refitted to each store (`dustcake calibrate --data DIR --format json`)\n\n")
        f.write("R2 of the refit and of the thesis coefficients on the same runs (in the fit's space: logarithms for the\n")
        f.write("conductivity and contact-diameter relations); each parameter as refitted value (thesis value).\n\n")
        f.write("| relation | equation | store | points | converged | R2 refit | R2 thesis | max error refit | parameters |\n")
        f.write("|---|---|---|---|---|---|---|---|---|\n")
        for relation in fits["matched preset"]["relations"]:
            for store, fit in fits.items():
                r = fit["relations"][relation]
                r2, r2_thesis = (r["r2_log"], r["thesis_r2_log"]) if r["space"] == "log" else (r["r2"], r["thesis_r2"])
                params = ", ".join(f"{k} = {p['value']:.4g} ({p['thesis']:.4g})" for k, p in r["parameters"].items())
                f.write(
                    f"| {relation} | {r['equation']} | {store} | {r['points']} | {r['converged']} | {r2:.4f} | {r2_thesis:.4f} | "
                    f"{100 * r['max_relative_error']:.1f} % | {params} |\n"
                )
    print(f"wrote {OUT}", file=sys.stderr)


if __name__ == "__main__":
    main()
