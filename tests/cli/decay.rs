//! `dustcake decay` through the real binary: the field-deterioration
//! circuits, their files and their refusals.

use crate::common::{dustcake, dustcake_in};
use serde_json::Value;

#[test]
fn default_scene_lists_events_for_every_model_and_circuit() {
    let out = dustcake(&["decay"]).ok();
    assert!(out.contains("table-6.3") && out.contains("d = 10 µm"), "{out}");
    assert!(out.contains("rap by [min]") && out.contains("back corona") && out.contains("failed [min]"));
    for model in ["previous", "empirical", "modified"] {
        for circuit in ["constant-current", "constant-voltage", "layered"] {
            assert!(
                out.lines().any(|l| l.starts_with(model) && l.contains(circuit)),
                "{model} / {circuit} in {out}"
            );
        }
    }
    assert!(
        out.contains("supply cannot drive"),
        "constant current fails in Table 6.3"
    );
}

#[test]
fn json_gives_the_event_keys_with_null_where_nothing_happens() {
    let out = dustcake(&["decay", "--format", "json", "--step", "10s"]).ok();
    let json: Value = serde_json::from_str(&out).unwrap();
    let curves = json["curves"].as_array().unwrap();
    assert_eq!(curves.len(), 9);
    for curve in curves {
        for key in ["rap_by_s", "back_corona_s", "failed_s"] {
            assert!(curve.get(key).is_some(), "{key} in {curve}");
        }
        let failed = &curve["failed_s"];
        match curve["circuit"].as_str().unwrap() {
            "constant-current" => assert!(failed.as_f64().unwrap() > 0.0),
            _ => assert!(failed.is_null(), "{curve}"),
        }
    }
    assert_eq!(json["scene"]["name"], "table-6.3");
}

#[test]
fn csv_svg_and_table_agree_and_the_curve_stops_at_failure() {
    let dir = tempfile::tempdir().unwrap();
    let out = dustcake_in(
        Some(dir.path()),
        &[
            "decay",
            "--model",
            "empirical",
            "--csv",
            "decay.csv",
            "--svg",
            "decay.svg",
            "--step",
            "5s",
        ],
    );
    assert!(out.stderr.contains("wrote the chart to decay.svg"), "{}", out.stderr);
    out.ok();
    let csv = std::fs::read_to_string(dir.path().join("decay.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "model,circuit,time_s,deposit_depth_m,gas_field_v_per_m,field_ratio,current_density_a_per_m2,layer_field_v_per_m,status"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.iter().all(|r| r.len() == 9 && r[0] == "empirical"));
    assert!(
        rows.iter().all(|r| r[4].parse::<f64>().unwrap() >= 0.0),
        "never a negative field"
    );
    let current: Vec<&Vec<&str>> = rows.iter().filter(|r| r[1] == "constant-current").collect();
    let last = current.last().unwrap();
    assert_eq!(last[8], "supply-cannot-drive-current");
    assert!(current[..current.len() - 1].iter().all(|r| r[8] == "ok"));
    let failed_at: f64 = last[2].parse().unwrap();
    assert!(failed_at < 3600.0 && failed_at > 2400.0, "{failed_at}");
    let voltage = rows.iter().filter(|r| r[1] == "constant-voltage").count();
    assert_eq!(voltage, 3600 / 5 + 1);
    let svg = std::fs::read_to_string(dir.path().join("decay.svg")).unwrap();
    roxmltree::Document::parse(&svg).expect("well-formed SVG");
    assert!(svg.contains("empirical / layered"));
    assert!(
        !dir.path().join(".decay.csv.dustcake-partial").exists(),
        "no temporary left behind"
    );
}

#[test]
fn every_built_in_preset_runs_and_overrides_apply() {
    for preset in ["table-6.3", "inlet-field", "outlet-field", "high-resistivity"] {
        let out = dustcake(&["decay", "--preset", preset, "--format", "json", "--step", "30s"]).ok();
        let json: Value = serde_json::from_str(&out).unwrap();
        assert_eq!(json["scene"]["name"], preset);
    }
    // A high-resistivity cake (about 1e12 ohm cm) backs corona at once.
    let out = dustcake(&[
        "decay",
        "--preset",
        "high-resistivity",
        "--format",
        "json",
        "--step",
        "30s",
    ])
    .ok();
    let json: Value = serde_json::from_str(&out).unwrap();
    assert!(
        json["curves"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c["back_corona_s"].as_f64() == Some(0.0))
    );
    // A wider gap slows the decay: rap-by comes later.
    let rap = |args: &[&str]| -> f64 {
        let mut all = vec![
            "decay",
            "--format",
            "json",
            "--circuit",
            "constant-voltage",
            "--model",
            "modified",
            "--step",
            "10s",
        ];
        all.extend_from_slice(args);
        let json: Value = serde_json::from_str(&dustcake(&all).ok()).unwrap();
        json["curves"][0]["rap_by_s"].as_f64().unwrap()
    };
    assert!(rap(&["--gap", "20mm", "--duration", "3h"]) > rap(&[]));
    // A mass rate is accepted and converted with the density.
    let fast = rap(&["--rate", "5g/m2/s"]);
    assert!(fast > 0.0);
}

#[test]
fn a_preset_file_with_its_own_coefficients() {
    let dir = tempfile::tempdir().unwrap();
    let scene = std::fs::read_to_string("presets/table-6.3.toml").unwrap();
    std::fs::write(
        dir.path().join("mine.toml"),
        scene
            .replace("coefficients = \"thesis\"", "coefficients = \"coef.toml\"")
            .replace("name = \"table-6.3\"", "name = \"mine\""),
    )
    .unwrap();
    std::fs::copy("presets/coefficients/thesis.toml", dir.path().join("coef.toml")).unwrap();
    let out = dustcake(&[
        "decay",
        "--preset",
        dir.path().join("mine.toml").to_str().unwrap(),
        "--format",
        "json",
        "--step",
        "60s",
    ])
    .ok();
    let json: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(json["scene"]["name"], "mine");
}

#[test]
fn bad_decay_inputs_are_refused_with_one_sentence() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("broken.toml"), "name = \"x\"\ndiameter = \n").unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["decay", "--rate", "0/cm2/min"], "must be positive"),
        (&["decay", "--rate", "-3g/m2/s"], "'-3g/m2/s'"),
        (&["decay", "--rate", "3furlongs"], "unknown unit 'furlongs'"),
        (&["decay", "--gap", "-1cm"], "'-1cm'"),
        (&["decay", "--gap", "0"], "must be positive"),
        (&["decay", "--sigma-gas", "nan"], "'nan' does not start with a number"),
        (&["decay", "--duration", "5kg"], "unknown unit 'kg'"),
        (&["decay", "--threshold", "1.5"], "between 0 and 1"),
        (&["decay", "--preset", "nowhere"], "no preset 'nowhere'"),
        (&["decay", "--preset", "broken.toml"], "line 2, column"),
        (&["decay", "--circuit", "parallel"], "'parallel'"),
    ];
    for (args, needle) in cases {
        let stderr = dustcake_in(Some(dir.path()), args).bad_input(needle);
        crate::common::assert_one_sentence(&stderr, &format!("{args:?}"));
    }
}
