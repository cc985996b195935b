//! Nodal-analysis tests against closed forms: the simple cubic lattice
//! (`sigma_m d_c / s`, Eq. 2.54), series and parallel circuits by hand, and
//! the independent reference solutions of shared/bench/network.

use super::*;
use crate::analysis::Packing;

const OPTIONS: SolveOptions = SolveOptions {
    tolerance: 1e-13,
    max_iterations: 2_000_000,
    check_every: 10,
};

/// A simple cubic lattice of spheres of radius R at spacing s < 2R (so each
/// contact overlaps by 2R - s), `layers` high, periodic sideways, the bottom
/// layer touching the plate.
fn cubic(layers: usize, side: usize, radius: f64, spacing: f64) -> Packing {
    let mut positions = Vec::new();
    for iy in 0..layers {
        for ix in 0..side {
            for iz in 0..side {
                positions.push([
                    (ix as f64 + 0.5) * spacing,
                    radius + iy as f64 * spacing,
                    (iz as f64 + 0.5) * spacing,
                ]);
            }
        }
    }
    let n = positions.len();
    Packing {
        positions,
        radii: vec![radius; n],
        box_x_m: side as f64 * spacing,
        box_z_m: side as f64 * spacing,
    }
}

#[test]
fn simple_cubic_lattice_gives_sigma_m_dc_over_s_for_every_solver() {
    let (radius, spacing, sigma_m) = (5e-6, 9.99e-6, 1e-7);
    let packing = cubic(11, 6, radius, spacing);
    let built = Network::from_packing(&packing, Conductance::Contact { sigma_m }, 1.0).unwrap();
    // The top layer lies above the 90 % plane and is left out; layer 9 is the top electrode.
    assert_eq!(built.above_top, 36);
    assert!((built.network.conducting_depth_m - 9.0 * spacing).abs() < 1e-15);
    let overlap = 2.0 * radius - spacing;
    let dc = 2.0 * (0.5 * radius * overlap).sqrt();
    let expected = sigma_m * dc / spacing;
    for solver in Solver::ALL {
        let solution = solve(&built.network, solver, &OPTIONS).unwrap();
        assert!(
            (solution.sigma_eff / expected - 1.0).abs() < 1e-10,
            "{}: {:e} vs {expected:e}",
            solver.name(),
            solution.sigma_eff
        );
        assert!(solution.converged);
        assert_eq!(solution.removed_floating, 36, "the layer above the plane");
    }
}

fn hand_network(edges: Vec<(u32, u32, f64)>, nodes: usize, bottom: Vec<u32>, top: Vec<u32>) -> Network {
    Network {
        nodes,
        edges,
        bottom,
        top,
        conducting_depth_m: 2.0,
        area_m2: 4.0,
        delta_v: 3.0,
    }
}

#[test]
fn series_and_parallel_circuits_by_hand() {
    // Series: bottom 0 - node 1 - top 2 with g1 = 2, g2 = 6: I = dV g1 g2 / (g1 + g2) = 3 * 1.5 = 4.5 A;
    // sigma = I H / (S dV) = 4.5 * 2 / (4 * 3) = 0.75.
    let series = hand_network(vec![(0, 1, 2.0), (1, 2, 6.0)], 3, vec![0], vec![2]);
    // Parallel: two such branches (2 and 6, and 1 and 1): I = 3 (1.5 + 0.5) = 6 A, sigma = 1.
    let parallel = hand_network(
        vec![(0, 1, 2.0), (1, 2, 6.0), (0, 3, 1.0), (3, 2, 1.0)],
        4,
        vec![0],
        vec![2],
    );
    for solver in Solver::ALL {
        let s = solve(&series, solver, &OPTIONS).unwrap();
        assert!(
            (s.current_a - 4.5).abs() < 1e-10 && (s.sigma_eff - 0.75).abs() < 1e-10,
            "{}",
            solver.name()
        );
        // The divider's midpoint: (g1 * 0 + g2 * 3 V) / (g1 + g2) = 18 / 8 V.
        assert!((s.potentials[1] - 2.25).abs() < 1e-10, "the divider's midpoint");
        let p = solve(&parallel, solver, &OPTIONS).unwrap();
        assert!((p.sigma_eff - 1.0).abs() < 1e-10, "{}: {}", solver.name(), p.sigma_eff);
    }
}

