//! `dustcake conductivity`: effective conductivity of a packing (or a test
//! network) by nodal analysis, per solver, with what was removed and the
//! current-carrying backbone.

use std::io::{Read, Write};
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use serde_json::{Value, json};

use super::analyze::{AnalyzeFormat, PackingInput};
use super::{Outcome, write_atomically};
use crate::network::{self, Conductance, Network, Reference, SolveOptions, Solver};
use crate::units;

/// Solvers on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SolverChoice {
    /// Gauss-Seidel sweeps, as in the thesis.
    GaussSeidel,
    /// Conjugate gradients, Jacobi preconditioner.
    Cg,
    /// Sparse Cholesky (faer).
    Direct,
    /// All three.
    All,
}

/// Contact conductance laws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ConductanceChoice {
    /// Eq. 6.3: d_c sigma_m.
    Contact,
    /// Eq. 5.8: d_c sigma_v + pi sigma_s / ln(d / d_c).
    VolumeSurface,
}

/// Arguments of `dustcake conductivity`.
#[derive(Debug, Clone, Args)]
pub struct ConductivityArgs {
    /// The packing (or --network).
    #[command(flatten)]
    pub input: PackingInput,
    /// A test network folder (meta.toml, electrodes.csv, edges.csv.gz), as in shared/bench/network.
    #[arg(long, value_name = "DIR", conflicts_with = "particles")]
    pub network: Option<PathBuf>,
    /// Solver(s).
    #[arg(long, value_enum, default_value_t = SolverChoice::Direct)]
    pub solver: SolverChoice,
    /// Contact conductance law.
    #[arg(long, value_enum, default_value_t = ConductanceChoice::Contact)]
    pub conductance: ConductanceChoice,
    /// Particle (material) conductivity for Eq. 6.3, e.g. 1e-7S/m.
    #[arg(long, default_value = "1e-7S/m", allow_hyphen_values = true, value_parser = |t: &str| units::parse_positive(t, units::CONDUCTIVITY))]
    pub sigma_particle: f64,
    /// Volume conductivity for Eq. 5.8 (default: the particle conductivity).
    #[arg(long, allow_hyphen_values = true, value_parser = |t: &str| units::parse_positive(t, units::CONDUCTIVITY))]
    pub sigma_volume: Option<f64>,
    /// Surface conductivity for Eq. 5.8 [S].
    #[arg(long, default_value_t = 0.0)]
    pub sigma_surface: f64,
    /// Relative residual the iterative solvers must reach.
    #[arg(long, default_value_t = 1e-12)]
    pub tolerance: f64,
    /// Iteration cap of the iterative solvers.
    #[arg(long, default_value_t = 1_000_000)]
    pub max_iterations: usize,
    /// Draw the depth profiles and the potential against height (SVG).
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = AnalyzeFormat::Table)]
    pub format: AnalyzeFormat,
}

/// Reads a test network folder (meta.toml, electrodes.csv, edges.csv.gz or edges.csv).
pub fn read_bench_network(dir: &std::path::Path) -> anyhow::Result<(Network, Reference)> {
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).with_context(|| format!("cannot read '{}'", dir.join(name).display()))
    };
    let meta = read("meta.toml")?;
    let electrodes = read("electrodes.csv")?;
    let mut edges = String::new();
    let gz = dir.join("edges.csv.gz");
    if gz.exists() {
        flate2::read::GzDecoder::new(std::fs::File::open(&gz)?)
            .read_to_string(&mut edges)
            .with_context(|| format!("cannot decompress '{}'", gz.display()))?;
    } else {
        edges = read("edges.csv")?;
    }
    Network::from_bench_text(&meta, &electrodes, &edges).map_err(|e| anyhow::anyhow!("in '{}': {e}", dir.display()))
}

