//! Nodal-analysis speed against shared/bench/network/README.md's peer
//! figures (wall seconds, 2 cores): the two 100,000-node networks by direct
//! and by preconditioned CG, a 1,000,000-node network by CG, and
//! Gauss-Seidel to 1e-6 and 1e-12 on the dense 100,000-node one.
//! A plain timed harness (median of 3; Gauss-Seidel once): criterion's ten
//! samples would take half an hour for Gauss-Seidel alone.
//!   cargo bench --bench network [-- quick]   (quick skips Gauss-Seidel and 1e6)
//! Times cover everything from the network to sigma_eff: pruning, assembly,
//! ordering, factorisation or iterations, and the currents.

use std::time::Instant;

use dustcake::cli::conductivity::read_bench_network;
use dustcake::network::{Network, SolveOptions, Solver, lattice_network, solve};

fn load(name: &str) -> (Network, f64) {
    let folder = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/bench/network")
        .join(name);
    let (network, reference) = read_bench_network(&folder).expect("shared/bench/network beside the repository");
    (network, reference.sigma_eff_s_per_m.expect("reference"))
}

fn time(network: &Network, solver: Solver, tolerance: f64, repeats: usize) -> (f64, f64, usize) {
    let options = SolveOptions {
        tolerance,
        max_iterations: 1_000_000,
        check_every: 20,
    };
    let mut runs: Vec<(f64, f64, usize)> = (0..repeats)
        .map(|_| {
            let start = Instant::now();
            let s = solve(network, solver, &options).expect("the 1e5 networks and CG always solve");
            (start.elapsed().as_secs_f64(), s.sigma_eff, s.iterations)
        })
        .collect();
    runs.sort_by(|a, b| a.0.total_cmp(&b.0));
    runs[runs.len() / 2]
}

fn main() {
    let quick = std::env::args().any(|a| a == "quick");
    println!("threads: {}", rayon::current_num_threads());
    for name in ["dense-1e5", "loose-1e5"] {
        let (network, reference) = load(name);
        // Pruning, assembly and the currents alone (no iteration), to read
        // against peers that time the solve of an assembled matrix.
        let start = Instant::now();
        let setup = SolveOptions {
            tolerance: 1e-10,
            max_iterations: 0,
            check_every: 20,
        };
        solve(&network, Solver::ConjugateGradient, &setup).expect("assembles");
        println!(
            "{name} setup   {:8.3} s  (pruning, assembly, currents)",
            start.elapsed().as_secs_f64()
        );
        for (solver, tolerance) in [(Solver::Direct, 1e-12), (Solver::ConjugateGradient, 1e-10)] {
            let (seconds, sigma, iterations) = time(&network, solver, tolerance, 3);
            println!(
                "{name} {:<7} {seconds:8.3} s  ({iterations} iterations)  sigma error {:.1e}",
                solver.name(),
                (sigma / reference - 1.0).abs()
            );
        }
    }
    if quick {
        return;
    }
    let big = lattice_network(100, 5.0 / 6.0, 7);
    let (cg_seconds, cg_sigma, cg_iterations) = time(&big, Solver::ConjugateGradient, 1e-10, 1);
    println!("dense-1e6 (generated) cg     {cg_seconds:8.3} s  ({cg_iterations} iterations, sigma {cg_sigma:.10e})");
    // The direct solver is not asked for at 1e6; try it and report what happens.
    let start = Instant::now();
    match solve(&big, Solver::Direct, &SolveOptions::default()) {
        Ok(s) => println!(
            "dense-1e6 (generated) direct {:8.3} s  (cg and direct differ by {:.1e})",
            start.elapsed().as_secs_f64(),
            (cg_sigma / s.sigma_eff - 1.0).abs()
        ),
        Err(error) => println!(
            "dense-1e6 (generated) direct failed after {:.1} s: {error}",
            start.elapsed().as_secs_f64()
        ),
    }
    // Loose: bond probability 2.3 / 6 gives the loose network's mean coordination 2.3.
    let loose = lattice_network(100, 2.3 / 6.0, 8);
    let (direct_seconds, direct_sigma, _) = time(&loose, Solver::Direct, 1e-12, 1);
    println!("loose-1e6 (generated) direct {direct_seconds:8.3} s  (sigma {direct_sigma:.10e})");
    let (cg_seconds, cg_sigma, cg_iterations) = time(&loose, Solver::ConjugateGradient, 1e-10, 1);
    println!(
        "loose-1e6 (generated) cg     {cg_seconds:8.3} s  ({cg_iterations} iterations, differs from direct by {:.1e})",
        (cg_sigma / direct_sigma - 1.0).abs()
    );
    let (network, reference) = load("dense-1e5");
    for tolerance in [1e-6, 1e-12] {
        let (seconds, sigma, sweeps) = time(&network, Solver::GaussSeidel, tolerance, 1);
        println!(
            "dense-1e5 gauss-seidel to {tolerance:e}: {seconds:8.3} s  ({sweeps} sweeps)  sigma error {:.1e}",
            (sigma / reference - 1.0).abs()
        );
    }
}