#[test]
fn floating_clusters_and_dangling_chains_are_removed_and_counted() {
    // Backbone 0 (bottom) - 1 - 2 (top); floating pair 3-4; node 5 joined to
    // the bottom only; dangling chain 1 - 6 - 7; node 8 alone.
    let network = hand_network(
        vec![
            (0, 1, 1.0),
            (1, 2, 1.0),
            (3, 4, 1.0),
            (0, 5, 1.0),
            (1, 6, 1.0),
            (6, 7, 1.0),
        ],
        9,
        vec![0],
        vec![2],
    );
    let pruning = prune(&network);
    assert_eq!(pruning.floating, 3, "3, 4 and 8");
    // 5 hangs off the bottom electrode alone: joined to both through the
    // electrode bus, but a dangling tree, as are 7 then 6.
    assert_eq!(pruning.dangling, 3, "5, 7 and 6");
    assert_eq!(
        pruning.kept,
        vec![true, true, true, false, false, false, false, false, false]
    );
    let s = solve(&network, Solver::Direct, &OPTIONS).unwrap();
    // Two unit conductances in series: I = 3 / 2, sigma = 1.5 * 2 / 12 = 0.25.
    assert!((s.sigma_eff - 0.25).abs() < 1e-12);
    assert!(s.potentials[3].is_nan() && s.potentials[7].is_nan());
}

#[test]
fn no_path_gives_zero_with_its_reason() {
    let network = hand_network(vec![(0, 1, 1.0), (2, 3, 1.0)], 4, vec![0], vec![3]);
    for solver in Solver::ALL {
        let s = solve(&network, solver, &OPTIONS).unwrap();
        assert_eq!(s.sigma_eff.to_bits(), 0.0f64.to_bits());
        assert!(s.no_path.as_deref().unwrap_or("").contains("no chain of contacts"));
    }
}

#[test]
fn bad_conductances_and_nodes_are_errors() {
    for g in [0.0, -1.0, f64::NAN] {
        let network = hand_network(vec![(0, 1, g)], 2, vec![0], vec![1]);
        assert!(matches!(
            solve(&network, Solver::Direct, &OPTIONS),
            Err(NetworkError::BadConductance { .. })
        ));
    }
    let network = hand_network(vec![(0, 7, 1.0)], 2, vec![0], vec![1]);
    assert!(matches!(
        solve(&network, Solver::Direct, &OPTIONS),
        Err(NetworkError::BadNode { node: 7, .. })
    ));
}

fn random_network(n: usize, seed: u64) -> Network {
    lattice_network(n, 0.8, seed)
}

#[test]
fn the_three_solvers_agree_on_a_random_network() {
    let network = random_network(14, 3);
    let direct = solve(&network, Solver::Direct, &OPTIONS).unwrap();
    for solver in [Solver::GaussSeidel, Solver::ConjugateGradient] {
        let s = solve(&network, solver, &OPTIONS).unwrap();
        assert!(
            (s.sigma_eff / direct.sigma_eff - 1.0).abs() < 1e-8,
            "{}: {} vs {}",
            solver.name(),
            s.sigma_eff,
            direct.sigma_eff
        );
        assert!(s.converged && s.iterations > 1);
    }
    assert!(
        !solve(&network, Solver::GaussSeidel, &OPTIONS)
            .unwrap()
            .history
            .is_empty()
    );
}

#[test]
fn a_solver_short_of_its_tolerance_says_so() {
    let network = random_network(10, 1);
    let capped = SolveOptions {
        max_iterations: 5,
        ..OPTIONS
    };
    for solver in [Solver::GaussSeidel, Solver::ConjugateGradient] {
        let s = solve(&network, solver, &capped).unwrap();
        assert!(!s.converged && s.residual > OPTIONS.tolerance, "{}", solver.name());
        assert_eq!(s.iterations, 5);
    }
}