/// Runs `conductivity`.
pub fn run(args: &ConductivityArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    if !(args.tolerance.is_finite() && args.tolerance > 0.0) {
        bail!("--tolerance is {}, but it must be positive", args.tolerance);
    }
    let options = SolveOptions {
        tolerance: args.tolerance,
        max_iterations: args.max_iterations,
        check_every: 20,
    };
    // The network, with what a packing adds: removed-above count, force proxy, heights.
    let (net, reference, packing_parts) = if let Some(dir) = &args.network {
        let (net, reference) = read_bench_network(dir)?;
        (net, Some(reference), None)
    } else {
        let (packing, youngs, _) = super::analyze::load(&args.input)?;
        packing.validate().context(super::analyze::ROW_NOTE)?;
        let correction = youngs.map_or(1.0, |sim| (sim / args.input.youngs_real).powf(args.input.exponent));
        let conductance = match args.conductance {
            ConductanceChoice::Contact => Conductance::Contact {
                sigma_m: args.sigma_particle,
            },
            ConductanceChoice::VolumeSurface => Conductance::VolumeSurface {
                sigma_v: args.sigma_volume.unwrap_or(args.sigma_particle),
                sigma_s: args.sigma_surface,
            },
        };
        let built = Network::from_packing(&packing, conductance, correction)?;
        let d = packing.median_diameter();
        let profiles = packing.depth_profiles(2.0 * d, 1.01);
        (built.network.clone(), None, Some((built, profiles)))
    };
    let solvers: Vec<Solver> = match args.solver {
        SolverChoice::GaussSeidel => vec![Solver::GaussSeidel],
        SolverChoice::Cg => vec![Solver::ConjugateGradient],
        SolverChoice::Direct => vec![Solver::Direct],
        SolverChoice::All => Solver::ALL.to_vec(),
    };
    let mut solutions = Vec::new();
    for solver in solvers {
        solutions.push(network::solve(&net, solver, &options)?);
    }
    let best = solutions
        .iter()
        .find(|s| s.solver == Solver::Direct)
        .or(solutions.first())
        .context("no solver ran")?;
    let backbone = network::backbone(&net, best, 0.01);
    let correlation = packing_parts.as_ref().map(|(built, _)| {
        let currents: Vec<f64> = best.currents.iter().map(|c| c.abs()).collect();
        network::rank_correlation(&built.force_proxy, &currents)
    });
    if let (Some(path), Some((built, profiles))) = (&args.svg, &packing_parts) {
        let potentials: Vec<(f64, f64)> = best
            .potentials
            .iter()
            .zip(&built.heights)
            .filter(|(v, _)| v.is_finite())
            .map(|(v, h)| (*h, *v))
            .collect();
        let title = format!("nodal analysis: sigma_eff = {:.4e} S/m", best.sigma_eff);
        write_atomically(
            path,
            crate::plot::conductivity_svg(&title, &potentials, profiles)?.as_bytes(),
        )?;
        eprintln!("dustcake: wrote the profiles to {}", path.display());
    }
    let unconverged: Vec<&str> = solutions
        .iter()
        .filter(|s| !s.converged)
        .map(|s| s.solver.name())
        .collect();
    match args.format {
        AnalyzeFormat::Json => {
            let per_solver: Vec<Value> = solutions
                .iter()
                .map(|s| {
                    json!({
                        "solver": s.solver.name(),
                        "sigma_eff_s_per_m": s.sigma_eff,
                        "residual": s.residual,
                        "iterations": s.iterations,
                        "seconds": s.seconds,
                        "converged": s.converged,
                    })
                })
                .collect();
            let value = json!({
                "sigma_eff_s_per_m": best.sigma_eff,
                "resistivity_ohm_cm": units::ohm_m_to_ohm_cm(1.0 / best.sigma_eff),
                "conducting_depth_m": net.conducting_depth_m,
                "area_m2": net.area_m2,
                "removed_particles": best.removed_floating,
                "dangling_removed": best.removed_dangling,
                "above_top_plane": packing_parts.as_ref().map(|(b, _)| b.above_top),
                "backbone_fraction": backbone.particle_fraction,
                "backbone_contact_fraction": backbone.contact_fraction,
                "force_current_rank_correlation": correlation,
                "no_path": best.no_path,
                "reference_sigma_eff_s_per_m": reference.and_then(|r| r.sigma_eff_s_per_m),
                "solvers": per_solver,
            });
            serde_json::to_writer_pretty(&mut *out, &value)?;
            writeln!(out)?;
        }
        AnalyzeFormat::Table => {
            if let Some(reason) = &best.no_path {
                writeln!(out, "sigma_eff = 0 S/m: {reason}")?;
            }
            writeln!(
                out,
                "conducting depth H    {:.4e} m over {:.4e} m2, dV {} V",
                net.conducting_depth_m, net.area_m2, net.delta_v
            )?;
            writeln!(
                out,
                "removed               {} not joined to both electrodes, {} in dangling trees{}",
                best.removed_floating,
                best.removed_dangling,
                packing_parts.as_ref().map_or(String::new(), |(b, _)| format!(
                    ", {} above the top-electrode plane",
                    b.above_top
                ))
            )?;
            writeln!(
                out,
                "backbone              {:.1} % of particles, {:.1} % of contacts carry more than 1 % of the mean contact current",
                100.0 * backbone.particle_fraction,
                100.0 * backbone.contact_fraction
            )?;
            if let Some(rho) = correlation {
                writeln!(out, "force-current rank correlation {rho:.3} (Spearman, contacts)")?;
            }
            if let Some(expected) = reference.and_then(|r| r.sigma_eff_s_per_m) {
                writeln!(out, "reference sigma_eff   {expected:.10e} S/m")?;
            }
            writeln!(
                out,
                "{:<13} {:>18} {:>17} {:>10} {:>10} {:>10}",
                "solver", "sigma_eff [S/m]", "res. [ohm cm]", "residual", "iterations", "time [s]"
            )?;
            for s in &solutions {
                writeln!(
                    out,
                    "{:<13} {:>18.10e} {:>17.4e} {:>10.2e} {:>10} {:>10.3}{}",
                    s.solver.name(),
                    s.sigma_eff,
                    units::ohm_m_to_ohm_cm(1.0 / s.sigma_eff),
                    s.residual,
                    s.iterations,
                    s.seconds,
                    if s.converged {
                        ""
                    } else {
                        "  NOT CONVERGED: tolerance not reached"
                    }
                )?;
            }
        }
    }
    if !unconverged.is_empty() {
        eprintln!(
            "dustcake: {} did not reach the tolerance {:e}; its residual is shown",
            unconverged.join(", "),
            args.tolerance
        );
        return Ok(Outcome::Partial);
    }
    Ok(Outcome::Complete)
}
