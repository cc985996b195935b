//! `dustcake dem run` through the real binary: the run folder, its files,
//! cancellation and refusals.

use crate::common::{dustcake_in, rel};
use std::process::Command;
use std::time::{Duration, Instant};

fn read(path: &std::path::Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// A gzip-compressed file of a run, decompressed.
fn read_gz(path: &std::path::Path) -> String {
    use std::io::Read;
    let mut text = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .read_to_string(&mut text)
        .expect("a whole gzip file");
    text
}

/// `dustcake dem run ARGS --quiet --out run` in `dir`.
fn dem_run(dir: &std::path::Path, args: &[&str]) -> crate::common::Run {
    let mut argv = vec!["dem", "run"];
    argv.extend_from_slice(args);
    argv.extend(["--quiet", "--out", "run"]);
    dustcake_in(Some(dir), &argv)
}

#[test]
fn a_fixed_step_run_writes_the_documented_folder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dem_run(
        dir.path(),
        &[
            "--particles",
            "80",
            "--field",
            "1e6V/m",
            "--steps",
            "300",
            "--threads",
            "2",
        ],
    )
    .ok();
    assert!(out.contains("steps-done") && out.contains("particle-steps/s"), "{out}");
    let run = dir.path().join("run");
    let record: toml::Value = toml::from_str(&read(&run.join("run.toml"))).unwrap();
    assert_eq!(record["status"].as_str(), Some("steps-done"));
    assert_eq!(record["steps"].as_integer(), Some(300));
    assert_eq!(record["schema"].as_integer(), Some(2));
    assert_eq!(record["source"].as_str(), Some("dustcake"));
    assert_eq!(record["seed"].as_integer(), Some(1));
    assert!(record["particle_steps_per_second"].as_float().unwrap() > 0.0);
    // Box side 15 d = 150 um by default.
    assert!(rel(record["box_x_m"].as_float().unwrap(), 1.5e-4) < 1e-12);
    assert!(rel(record["box_z_m"].as_float().unwrap(), 1.5e-4) < 1e-12);
    assert!(record["code_version"].as_str().is_some() && record["wall_time_s"].as_float().is_some());
    assert_eq!(record["scene"]["particles"].as_integer(), Some(80));
    // 80 particles are too few for a second worker (one per 256 at most):
    // the record and the summary name the one that ran, not the two asked
    // for, and the CPU time is that one worker's.
    assert_eq!(record["threads"].as_integer(), Some(1));
    assert!(out.contains("on 1 thread of the 2 asked for"), "{out}");
    assert_eq!(record["cpu_time_s"].as_float(), record["wall_time_s"].as_float());
    // Where the wall time went: each phase in seconds (passes summed over the workers).
    for key in [
        "neighbour_build_s",
        "segment_setup_s",
        "pair_pass_worker_s",
        "particle_pass_worker_s",
        "barrier_wait_worker_s",
    ] {
        let value = record["timing"][key].as_float().unwrap_or(-1.0);
        assert!(value >= 0.0, "timing.{key} = {value}");
    }
    assert!(record["timing"]["particle_pass_worker_s"].as_float().unwrap() > 0.0);
    // What the passes worked on: counts of pair-steps and particle-steps.
    let count = |key: &str| record["timing"][key].as_integer().unwrap_or(-1);
    assert!(count("touching_pair_steps") >= 0 && count("touching_pair_steps") <= count("listed_pair_steps"));
    let particle_steps = 80 * record["steps"].as_integer().unwrap();
    assert!(count("free_particle_steps") >= 0 && count("gathered_particle_steps") >= 0);
    assert!(count("free_particle_steps") + count("gathered_particle_steps") <= particle_steps);
    let particles = read_gz(&run.join("particles.csv.gz"));
    assert_eq!(particles.lines().next(), Some("id,x,y,z,radius,vx,vy,vz"));
    assert_eq!(particles.lines().count(), 81);
    assert_eq!(
        read_gz(&run.join("contacts.csv.gz")).lines().next(),
        Some("i,j,overlap_m,normal_force_n,tangential_force_n")
    );
    assert!(read_gz(&run.join("history.csv.gz")).starts_with("time_s,kinetic_energy_j,max_speed_m_per_s,deposited"));
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(leftovers.len(), 1, "nothing but the run folder: {leftovers:?}");
}

