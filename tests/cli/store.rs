//! The run store, sweeps and calibration through the real binary: runs are
//! written whole, listed, verified and repeated bit for bit; damage is
//! reported and kept out of calibration; a cancelled sweep resumes.

use crate::common::{dustcake, dustcake_in};
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// Two cheap points: 400 particles in a 6 d box pile about 10 d high, enough
/// for a core and for sigma_eff at 10 d.
const SWEEP: &str = r#"
name = "t"
diameters = ["10um"]
fields = ["1e6V/m", "5e5V/m"]
[scene]
particles = 400
box_side_diameters = 6.0
[scene.run]
settle_speed_fraction = 1e-2
"#;

fn sweep_into(dir: &Path, text: &str) -> crate::common::Run {
    std::fs::write(dir.join("sweep.toml"), text).expect("a temporary folder is writable");
    dustcake_in(Some(dir), &["sweep", "sweep.toml", "--data", "runs", "--quiet"])
}

fn list(dir: &Path) -> Vec<Value> {
    let out = dustcake_in(Some(dir), &["runs", "list", "--data", "runs", "--format", "json"]).ok();
    let json: Value = serde_json::from_str(&out).expect("runs list --format json is JSON");
    json.as_array().expect("an array of runs").clone()
}

#[test]
fn a_sweep_stores_runs_that_list_verify_rerun_identically_and_resume() {
    let dir = tempfile::tempdir().unwrap();
    let out = sweep_into(dir.path(), SWEEP).ok();
    assert!(out.contains("2 runs, 0 stored already, 2 to run"), "{out}");
    let runs = list(dir.path());
    assert_eq!(runs.len(), 2);
    for run in &runs {
        assert_eq!(run["status"], "settled", "{run}");
        assert!((run["diameter_m"].as_f64().unwrap() - 1e-5).abs() < 1e-18);
        let rho = run["packing_fraction"].as_f64().unwrap();
        assert!((0.3..0.7).contains(&rho), "a dense strong-field packing: {rho}");
        assert!(run["field_v_per_m"].as_f64().unwrap() >= 5e5);
        assert!(run["id"].as_str().unwrap().starts_with("t-d10um-E"));
    }
    // Everything stored: a second sweep runs nothing.
    let again = sweep_into(dir.path(), SWEEP).ok();
    assert!(again.contains("2 stored already, 0 to run"), "{again}");
    // The stored measurements derive again from the stored particles.
    let verified = dustcake_in(Some(dir.path()), &["runs", "verify", "--data", "runs"]).ok();
    assert!(verified.contains("2 of 2 runs verified"), "{verified}");
    // Same scene, seed and thread count: the same packing, bit for bit.
    let rerun = dustcake_in(
        Some(dir.path()),
        &["runs", "rerun", "t-d10um-E1e6-s1", "--data", "runs", "--quiet"],
    )
    .ok();
    assert!(rerun.contains("identical"), "{rerun}");
    let shown = dustcake_in(Some(dir.path()), &["runs", "show", "t-d10um-E1e6-s1", "--data", "runs"]).ok();
    assert!(
        shown.contains("sigma_eff / sigma_m") && shown.contains("cake depth") && shown.contains("list builds"),
        "{shown}"
    );
    // What the passes worked on, for a run that settled a packing: pairs
    // touched, and some particle-steps gathered their forces.
    let work = shown.lines().find(|l| l.starts_with("work")).unwrap_or_default();
    assert!(
        work.contains("listed pairs a step") && work.contains("% gathering pair forces"),
        "{shown}"
    );
    assert!(!work.contains(", 0 of them touching"), "{work}");
    // The same preset with another scene under the same ids is refused, not mixed in.
    let other =
        sweep_into(dir.path(), &SWEEP.replace("particles = 400", "particles = 420")).bad_input("different scene");
    assert!(other.contains("t-d10um-E"), "{other}");
    // Removing a run makes the sweep redo just that one.
    dustcake_in(Some(dir.path()), &["runs", "rm", "t-d10um-E5e5-s1", "--data", "runs"]).ok();
    let resumed = sweep_into(dir.path(), SWEEP).ok();
    assert!(resumed.contains("1 stored already, 1 to run"), "{resumed}");
}

