//! `dustcake analyze` through the real binary. The reference is a simple
//! cubic lattice: packing fraction pi/6 and coordination 6, exactly.

use crate::common::dustcake_in;
use serde_json::Value;

fn lattice_csv(layers: usize, side: usize, d: f64) -> String {
    let mut text = String::from("x,y,z,radius,id\n");
    for iy in 0..layers {
        for ix in 0..side {
            for iz in 0..side {
                let p = [(ix as f64 + 0.5) * d, (iy as f64 + 0.5) * d, (iz as f64 + 0.5) * d];
                text.push_str(&format!("{:e},{:e},{:e},{:e},7\n", p[0], p[1], p[2], 0.5 * d));
            }
        }
    }
    text
}

#[test]
fn a_lattice_file_gives_pi_over_six_and_six() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("sc.csv"), lattice_csv(10, 5, 1e-5)).unwrap();
    let out = dustcake_in(
        Some(dir.path()),
        &[
            "analyze",
            "--particles",
            "sc.csv",
            "--box",
            "50um,50um",
            "--format",
            "json",
        ],
    )
    .ok();
    let json: Value = serde_json::from_str(&out).unwrap();
    assert!((json["packing_fraction"].as_f64().unwrap() - std::f64::consts::PI / 6.0).abs() < 1e-9);
    assert!((json["coordination_number"].as_f64().unwrap() - 6.0).abs() < 1e-12);
    // The same lattice as a LIGGGHTS dump with z normal to the wall.
    let mut dump = String::from(
        "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n250\nITEM: BOX BOUNDS pp pp ff\n0 5e-5\n0 5e-5\n0 1e-4\nITEM: ATOMS id type radius x y z\n",
    );
    for (k, line) in lattice_csv(10, 5, 1e-5).lines().skip(1).enumerate() {
        let v: Vec<&str> = line.split(',').collect();
        dump.push_str(&format!("{} 1 {} {} {} {}\n", k + 1, v[3], v[0], v[2], v[1]));
    }
    std::fs::write(dir.path().join("sc.dump"), dump).unwrap();
    let out = dustcake_in(
        Some(dir.path()),
        &[
            "analyze",
            "--particles",
            "sc.dump",
            "--box",
            "50um,50um",
            "--normal",
            "z",
            "--format",
            "json",
        ],
    )
    .ok();
    let json: Value = serde_json::from_str(&out).unwrap();
    assert!((json["packing_fraction"].as_f64().unwrap() - std::f64::consts::PI / 6.0).abs() < 1e-9);
}

#[test]
fn a_run_folder_is_analysed_with_its_box_and_modulus() {
    let dir = tempfile::tempdir().unwrap();
    // A store run holding a 10 x 10 x 5 simple cubic lattice, written by the store itself.
    let mut positions = Vec::new();
    for line in lattice_csv(10, 5, 1e-5).lines().skip(1) {
        let v: Vec<f64> = line.split(',').take(3).map(|f| f.parse().unwrap()).collect();
        positions.push([v[0], v[1], v[2]]);
    }
    let packing = dustcake::analysis::Packing {
        radii: vec![5e-6; positions.len()],
        positions,
        box_x_m: 5e-5,
        box_z_m: 5e-5,
    };
    let manifest =
        dustcake::store::Manifest::imported("run", dustcake::store::Source::Liggghts, 1e5, &packing, Some(1e7));
    let files = dustcake::store::RunFiles::particles_only(&packing);
    dustcake::store::write_run(dir.path(), &manifest, &files, false).unwrap();
    let out = dustcake_in(Some(dir.path()), &["analyze", "run"]).ok();
    assert!(
        out.contains("packing fraction     0.5236") && out.contains("coordination number  6.000"),
        "{out}"
    );
    assert!(out.contains("corrected to the real modulus"), "{out}");
}

