//! `dustcake conductivity` through the real binary: a simple cubic lattice
//! (sigma_m d_c / s, Eq. 2.54) and the shared test network.

use crate::common::{dustcake, dustcake_in, rel};
use serde_json::Value;

#[test]
fn a_lattice_file_gives_the_closed_form_with_every_solver() {
    let dir = tempfile::tempdir().unwrap();
    let (r, s) = (5e-6f64, 9.99e-6f64);
    let mut text = String::from("x,y,z,radius\n");
    for iy in 0..11 {
        for ix in 0..5 {
            for iz in 0..5 {
                text.push_str(&format!(
                    "{:e},{:e},{:e},{:e}\n",
                    (ix as f64 + 0.5) * s,
                    r + iy as f64 * s,
                    (iz as f64 + 0.5) * s,
                    r
                ));
            }
        }
    }
    std::fs::write(dir.path().join("sc.csv"), text).unwrap();
    let side = format!("{:e},{:e}", 5.0 * s, 5.0 * s);
    let out = dustcake_in(
        Some(dir.path()),
        &[
            "conductivity",
            "--particles",
            "sc.csv",
            "--box",
            &side,
            "--solver",
            "all",
            "--format",
            "json",
            "--svg",
            "p.svg",
        ],
    )
    .ok();
    let json: Value = serde_json::from_str(&out).unwrap();
    let dc = 2.0 * (0.5 * r * (2.0 * r - s)).sqrt();
    let expected = 1e-7 * dc / s;
    for key in [
        "sigma_eff_s_per_m",
        "conducting_depth_m",
        "removed_particles",
        "backbone_fraction",
    ] {
        assert!(json.get(key).is_some(), "{key}");
    }
    assert!(rel(json["sigma_eff_s_per_m"].as_f64().unwrap(), expected) < 1e-10);
    for solver in json["solvers"].as_array().unwrap() {
        assert!(
            rel(solver["sigma_eff_s_per_m"].as_f64().unwrap(), expected) < 1e-10,
            "{solver}"
        );
        for key in ["residual", "iterations", "seconds"] {
            assert!(solver.get(key).is_some(), "{key}");
        }
    }
    assert_eq!(json["removed_particles"], 25, "the layer above the 90 % plane");
    roxmltree::Document::parse(&std::fs::read_to_string(dir.path().join("p.svg")).unwrap()).unwrap();
}

#[test]
fn the_shared_test_network_matches_its_reference() {
    let out = dustcake(&[
        "conductivity",
        "--network",
        "../shared/bench/network/loose-1e5",
        "--format",
        "json",
    ])
    .ok();
    let json: Value = serde_json::from_str(&out).unwrap();
    assert!(rel(json["sigma_eff_s_per_m"].as_f64().unwrap(), 2.4164023892681996) < 1e-8);
    assert_eq!(json["removed_particles"], 16671);
}

#[test]
fn bad_conductivity_inputs() {
    let dir = tempfile::tempdir().unwrap();
    dustcake_in(Some(dir.path()), &["conductivity", "--network", "nowhere"])
        .bad_input("cannot read 'nowhere/meta.toml'");
    dustcake_in(
        Some(dir.path()),
        &["conductivity", "--particles", "x.csv", "--box", "1um"],
    )
    .bad_input("two lengths");
    dustcake_in(Some(dir.path()), &["conductivity", "--sigma-particle", "-1S/m", "r"]).bad_input("'-1S/m'");
}

/// The library against shared/bench/network's independent solutions: direct
/// and CG match sigma_eff to 1e-8 and remove exactly the reference's nodes.
#[test]
fn bench_networks_match_the_independent_direct_solver() {
    use dustcake::network::{SolveOptions, Solver, solve};
    for name in ["dense-1e5", "loose-1e5"] {
        let folder = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../shared/bench/network")
            .join(name);
        let (network, reference) = dustcake::cli::conductivity::read_bench_network(&folder).unwrap();
        let expected = reference.sigma_eff_s_per_m.unwrap();
        for solver in [Solver::Direct, Solver::ConjugateGradient] {
            let options = SolveOptions {
                tolerance: 1e-12,
                max_iterations: 100_000,
                check_every: 10,
            };
            let s = solve(&network, solver, &options).unwrap();
            assert!(
                rel(s.sigma_eff, expected) < 1e-8,
                "{name} {}: {} vs {expected}",
                solver.name(),
                s.sigma_eff
            );
            assert_eq!(Some(s.removed_floating), reference.nodes_removed, "{name}");
        }
    }
}