/// The shipped preset that matches Eq. 6.8 (data/validation/README.md,
/// point 8) changes exactly two values of the thesis's scene, and the
/// command line still sets d and E over it.
#[test]
fn the_preset_matched_to_eq_6_8_changes_two_values_of_the_thesis_scene() {
    let dir = tempfile::tempdir().unwrap();
    let preset = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("presets/dem/matched-to-eq-6-8.toml");
    let out = dustcake_in(
        Some(dir.path()),
        &[
            "dem",
            "run",
            "--preset",
            preset.to_str().unwrap(),
            "--diameter",
            "1um",
            "--field",
            "1e4V/m",
            "--particles",
            "60",
            "--steps",
            "20",
            "--quiet",
            "--out",
            "run",
        ],
    )
    .ok();
    assert!(out.contains("steps-done"), "{out}");
    let record: toml::Value = toml::from_str(&read(&dir.path().join("run").join("run.toml"))).unwrap();
    let scene = &record["scene"];
    let material = &scene["material"];
    assert_eq!(material["rolling_friction"].as_float(), Some(0.005));
    assert_eq!(material["vdw_field_cutoff_fraction"].as_float(), Some(0.05));
    // The rest is Table 3.2's, as the default scene has it.
    assert_eq!(material["rolling_load"].as_str(), Some("contact"));
    assert_eq!(material["sliding_friction"].as_float(), Some(0.4));
    assert_eq!(material["restitution"].as_float(), Some(0.5));
    assert_eq!(material["hamaker_j"].as_float(), Some(6.5e-20));
    assert_eq!(material["minimum_separation_m"].as_float(), Some(1e-9));
    assert_eq!(scene["sizes"]["diameter_m"].as_float(), Some(1e-6));
    assert_eq!(scene["field"]["field_v_per_m"].as_float(), Some(1e4));
}

#[test]
fn the_same_seed_reruns_bit_identically_and_the_initial_file_is_used() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["a", "b"] {
        dustcake_in(
            Some(dir.path()),
            &[
                "dem",
                "run",
                "--particles",
                "60",
                "--steps",
                "200",
                "--quiet",
                "--out",
                name,
            ],
        )
        .ok();
    }
    assert_eq!(
        read_gz(&dir.path().join("a/particles.csv.gz")),
        read_gz(&dir.path().join("b/particles.csv.gz"))
    );
    // Two particles from a file, at rest: exactly them.
    std::fs::write(
        dir.path().join("two.csv"),
        "x,y,z,radius,extra\n5e-5,2e-5,5e-5,5e-6,1\n1e-4,4e-5,1e-4,5e-6,2\n",
    )
    .unwrap();
    dustcake_in(
        Some(dir.path()),
        &[
            "dem",
            "run",
            "--initial",
            "two.csv",
            "--steps",
            "10",
            "--quiet",
            "--out",
            "c",
        ],
    )
    .ok();
    assert_eq!(read_gz(&dir.path().join("c/particles.csv.gz")).lines().count(), 3);
}

#[test]
fn a_settled_run_prints_the_structure_it_stored() {
    // A strong field packs 400 spheres in a 6 d box in a few thousand steps.
    let dir = tempfile::tempdir().unwrap();
    let out = dem_run(
        dir.path(),
        &["--particles", "400", "--box-side", "6", "--field", "1e6V/m"],
    )
    .ok();
    assert!(out.starts_with("settled after"), "{out}");
    let record: toml::Value = toml::from_str(&read(&dir.path().join("run/run.toml"))).unwrap();
    let m = &record["measurements"];
    let (rho, z) = (
        m["packing_fraction"].as_float().unwrap(),
        m["coordination_number"].as_float().unwrap(),
    );
    assert!((0.3..0.7).contains(&rho), "a dense strong-field packing: {rho}");
    let line = out.lines().nth(1).unwrap_or_default();
    assert!(
        line.starts_with(&format!(
            "packing fraction {rho:.4} and coordination number {z:.3} in the core of a packing "
        )),
        "{out}"
    );
    // And it sets them beside the models they calibrate: by hand, Eq. 6.8 at
    // (10 um, 1e6 V/m) is 0.5830 (physics.md's Table 6.3 row).
    let comparison = out.lines().nth(2).unwrap_or_default();
    let expected = format!(
        "against the reduced models (thesis coefficients): Eq. 6.8 gives 0.5830 (measured {:+.1} %), Eq. 6.9 gives ",
        100.0 * (rho / 0.5830 - 1.0)
    );
    assert!(comparison.starts_with(&expected), "{out}");
}

#[test]
fn a_run_the_cap_stops_says_why_and_keeps_its_packing_marked_not_settled() {
    // Half a free-fall time of the top particle: the cloud is still coming
    // down when the cap ends the run.
    let dir = tempfile::tempdir().unwrap();
    let run = dem_run(dir.path(), &["--particles", "300", "--max-time-factor", "0.5"]);
    assert_eq!(run.status, Some(1), "a partial result: {}", run.stderr);
    assert!(run.stdout.starts_with("not-settled after"), "{}", run.stdout);
    let why = run.stdout.lines().nth(1).unwrap_or_default();
    assert!(
        why.starts_with("the cap of 0.5 free-fall times (t = ")
            && why.contains(" of 300 particles were in the packing"),
        "{}",
        run.stdout
    );
    assert!(why.contains("--max-time-factor raises the cap"), "{why}");
    let record: toml::Value = toml::from_str(&read(&dir.path().join("run/run.toml"))).unwrap();
    assert_eq!(record["status"].as_str(), Some("not-settled"));
}

