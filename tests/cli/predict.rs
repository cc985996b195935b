//! `dustcake predict`: the Chapter 6 reduced models through the real binary.
//! Reference values are physics.md section 1's table (thesis coefficients,
//! H = 10 d), computed outside dustcake.

use crate::common::{dustcake, dustcake_in, rel};
use serde_json::Value;

#[test]
fn default_point_is_table_6_3_and_prints_units() {
    let out = dustcake(&["predict"]).ok();
    assert!(out.contains("d [m]") && out.contains("E [V/m]") && out.contains("sigma [S/m]"));
    assert!(out.contains("res [ohm cm]"));
    // d = 10 um, E = 1e6 V/m: rho 0.5830, z 5.529 (physics.md table).
    assert!(out.contains("0.5830") && out.contains("5.529"), "{out}");
    for model in ["previous", "empirical", "modified"] {
        assert!(out.contains(model), "{out}");
    }
    assert!(out.contains("in_range"));
}

#[test]
fn json_single_point_has_the_documented_keys_and_values() {
    let out = dustcake(&["predict", "--diameter", "1um", "--field", "10kV/m", "--format", "json"]).ok();
    let point: Value = serde_json::from_str(&out).expect("one JSON object");
    for key in [
        "diameter_m",
        "field_v_per_m",
        "depth_m",
        "sigma_particle_s_per_m",
        "packing_fraction",
        "coordination_number",
        "contact_diameter_surface_m",
        "contact_diameter_m",
        "conductivity_s_per_m",
        "validity",
    ] {
        assert!(point.get(key).is_some(), "missing {key} in {out}");
    }
    assert_eq!(point["validity"], "in_range");
    assert!(
        rel(point["depth_m"].as_f64().unwrap(), 1e-5) < 1e-12,
        "default depth is 10 d"
    );
    assert!(rel(point["packing_fraction"].as_f64().unwrap(), 0.1158) < 6e-4);
    assert!(rel(point["coordination_number"].as_f64().unwrap(), 2.094) < 6e-4);
    assert!(rel(point["contact_diameter_surface_m"].as_f64().unwrap(), 5.815e-9) < 6e-4);
    // sigma relative to sigma_m = 1e-7 S/m.
    let sigma = &point["conductivity_s_per_m"];
    assert!(rel(sigma["previous"].as_f64().unwrap(), 1.550e-3 * 1e-7) < 6e-4);
    assert!(rel(sigma["empirical"].as_f64().unwrap(), 1.731e-4 * 1e-7) < 6e-4);
    assert!(rel(sigma["modified"].as_f64().unwrap(), 3.589e-4 * 1e-7) < 6e-4);
    // Resistivity in ohm cm is 100 / sigma.
    let ohm_cm = point["resistivity_ohm_cm"]["modified"].as_f64().unwrap();
    assert!(rel(ohm_cm, 100.0 / sigma["modified"].as_f64().unwrap()) < 1e-12);
}

#[test]
fn sweep_forms_the_full_grid_in_order() {
    let out = dustcake(&[
        "predict",
        "--diameter",
        "1um,10um,100um",
        "--field",
        "1e4..1e6:5",
        "--format",
        "json",
    ])
    .ok();
    let points: Vec<Value> = serde_json::from_str(&out).expect("a JSON array");
    assert_eq!(points.len(), 15);
    // Diameter outermost, field log-spaced inside, both ends exact.
    assert!(rel(points[0]["diameter_m"].as_f64().unwrap(), 1e-6) < 1e-12);
    assert!(rel(points[4]["field_v_per_m"].as_f64().unwrap(), 1e6) < 1e-12);
    assert!(rel(points[2]["field_v_per_m"].as_f64().unwrap(), 1e5) < 1e-9);
    assert!(rel(points[5]["diameter_m"].as_f64().unwrap(), 1e-5) < 1e-12);
    // Eq. 6.8 rises with E at fixed d.
    let rho: Vec<f64> = points[..5]
        .iter()
        .map(|p| p["packing_fraction"].as_f64().unwrap())
        .collect();
    assert!(rho.windows(2).all(|pair| pair[1] > pair[0]), "{rho:?}");
}