/// A run under an elliptical field (Table 4.2, k = 0.4, aspect 2) whose
/// packing is a uniform simple cubic lattice, 12 layers over 15 x 15 sites:
/// the probe spheres of Section 4.3.4 read the lattice's structure in every
/// field bin, 0.49-0.56 for a 2 d probe wherever it stands (0.50 on a site,
/// 0.55 at a cell corner; pi/6 on average, see analysis::probes), and Eq.
/// 6.8 is printed beside each bin.
#[test]
fn a_run_under_a_non_uniform_field_gets_probe_spheres_by_field() {
    let dir = tempfile::tempdir().unwrap();
    let d = 1e-5;
    let mut positions = Vec::new();
    for line in lattice_csv(12, 15, d).lines().skip(1) {
        let v: Vec<f64> = line.split(',').take(3).map(|f| f.parse().unwrap()).collect();
        positions.push([v[0], v[1], v[2]]);
    }
    let packing = dustcake::analysis::Packing {
        radii: vec![0.5 * d; positions.len()],
        positions,
        box_x_m: 15.0 * d,
        box_z_m: 15.0 * d,
    };
    let scene = dustcake::dem::DemScene {
        sizes: dustcake::dem::SizeDistribution::Monodisperse { diameter_m: d },
        field: dustcake::dem::FieldSpec {
            shape: dustcake::dem::FieldShape::Elliptical,
            field_v_per_m: 1e6,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut manifest =
        dustcake::store::Manifest::imported("run", dustcake::store::Source::Liggghts, 1e6, &packing, Some(1e7));
    manifest.scene = Some(scene);
    let files = dustcake::store::RunFiles::particles_only(&packing);
    dustcake::store::write_run(dir.path(), &manifest, &files, false).unwrap();
    let out = dustcake_in(Some(dir.path()), &["analyze", "run"]).ok();
    assert!(
        out.contains("local spheres") && out.contains("probes of radius 20 µm (2.00 d"),
        "{out}"
    );
    assert!(out.contains("Eq. 6.8 at the mean field"), "{out}");
    let json: Value = serde_json::from_str(
        &dustcake_in(
            Some(dir.path()),
            &["analyze", "run", "--format", "json", "--probe-radius", "15um"],
        )
        .ok(),
    )
    .unwrap();
    let spheres = &json["local"]["spheres"];
    assert!((spheres["radius_m"].as_f64().unwrap() - 1.5e-5).abs() < 1e-18);
    let bins = spheres["by_field"].as_array().unwrap();
    assert!(bins.len() >= 3, "{spheres}");
    let json: Value =
        serde_json::from_str(&dustcake_in(Some(dir.path()), &["analyze", "run", "--format", "json"]).ok()).unwrap();
    for bin in json["local"]["spheres"]["by_field"].as_array().unwrap() {
        let phi = bin["packing_fraction"][0].as_f64().unwrap();
        assert!((0.49..0.56).contains(&phi), "{bin}");
        assert!(bin["eq_6_8"]["Ok"].as_f64().is_some(), "{bin}");
    }
    dustcake_in(Some(dir.path()), &["analyze", "run", "--probe-radius=-3um"]).bad_input("--probe-radius");
    // The box is 150 um: a probe must stay within half of it with the 5 um radius.
    let too_large =
        dustcake_in(Some(dir.path()), &["analyze", "run", "--probe-radius", "1mm"]).bad_input("--probe-radius");
    assert!(
        too_large.contains("does not fit the box") && too_large.contains("70 µm"),
        "{too_large}"
    );
}

#[test]
fn bad_particle_files_are_refused_with_the_line() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("noheader.csv"), "1,2,3,4\n").unwrap();
    std::fs::write(
        dir.path().join("text.csv"),
        "x,y,z,radius\n1e-5,1e-5,1e-5,5e-6\n1e-5,x,1e-5,5e-6\n",
    )
    .unwrap();
    std::fs::write(dir.path().join("negative.csv"), "x,y,z,radius\n1e-5,1e-5,1e-5,-5e-6\n").unwrap();
    std::fs::write(dir.path().join("outside.csv"), "x,y,z,radius\n1e-3,1e-5,1e-5,5e-6\n").unwrap();
    let cases: &[(&str, &str)] = &[
        ("missing.csv", "cannot read particles 'missing.csv'"),
        ("noheader.csv", "has no column 'x'"),
        ("text.csv", "line 3 of 'text.csv'"),
        ("negative.csv", "line 2 of 'negative.csv' has a radius of -0.000005 m"),
        ("outside.csv", "particle 0 at (0.001"),
    ];
    for (file, needle) in cases {
        dustcake_in(
            Some(dir.path()),
            &["analyze", "--particles", file, "--box", "50um,50um"],
        )
        .bad_input(needle);
    }
    dustcake_in(Some(dir.path()), &["analyze", "--particles", "x.csv"]).bad_input("--box");
    // A particle file given where a run folder belongs, a folder that is
    // not there, and one without its run.toml (whose cause is said once).
    dustcake_in(Some(dir.path()), &["analyze", "text.csv"]).bad_input("'text.csv' is a file, not a run folder");
    dustcake_in(Some(dir.path()), &["analyze", "nothing"]).bad_input("there is no run folder 'nothing'");
    std::fs::create_dir(dir.path().join("empty")).unwrap();
    let stderr = dustcake_in(Some(dir.path()), &["analyze", "empty"]).bad_input("cannot read 'empty/run.toml'");
    assert_eq!(stderr.matches("os error 2").count(), 1, "{stderr}");
}