#[test]
fn a_damaged_run_is_listed_fails_verification_and_is_skipped_by_calibration() {
    let dir = tempfile::tempdir().unwrap();
    sweep_into(dir.path(), SWEEP).ok();
    let particles = dir.path().join("runs/t-d10um-E1e6-s1/particles.csv.gz");
    let mut bytes = std::fs::read(&particles).unwrap();
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&particles, bytes).unwrap();
    std::fs::create_dir(dir.path().join("runs/.t-d10um-E1e6-s2.partial-1")).unwrap();
    let runs = list(dir.path());
    let damaged = runs.iter().find(|r| r["id"] == "t-d10um-E1e6-s1").unwrap();
    assert_eq!(damaged["status"], "damaged");
    assert!(
        damaged["skip_reason"]
            .as_str()
            .unwrap()
            .contains("changed since it was written")
    );
    let partial = runs.iter().find(|r| r["id"] == ".t-d10um-E1e6-s2.partial-1").unwrap();
    assert_eq!(partial["status"], "partial");
    let verify = dustcake_in(Some(dir.path()), &["runs", "verify", "--data", "runs"]);
    assert_eq!(verify.status, Some(1), "a failed verification is not a success");
    assert!(verify.stdout.contains("FAILED"), "{}", verify.stdout);
    // One usable run is fewer points than any relation has parameters: nothing is written.
    let calibrate = dustcake_in(Some(dir.path()), &["calibrate", "--data", "runs", "--format", "json"]);
    assert_eq!(calibrate.status, Some(1), "{}", calibrate.stderr);
    let json: Value = serde_json::from_str(&calibrate.stdout).unwrap();
    let skipped = json["skipped"].as_array().unwrap();
    assert_eq!(skipped.len(), 2, "{skipped:?}");
    assert!(
        json["relations"]["packing-fraction"]["error"]
            .as_str()
            .unwrap()
            .contains("1 data points but 5 parameters")
    );
    dustcake_in(Some(dir.path()), &["calibrate", "--data", "runs", "--out", "set.toml"])
        .bad_input("not writing 'set.toml'");
    assert!(!dir.path().join("set.toml").exists());
}

#[test]
fn a_cancelled_sweep_resumes_where_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let text = SWEEP.replace(
        "fields = [\"1e6V/m\", \"5e5V/m\"]",
        "fields = [\"1e6V/m\", \"5e5V/m\", \"2e5V/m\"]",
    );
    std::fs::write(dir.path().join("sweep.toml"), &text).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_dustcake"))
        .args(["sweep", "sweep.toml", "--data", "runs", "--quiet", "--jobs", "1"])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Stop it once the first run is stored.
    let start = Instant::now();
    while !dir.path().join("runs/t-d10um-E1e6-s1/run.toml").exists() {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the first run never finished"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(1), "a cancelled sweep is not a success");
    let runs = list(dir.path());
    assert!(
        runs.iter().all(|r| r["status"] != "partial"),
        "no half run left: {runs:?}"
    );
    let settled = runs.iter().filter(|r| r["status"] == "settled").count();
    assert!((1..3).contains(&settled), "{runs:?}");
    let resumed = sweep_into(dir.path(), &text).ok();
    assert!(resumed.contains(&format!("{settled} stored already")), "{resumed}");
    assert!(list(dir.path()).iter().all(|r| r["status"] == "settled"));
}

