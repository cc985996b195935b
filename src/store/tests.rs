//! The run store: what is written is read back bit for bit, and every way a
//! run can be incomplete or damaged is reported, never used.

use super::*;

fn manifest(id: &str, status: &str) -> Manifest {
    Manifest {
        schema: SCHEMA,
        id: id.to_string(),
        status: status.to_string(),
        error: None,
        source: Source::Dustcake,
        code_version: code_version(),
        created: now_rfc3339(),
        seed: Some(3),
        diameter_m: 1e-5,
        field_v_per_m: 1e5,
        particles: 2,
        box_x_m: 1e-4,
        box_z_m: 1e-4,
        youngs_modulus_sim_pa: Some(1e7),
        steps: 10,
        simulated_time_s: 1e-6,
        time_step_s: 1e-7,
        wall_time_s: 0.1,
        cpu_time_s: 0.1,
        particle_steps_per_second: 200.0,
        threads: 1,
        neighbour_builds: 1,
        timing: None,
        measurement_error: None,
        measurements: Some(Measurements {
            diameter_m: 1e-5,
            height_m: 2e-5,
            packing_fraction: 0.4,
            coordination_number: 4.0,
            contact_correction: 0.2,
            contact_diameter_surface_m: 3e-8,
            contact_diameter_depth_slope: 0.01,
            contact_diameter_by_depth: measure::DepthSeries {
                depth_m: vec![5e-6],
                value: vec![3e-8],
                count: vec![12],
            },
            sigma_eff_10d_relative: Some(1e-3),
            sigma_eff_by_depth: measure::DepthSeries::default(),
            backbone_fraction: None,
        }),
        files: Default::default(),
        scene: Some(DemScene::default()),
    }
}

fn files() -> RunFiles {
    // Values whose shortest representation has many digits: the round trip must be exact.
    let positions = [[1.0 / 3.0 * 1e-4, 5e-6, 0.1e-4], [2e-5, 1.7e-5 + 1e-21, 3e-5]];
    RunFiles {
        particles_csv: format_particles(&positions, &[5e-6, 5e-6], &[[0.0; 3], [1e-9, -2e-9, 0.0]]),
        contacts_csv: "i,j,overlap_m,normal_force_n,tangential_force_n\n".to_string(),
        history_csv: "time_s,kinetic_energy_j,max_speed_m_per_s,deposited\n".to_string(),
    }
}

#[test]
fn a_written_run_reads_back_exactly_and_leaves_nothing_aside() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = write_run(dir.path(), &manifest("a", "settled"), &files(), false).expect("writes");
    let read = open(&path).expect("opens");
    let mut expected = manifest("a", "settled");
    expected.files = read.files.clone();
    assert_eq!(read, expected);
    assert_eq!(read.files.len(), 3);
    let (_, packing) = load_packing(&path).expect("loads");
    assert_eq!(packing.positions[0][0].to_bits(), (1.0f64 / 3.0 * 1e-4).to_bits());
    assert_eq!(packing.positions[1][1].to_bits(), (1.7e-5f64 + 1e-21).to_bits());
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .expect("lists")
        .map(|e| e.expect("entry").file_name().to_string_lossy().to_string())
        .collect();
    assert_eq!(names, ["a"]);
    let listed = list(dir.path()).expect("lists");
    assert_eq!(listed.len(), 1);
    assert!(listed[0].usable().is_ok());
}

#[test]
fn a_stored_id_is_not_overwritten_unless_asked() {
    let dir = tempfile::tempdir().expect("temp dir");
    write_run(dir.path(), &manifest("a", "cancelled"), &files(), false).expect("writes");
    let error = write_run(dir.path(), &manifest("a", "settled"), &files(), false).expect_err("exists");
    assert!(error.to_string().contains("already stored"), "{error}");
    write_run(dir.path(), &manifest("a", "settled"), &files(), true).expect("replaces");
    assert_eq!(open(&dir.path().join("a")).expect("opens").status, "settled");
    assert_eq!(list(dir.path()).expect("lists").len(), 1, "the old run is gone");
}

#[test]
fn damaged_partial_and_old_runs_are_listed_with_their_reason_and_never_usable() {
    let dir = tempfile::tempdir().expect("temp dir");
    let root = dir.path();
    write_run(root, &manifest("changed", "settled"), &files(), false).expect("writes");
    let particles = root.join("changed").join(PARTICLES);
    let mut bytes = std::fs::read(&particles).expect("reads");
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(&particles, bytes).expect("writes");
    write_run(root, &manifest("missing", "settled"), &files(), false).expect("writes");
    std::fs::remove_file(root.join("missing").join(CONTACTS)).expect("removes");
    std::fs::create_dir(root.join(".half.partial-999")).expect("creates");
    std::fs::create_dir(root.join("old")).expect("creates");
    std::fs::write(root.join("old").join(MANIFEST), "status = \"settled\"\n").expect("writes");
    std::fs::create_dir(root.join("empty")).expect("creates");
    let listed = list(root).expect("lists");
    let reasons: Vec<(String, String)> = listed
        .iter()
        .map(|l| (l.id.clone(), l.usable().expect_err("none is usable")))
        .collect();
    let find = |id: &str| &reasons.iter().find(|(i, _)| i == id).expect("listed").1;
    assert!(
        find("changed").contains("has changed since it was written"),
        "{reasons:?}"
    );
    assert!(find("missing").contains("contacts.csv.gz") && find("missing").contains("cannot be read"));
    assert!(find(".half.partial-999").starts_with("partial"));
    assert!(find("old").contains("schema 1"));
    assert!(find("empty").contains("run.toml"));
}

#[test]
fn calibration_skips_unsettled_runs_and_missing_or_nan_measurements_with_the_reason() {
    let dir = tempfile::tempdir().expect("temp dir");
    let root = dir.path();
    write_run(root, &manifest("unsettled", "not-settled"), &files(), false).expect("writes");
    let mut none = manifest("none", "settled");
    none.measurements = None;
    none.measurement_error = Some("too thin".to_string());
    write_run(root, &none, &files(), false).expect("writes");
    let mut nan = manifest("nan", "settled");
    if let Some(m) = nan.measurements.as_mut() {
        m.packing_fraction = f64::NAN;
    }
    write_run(root, &nan, &files(), false).expect("writes");
    let listed = list(root).expect("lists");
    let reason = |id: &str| {
        listed
            .iter()
            .find(|l| l.id == id)
            .expect("listed")
            .usable()
            .expect_err("skipped")
    };
    assert!(reason("unsettled").contains("not-settled"));
    assert!(reason("none").contains("too thin"));
    assert!(reason("nan").contains("not a finite number"));
}

#[test]
fn names_that_are_not_folders_are_refused() {
    for id in ["", ".hidden", "a/b", "a b", "../x"] {
        assert!(!valid_id(id), "{id}");
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let error = write_run(dir.path(), &manifest("a/b", "settled"), &files(), false).expect_err("bad id");
    assert!(error.to_string().contains("cannot name a run"));
    assert!(remove(dir.path(), "nothing").is_err());
}