#[test]
fn csv_has_a_header_with_units_and_one_row_per_point() {
    let out = dustcake(&[
        "predict",
        "--diameter",
        "1um..100um:4",
        "--depth",
        "5d,10d",
        "--model",
        "modified",
        "--format",
        "csv",
    ])
    .ok();
    let mut lines = out.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        &header[..4],
        ["diameter_m", "field_v_per_m", "depth_m", "sigma_particle_s_per_m"]
    );
    assert!(header.contains(&"conductivity_modified_s_per_m"));
    assert!(
        !header.contains(&"conductivity_previous_s_per_m"),
        "only the chosen model"
    );
    let rows: Vec<Vec<&str>> = lines.map(|line| line.split(',').collect()).collect();
    assert_eq!(rows.len(), 8);
    for row in &rows {
        assert_eq!(row.len(), header.len());
        let depth: f64 = row[2].parse().unwrap();
        let diameter: f64 = row[0].parse().unwrap();
        let ratio = depth / diameter;
        assert!(
            (ratio - 5.0).abs() < 1e-9 || (ratio - 10.0).abs() < 1e-9,
            "depth in diameters: {ratio}"
        );
    }
}

#[test]
fn outside_the_range_is_labelled_extrapolated() {
    let out = dustcake(&["predict", "--diameter", "0.5mm", "--format", "json"]).ok();
    let point: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(point["validity"], "extrapolated");
}

#[test]
fn units_and_spellings_agree() {
    let a = dustcake(&["predict", "--diameter", "10µm", "--field", "10kV/cm", "--format", "csv"]).ok();
    let b = dustcake(&["predict", "--diameter", "0.01mm", "--field", "1MV/m", "--format", "csv"]).ok();
    let c = dustcake(&["predict", "--diameter", "1e-5", "--field", "1e6V/m", "--format", "csv"]).ok();
    assert_eq!(a, b);
    assert_eq!(a, c);
}

#[test]
fn a_coefficient_file_changes_the_prediction() {
    let dir = tempfile::tempdir().unwrap();
    let thesis = std::fs::read_to_string("presets/coefficients/thesis.toml").unwrap();
    // Doubling the modified model's C0 doubles its conductivity (Eq. 6.23 is linear in C0).
    let doubled = thesis
        .replace("c0 = 5.881e-7", "c0 = 11.762e-7")
        .replace("name = \"thesis\"", "name = \"doubled\"");
    std::fs::write(dir.path().join("doubled.toml"), doubled).unwrap();
    let base: Value = serde_json::from_str(&dustcake(&["predict", "--format", "json"]).ok()).unwrap();
    let changed: Value = serde_json::from_str(
        &dustcake_in(
            Some(dir.path()),
            &["predict", "--format", "json", "--coefficients", "doubled.toml"],
        )
        .ok(),
    )
    .unwrap();
    assert_eq!(changed["coefficients"], "doubled");
    let ratio = changed["conductivity_s_per_m"]["modified"].as_f64().unwrap()
        / base["conductivity_s_per_m"]["modified"].as_f64().unwrap();
    assert!((ratio - 2.0).abs() < 1e-12, "{ratio}");
}