#[test]
fn an_imported_dump_is_a_run_marked_with_its_source() {
    let dir = tempfile::tempdir().unwrap();
    // A LIGGGHTS dump (z normal to the plate) of a simple cubic lattice, 12 layers of 5 x 5.
    let mut dump = String::from("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n300\nITEM: ATOMS id x y z radius\n");
    let d = 1e-5;
    let xi = 1e-3 * d;
    let a = d - xi;
    let mut id = 1;
    for l in 0..12 {
        for i in 0..5 {
            for k in 0..5 {
                dump.push_str(&format!(
                    "{id} {:e} {:e} {:e} {:e}\n",
                    (i as f64 + 0.5) * a,
                    (k as f64 + 0.5) * a,
                    0.5 * d + l as f64 * a,
                    0.5 * d
                ));
                id += 1;
            }
        }
    }
    std::fs::write(dir.path().join("bed.dump"), dump).unwrap();
    let side = format!("{:e},{:e}", 5.0 * a, 5.0 * a);
    let out = dustcake_in(
        Some(dir.path()),
        &[
            "runs", "import", "bed.dump", "--source", "liggghts", "--id", "lattice", "--box", &side, "--field",
            "1e5V/m", "--data", "runs",
        ],
    )
    .ok();
    assert!(out.contains("imported 300 particles"), "{out}");
    let runs = list(dir.path());
    assert_eq!(runs[0]["source"], "liggghts");
    assert_eq!(runs[0]["status"], "imported");
    // Eq. 2.54: a simple cubic lattice conducts sigma_m d_c / a, d_c = 2 sqrt(d xi / 4).
    let sigma = runs[0]["sigma_eff_10d_relative"].as_f64().unwrap();
    let dc = 2.0 * (0.25 * d * xi).sqrt();
    assert!((sigma / (dc / a) - 1.0).abs() < 1e-9, "{sigma}");
    assert!(
        dustcake_in(Some(dir.path()), &["runs", "rerun", "lattice", "--data", "runs"])
            .bad_input("no scene to repeat")
            .contains("liggghts")
    );
}

#[test]
fn the_shipped_runs_recalibrate_into_a_set_that_predict_loads() {
    let dir = tempfile::tempdir().unwrap();
    let set = dir.path().join("refit.toml");
    let svg = dir.path().join("plots");
    let out = dustcake(&[
        "calibrate",
        "--out",
        set.to_str().unwrap(),
        "--svg-dir",
        svg.to_str().unwrap(),
        "--format",
        "json",
    ])
    .ok();
    let json: Value = serde_json::from_str(&out).unwrap();
    for relation in [
        "packing-fraction",
        "coordination",
        "contact-diameter",
        "depth",
        "previous",
        "empirical",
        "modified",
    ] {
        let r = &json["relations"][relation];
        assert_eq!(r["converged"], true, "{relation}: {r}");
        assert!(r["r2"].as_f64().unwrap().is_finite() && r["rmse"].as_f64().unwrap() >= 0.0);
        assert!(r["thesis_r2"].as_f64().is_some() && r["parameters"].as_object().is_some_and(|p| !p.is_empty()));
        assert!(svg.join(format!("parity-{relation}.svg")).exists());
    }
    let text = std::fs::read_to_string(&set).unwrap();
    assert!(
        text.contains("dustcake calibrate on") && text.contains("calibration-d"),
        "provenance names the runs"
    );
    let predicted = dustcake(&[
        "predict",
        "--diameter",
        "10um",
        "--field",
        "1e5V/m",
        "--coefficients",
        set.to_str().unwrap(),
        "--format",
        "json",
    ])
    .ok();
    assert!(predicted.contains("refit"), "{predicted}");
}

/// Eq. 6.8 with the thesis coefficients (physics.md section 1), written out
/// here so that the check does not lean on the model under test.
fn eq_6_8_thesis(diameter_m: f64, field_v_per_m: f64) -> f64 {
    let shape = (0.140 * field_v_per_m.ln() - 2.307) * (-0.919 * (field_v_per_m * diameter_m).powf(0.306)).exp();
    0.619 * (1.0 + shape)
}