#[test]
fn backbone_and_rank_correlation() {
    // In the dangling example, only the two backbone contacts carry current.
    let network = hand_network(
        vec![(0, 1, 1.0), (1, 2, 1.0), (1, 6, 1.0), (6, 7, 1.0)],
        8,
        vec![0],
        vec![2],
    );
    let s = solve(&network, Solver::Direct, &OPTIONS).unwrap();
    let b = backbone(&network, &s, 0.01);
    assert!((b.contact_fraction - 0.5).abs() < 1e-12);
    assert!((b.particle_fraction - 3.0 / 8.0).abs() < 1e-12);
    assert!((rank_correlation(&[1.0, 5.0, 2.0, 9.0], &[10.0, 50.0, 20.0, 90.0]) - 1.0).abs() < 1e-12);
    assert!((rank_correlation(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
}

#[test]
fn chains_of_two_contact_particles_are_series_resistors_with_linear_potentials() {
    // Bottom 0, top 1. Chain A: 0-2-3-1 with 1, 2, 3 S (R = 1 + 1/2 + 1/3 ohm);
    // chain B: 0-4-1 with 2, 2 S (R = 1 ohm), meeting a direct edge 0-1 of
    // 0.5 S in parallel; a loop 5-6 hangs off node 3 (3-5, 5-6, 6-3) and
    // carries nothing. dV = 3 V, H = 2 m, S = 4 m^2.
    let network = hand_network(
        vec![
            (0, 2, 1.0),
            (2, 3, 2.0),
            (3, 1, 3.0),
            (0, 4, 2.0),
            (4, 1, 2.0),
            (0, 1, 0.5),
            (3, 5, 1.0),
            (5, 6, 1.0),
            (6, 3, 1.0),
        ],
        7,
        vec![0],
        vec![1],
    );
    let chain_a = 1.0 + 0.5 + 1.0 / 3.0;
    let conductance = 1.0 / chain_a + 1.0 + 0.5;
    let expected = 3.0 * conductance * 2.0 / (4.0 * 3.0);
    for solver in Solver::ALL {
        let s = solve(&network, solver, &OPTIONS).unwrap();
        assert!(
            (s.sigma_eff / expected - 1.0).abs() < 1e-12,
            "{}: {}",
            solver.name(),
            s.sigma_eff
        );
        // Along chain A the potential rises with the resistance from the bottom.
        let current = 3.0 / chain_a;
        assert!((s.potentials[2] - current * 1.0).abs() < 1e-12, "{}", solver.name());
        assert!((s.potentials[3] - current * 1.5).abs() < 1e-12);
        assert!((s.potentials[4] - 1.5).abs() < 1e-12);
        // The loop sits at node 3's potential and carries no current.
        assert!((s.potentials[5] - s.potentials[3]).abs() < 1e-12 && (s.potentials[6] - s.potentials[3]).abs() < 1e-12);
        assert!(s.currents[6].abs() < 1e-12 && s.currents[7].abs() < 1e-12);
        assert!(
            (s.currents[1].abs() - current).abs() < 1e-12,
            "the chain's current in every contact"
        );
    }
}

#[test]
fn the_solvers_agree_on_a_loose_network_of_mostly_chains() {
    // Bond probability 0.4 on a cubic lattice: mean coordination 2.4, as the
    // loose bench network; most kept nodes have two contacts.
    let network = lattice_network(16, 0.4, 5);
    let gauss_seidel = solve(&network, Solver::GaussSeidel, &OPTIONS).unwrap();
    for solver in [Solver::Direct, Solver::ConjugateGradient] {
        let s = solve(&network, solver, &OPTIONS).unwrap();
        assert!(
            (s.sigma_eff / gauss_seidel.sigma_eff - 1.0).abs() < 1e-8,
            "{}: {} vs {}",
            solver.name(),
            s.sigma_eff,
            gauss_seidel.sigma_eff
        );
        for (v, (a, b)) in s.potentials.iter().zip(&gauss_seidel.potentials).enumerate() {
            assert!(
                (a.is_nan() && b.is_nan()) || (a - b).abs() < 1e-8,
                "node {v}: {a} vs {b}"
            );
        }
    }
}