#[test]
fn sweep_with_non_physical_points_prints_the_rest_and_exits_1() {
    // E = 1e3 V/m at d = 0.1 um gives phi < 0 (physics.md). At d = 100 um by
    // hand: (E d)^l = 0.1^0.306 = 0.494, exp(-0.919 * 0.494) = 0.635,
    // phi = 1 - 1.340 * 0.635 = 0.149 > 0.
    let run = dustcake(&[
        "predict",
        "--diameter",
        "0.1um,100um",
        "--field",
        "1kV/m",
        "--format",
        "json",
    ]);
    assert_eq!(run.status, Some(1), "{}", run.stderr);
    assert!(run.stderr.contains("2 of 2 points"), "{}", run.stderr);
    let points: Vec<Value> = serde_json::from_str(&run.stdout).unwrap();
    assert!(points[0]["error"].as_str().unwrap().contains("phi = -0.2684"));
    assert!(
        points[0].get("packing_fraction").is_none(),
        "no number where the model fails"
    );
    let rho = points[1]["packing_fraction"].as_f64().unwrap();
    assert!(rel(rho, 0.619 * 0.149) < 0.01, "{rho}");
    assert_eq!(points[1]["validity"], "extrapolated");
    // Here the empirical column's own shape factor is negative: that model
    // alone is refused, with its reason; the others stand.
    assert!(points[1]["conductivity_s_per_m"]["empirical"].is_null());
    assert!(points[1]["errors"]["empirical"].as_str().unwrap().contains("Eq. 6.21"));
    assert!(points[1]["conductivity_s_per_m"]["modified"].as_f64().unwrap() > 0.0);
}

/// Every kind of bad input: one sentence naming the value, exit status 2, no panic.
#[test]
fn bad_inputs_are_refused_with_one_clear_sentence() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("broken.toml"), "schema = 1\nname = \n").unwrap();
    let thesis = std::fs::read_to_string("presets/coefficients/thesis.toml").unwrap();
    std::fs::write(
        dir.path().join("typo.toml"),
        thesis.replace("rho0 = 0.619", "rho_0 = 0.619"),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("extra.toml"),
        thesis.replace("z0 = 2.056", "z0 = 2.056\ncolour = 1"),
    )
    .unwrap();
    std::fs::write(
        dir.path().join("negative.toml"),
        thesis.replace("u = 3.734e-7", "u = -3.734e-7"),
    )
    .unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["predict", "--field", "10kV/in"], "unknown unit 'kV/in'"),
        (&["predict", "--diameter", "ten"], "'ten' does not start with a number"),
        (
            &["predict", "--diameter", "1.2.3um"],
            "'1.2.3um' does not start with a number",
        ),
        (&["predict", "--diameter", "-5um"], "'-5um'"),
        (&["predict", "--field", "0"], "must be positive"),
        (&["predict", "--sigma-particle", "0S/m"], "must be positive"),
        (&["predict", "--depth", "-1d"], "'-1d'"),
        (&["predict", "--field", "1e4..1e6"], "point count"),
        (&["predict", "--field", "1e4..1e6:0"], "point count"),
        (&["predict", "--model", "best"], "'best'"),
        (&["predict", "--format", "xml"], "'xml'"),
        (
            &["predict", "--coefficients", "missing.toml"],
            "cannot read coefficient file 'missing.toml'",
        ),
        (&["predict", "--coefficients", "broken.toml"], "line 2, column"),
        (&["predict", "--coefficients", "typo.toml"], "missing field `rho0`"),
        (&["predict", "--coefficients", "extra.toml"], "unknown field `colour`"),
        (
            &["predict", "--coefficients", "negative.toml"],
            "contact_diameter.u is -0.0000003734",
        ),
        (&["predict", "--diameter", "0.1um", "--field", "1kV/m"], "phi = -0.2684"),
    ];
    for (args, needle) in cases {
        let stderr = dustcake_in(Some(dir.path()), args).bad_input(needle);
        // One sentence: clap adds only its list of possible values and its
        // pointer to --help.
        crate::common::assert_one_sentence(&stderr, &format!("{args:?}"));
    }
    let unknown_key = dustcake_in(Some(dir.path()), &["predict", "--coefficients", "typo.toml"]).stderr;
    assert!(
        unknown_key.contains("line") && unknown_key.contains("column"),
        "{unknown_key}"
    );
}