/// The packing fractions of a store's runs against Eq. 6.8 (thesis
/// coefficients): how many lie within 15 %, and the largest miss.
fn against_eq_6_8(store: &str) -> (usize, usize, f64) {
    let out = dustcake(&["calibrate", "--data", store, "--format", "json"]).ok();
    let json: Value = serde_json::from_str(&out).expect("calibrate --format json is JSON");
    let points = json["packing_fraction_against_eq_6_8"]
        .as_array()
        .expect("a list of points");
    let errors: Vec<f64> = points
        .iter()
        .map(|p| {
            let model = eq_6_8_thesis(
                p["diameter_m"].as_f64().expect("diameter_m"),
                p["field_v_per_m"].as_f64().expect("field_v_per_m"),
            );
            p["packing_fraction"].as_f64().expect("packing_fraction") / model - 1.0
        })
        .collect();
    let inside = errors.iter().filter(|e| e.abs() <= 0.15).count();
    (errors.len(), inside, errors.iter().fold(0.0f64, |m, e| m.max(e.abs())))
}

/// The issue's accuracy aim on the two shipped stores: the 40 scenes run with
/// the thesis's defaults (`data/runs`) miss Eq. 6.8's +-15 % at 14 of them,
/// in the weak-field corner; the same scenes rerun with the matched preset
/// (`data/runs-matched-to-eq-6-8`) meet it at all but (1 um, 5e4 V/m).
/// Every matched run settled, and all 40 are usable (the calibration takes
/// them all; `runs verify` checks their checksums, outside the suite).
#[test]
fn the_matched_store_meets_eq_6_8_where_the_defaults_miss() {
    let (n, inside, worst) = against_eq_6_8("data/runs");
    assert_eq!((n, inside), (40, 26), "defaults: largest miss {worst}");
    let (n, inside, worst) = against_eq_6_8("data/runs-matched-to-eq-6-8");
    assert_eq!((n, inside), (40, 39), "matched preset: largest miss {worst}");
    assert!(
        worst < 0.21,
        "matched preset: the one miss is (1 um, 5e4) at -20.3 %, got {worst}"
    );
    let listed = dustcake(&[
        "runs",
        "list",
        "--data",
        "data/runs-matched-to-eq-6-8",
        "--format",
        "json",
    ])
    .ok();
    let runs: Value = serde_json::from_str(&listed).unwrap();
    let runs = runs.as_array().unwrap();
    assert_eq!(runs.len(), 40);
    assert!(runs.iter().all(|r| r["status"] == "settled"), "{listed}");
}

#[test]
fn the_same_particles_stored_twice_are_used_once() {
    let dir = tempfile::tempdir().unwrap();
    sweep_into(dir.path(), SWEEP).ok();
    // A copy under another name: whole and valid, but the same packing.
    let runs = dir.path().join("runs");
    let copy = runs.join("copy-of-1e6");
    std::fs::create_dir(&copy).unwrap();
    for entry in std::fs::read_dir(runs.join("t-d10um-E1e6-s1")).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), copy.join(entry.file_name())).unwrap();
    }
    let manifest = std::fs::read_to_string(copy.join("run.toml")).unwrap();
    std::fs::write(
        copy.join("run.toml"),
        manifest.replacen("id = \"t-d10um-E1e6-s1\"", "id = \"copy-of-1e6\"", 1),
    )
    .unwrap();
    assert_eq!(list(dir.path()).len(), 3);
    let out = dustcake_in(Some(dir.path()), &["calibrate", "--data", "runs", "--format", "json"]);
    let json: Value = serde_json::from_str(&out.stdout).unwrap();
    let skipped = json["skipped"].as_array().unwrap();
    assert_eq!(skipped.len(), 1, "{skipped:?}");
    assert!(
        skipped[0]["reason"].as_str().unwrap().contains("duplicate of run"),
        "{skipped:?}"
    );
    assert_eq!(json["runs_used"].as_array().unwrap().len(), 2);
}