#[test]
fn ctrl_c_cancels_and_leaves_a_whole_folder_marked_cancelled() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_dustcake"))
        .args(["dem", "run", "--particles", "2000", "--quiet", "--out", "run"])
        .current_dir(dir.path())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "did not stop after Ctrl-C");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(status.code(), Some(1), "a cancelled run is not a success");
    let record: toml::Value = toml::from_str(&read(&dir.path().join("run/run.toml"))).unwrap();
    assert_eq!(record["status"].as_str(), Some("cancelled"));
    assert_eq!(read_gz(&dir.path().join("run/particles.csv.gz")).lines().count(), 2001);
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert_eq!(names, vec!["run".to_string()], "no partial folder left");
}

#[test]
fn bad_dem_inputs_are_refused_with_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("taken")).unwrap();
    std::fs::write(dir.path().join("bad.csv"), "x,y,z,radius\n1e-5,1e-5,1e-5,abc\n").unwrap();
    std::fs::write(dir.path().join("scene.toml"), "particles = 10\ncolour = 3\n").unwrap();
    // A 5 um sphere centred 10 um below the plate overlaps it by 3 radii.
    std::fs::write(dir.path().join("below.csv"), "x,y,z,radius\n1e-5,-1e-5,1e-5,5e-6\n").unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["dem", "run", "--particles", "0", "--out", "x"], "particles is 0"),
        (&["dem", "run", "--diameter", "-1um", "--out", "x"], "'-1um'"),
        (
            &["dem", "run", "--time-step-fraction", "2", "--out", "x"],
            "run.time_step_fraction is 2",
        ),
        (&["dem", "run", "--density", "-5kg/m3", "--out", "x"], "'-5kg/m3'"),
        (
            &["dem", "run", "--skin-fraction", "1.5", "--out", "x"],
            "run.skin_fraction is 1.5",
        ),
        (&["dem", "run", "--out", "taken"], "exists already"),
        // rayon would read 0 threads as all cores; the record would say 0.
        (&["dem", "run", "--threads", "0", "--out", "x"], "--threads is 0"),
        // The step count is checked after a step, so 0 would run one.
        (&["dem", "run", "--steps", "0", "--out", "x"], "--steps is 0"),
        // The allocator would panic on this count.
        (
            &["dem", "run", "--particles", "2000000000", "--out", "x"],
            "particles is 2000000000, but it must be at most 10,000,000",
        ),
        // GSD 3 draws up to 3^3 = 27 medians (270 um): in a 4 d box (40 um) a
        // sphere would meet its own periodic image. The box must be twice the
        // farthest two such spheres interact: centres 270 um apart when they
        // touch, plus the 1 um skin (0.1 d) and the 10 nm van der Waals
        // cut-off (where the near-contact 1/h^2 law is 1 % of its value at
        // h_min = 1 nm), so 2 x 271.01 um = 542 um.
        (
            &["dem", "run", "--gsd", "3", "--box-side", "4", "--out", "x"],
            "the periodic box side 40 µm is less than 542 µm, twice as far as two particles can interact (the largest diameter 270 µm plus the van der Waals and neighbour reach 1.01 µm)",
        ),
        // No calm steps would call the first step settled, mid-air.
        (
            &["dem", "run", "--settle-steps", "0", "--out", "x"],
            "run.settle_steps is 0",
        ),
        // One 10 um particle at solid fraction 0.0814 in a box of 15 d fills
        // a slab of (pi/6) d^3 / (0.0814 (15 d)^2) = 0.2859 um.
        (
            &["dem", "run", "--particles", "1", "--out", "x"],
            "285.9 nm high, less than the largest particle's diameter 10 µm",
        ),
        (
            &["dem", "run", "--initial", "bad.csv", "--out", "x"],
            "line 2 of 'bad.csv'",
        ),
        (
            &["dem", "run", "--initial", "below.csv", "--out", "x"],
            "the starting arrangement cannot be run: at particle 0 (counting from 0), an overlap of 300.0 % of its radius",
        ),
        (
            &["dem", "run", "--preset", "scene.toml", "--out", "x"],
            "unknown field `colour`",
        ),
        (
            &["dem", "run", "--preset", "missing.toml", "--out", "x"],
            "cannot read DEM scene 'missing.toml'",
        ),
    ];
    for (args, needle) in cases {
        let stderr = dustcake_in(Some(dir.path()), args).bad_input(needle);
        crate::common::assert_one_sentence(&stderr, &format!("{args:?}"));
    }
    assert!(!dir.path().join("x").exists());
}
