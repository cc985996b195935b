//! `dustcake runs list|show|verify|rerun|rm|import`: the run store.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use serde_json::{Value, json};

use super::Outcome;
use super::analyze::{AnalyzeFormat, Normal, read_packing_file};
use crate::store::{self, Listed, Manifest, Source};
use crate::units::{self, LENGTH_DISPLAY, Pretty};

/// `dustcake runs ...`.
#[derive(Debug, Clone, Subcommand)]
pub enum RunsCommand {
    /// Every stored run, with its status and main measurements; damaged and partial ones say why.
    List(ListArgs),
    /// One run's manifest: scene, timings, measurements by depth.
    Show(ShowArgs),
    /// Check files against their checksums and derive the measurements again from the particles.
    Verify(VerifyArgs),
    /// Repeat a stored run's scene and seed and report whether the result is identical.
    Rerun(RerunArgs),
    /// Remove runs (whole, damaged or partial).
    Rm(RmArgs),
    /// Store a LIGGGHTS/LAMMPS dump (or a particle CSV) as a run, marked with its source.
    Import(ImportArgs),
}

/// The store, shared by every `runs` command.
#[derive(Debug, Clone, Args)]
pub struct StoreArg {
    /// The run store.
    #[arg(long, default_value = "data/runs", value_name = "DIR")]
    pub data: PathBuf,
}

/// Arguments of `runs list`.
#[derive(Debug, Clone, Args)]
pub struct ListArgs {
    #[command(flatten)]
    store: StoreArg,
    /// Output format.
    #[arg(long, value_enum, default_value_t = AnalyzeFormat::Table)]
    format: AnalyzeFormat,
}

/// Arguments of `runs show`.
#[derive(Debug, Clone, Args)]
pub struct ShowArgs {
    /// The run's id.
    id: String,
    #[command(flatten)]
    store: StoreArg,
    /// Output format.
    #[arg(long, value_enum, default_value_t = AnalyzeFormat::Table)]
    format: AnalyzeFormat,
}

/// Arguments of `runs verify`.
#[derive(Debug, Clone, Args)]
pub struct VerifyArgs {
    /// Runs to verify (default: all).
    ids: Vec<String>,
    #[command(flatten)]
    store: StoreArg,
}

/// Arguments of `runs rerun`.
#[derive(Debug, Clone, Args)]
pub struct RerunArgs {
    /// The run's id.
    id: String,
    #[command(flatten)]
    store: StoreArg,
    /// Worker threads (default: the stored run's).
    #[arg(long)]
    threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Arguments of `runs rm`.
#[derive(Debug, Clone, Args)]
pub struct RmArgs {
    /// Runs to remove.
    #[arg(required = true)]
    ids: Vec<String>,
    #[command(flatten)]
    store: StoreArg,
}

/// Codes a dump can come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ImportSource {
    /// LIGGGHTS.
    Liggghts,
    /// LAMMPS.
    Lammps,
}

/// Arguments of `runs import`.
#[derive(Debug, Clone, Args)]
pub struct ImportArgs {
    /// The dump (`dump custom` with x y z radius) or particle CSV.
    file: PathBuf,
    /// The code that made it.
    #[arg(long, value_enum)]
    source: ImportSource,
    /// The run's id in the store.
    #[arg(long)]
    id: String,
    /// Periodic sides, e.g. 200um,200um.
    #[arg(long = "box", value_name = "LX,LZ")]
    box_sides: String,
    /// The field the packing formed under, e.g. 1e5V/m.
    #[arg(long, value_parser = |t: &str| units::parse_positive(t, units::FIELD), allow_hyphen_values = true)]
    field: f64,
    /// The axis normal to the plate in the file (LIGGGHTS/LAMMPS: z).
    #[arg(long, value_enum, default_value_t = Normal::Z)]
    normal: Normal,
    /// The simulated Young's modulus [Pa], for the contact-diameter correction.
    #[arg(long)]
    youngs_simulated: Option<f64>,
    #[command(flatten)]
    store: StoreArg,
}

/// Runs `runs`.
pub fn run(command: &RunsCommand, out: &mut impl Write) -> anyhow::Result<Outcome> {
    match command {
        RunsCommand::List(args) => list(args, out),
        RunsCommand::Show(args) => show(args, out),
        RunsCommand::Verify(args) => verify(args, out),
        RunsCommand::Rerun(args) => rerun(args, out),
        RunsCommand::Rm(args) => rm(args, out),
        RunsCommand::Import(args) => import(args, out),
    }
}

fn summary(listed: &Listed) -> Value {
    match &listed.manifest {
        Ok(m) => {
            let x = m.measurements.as_ref();
            json!({
                "id": m.id,
                "status": m.status,
                "source": m.source.name(),
                "usable": listed.usable().is_ok(),
                "skip_reason": listed.usable().err(),
                "seed": m.seed,
                "particles": m.particles,
                "diameter_m": m.diameter_m,
                "field_v_per_m": m.field_v_per_m,
                "steps": m.steps,
                "wall_time_s": m.wall_time_s,
                "packing_fraction": x.map(|x| x.packing_fraction),
                "coordination_number": x.map(|x| x.coordination_number),
                "contact_diameter_surface_m": x.map(|x| x.contact_diameter_surface_m),
                "sigma_eff_10d_relative": x.and_then(|x| x.sigma_eff_10d_relative),
                "backbone_fraction": x.and_then(|x| x.backbone_fraction),
                "code_version": m.code_version,
            })
        }
        Err(reason) => json!({
            "id": listed.id,
            "status": if reason.starts_with("partial") { "partial" } else { "damaged" },
            "usable": false,
            "skip_reason": reason,
            "diameter_m": null,
            "field_v_per_m": null,
            "packing_fraction": null,
        }),
    }
}

fn list(args: &ListArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let listed = store::list(&args.store.data)?;
    match args.format {
        AnalyzeFormat::Json => {
            let rows: Vec<Value> = listed.iter().map(summary).collect();
            serde_json::to_writer_pretty(&mut *out, &rows)?;
            writeln!(out)?;
        }
        AnalyzeFormat::Table => {
            if listed.is_empty() {
                writeln!(out, "no runs in '{}'", args.store.data.display())?;
                return Ok(Outcome::Complete);
            }
            writeln!(
                out,
                "{:<32} {:<11} {:>9} {:>9} {:>9} {:>7} {:>10} {:>11}",
                "id", "status", "d", "E [V/m]", "steps", "rho", "z", "sigma/sm"
            )?;
            for l in &listed {
                match &l.manifest {
                    Ok(m) => {
                        let x = m.measurements.as_ref();
                        let f = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |v| format!("{v:.p$}"));
                        writeln!(
                            out,
                            "{:<32} {:<11} {:>9} {:>9.1e} {:>9} {:>7} {:>10} {:>11}{}",
                            m.id,
                            m.status,
                            Pretty(m.diameter_m, LENGTH_DISPLAY).to_string(),
                            m.field_v_per_m,
                            m.steps,
                            f(x.map(|x| x.packing_fraction), 4),
                            f(x.map(|x| x.coordination_number), 3),
                            x.and_then(|x| x.sigma_eff_10d_relative)
                                .map_or("-".to_string(), |v| format!("{v:.3e}")),
                            match (m.source, l.usable()) {
                                (_, Err(reason)) => format!("  (skipped by calibration: {reason})"),
                                (Source::Dustcake, Ok(_)) => String::new(),
                                (source, Ok(_)) => format!("  (imported from {})", source.name()),
                            }
                        )?;
                    }
                    Err(reason) => writeln!(out, "{:<32} {reason}", l.id)?,
                }
            }
            let usable = listed.iter().filter(|l| l.usable().is_ok()).count();
            writeln!(out, "{} runs, {usable} usable for calibration", listed.len())?;
        }
    }
    Ok(Outcome::Complete)
}

fn open(store_arg: &StoreArg, id: &str) -> anyhow::Result<(PathBuf, Manifest)> {
    let folder = store::folder(&store_arg.data, id)?;
    let manifest = store::open(&folder)?;
    Ok((folder, manifest))
}

fn show(args: &ShowArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let (_, m) = open(&args.store, &args.id)?;
    match args.format {
        AnalyzeFormat::Json => {
            serde_json::to_writer_pretty(&mut *out, &m)?;
            writeln!(out)?;
        }
        AnalyzeFormat::Table => {
            writeln!(out, "run                  {}", m.id)?;
            writeln!(
                out,
                "status               {}{}",
                m.status,
                m.error.as_deref().map(|e| format!(" ({e})")).unwrap_or_default()
            )?;
            writeln!(out, "source               {} ({})", m.source.name(), m.code_version)?;
            writeln!(out, "created              {}", m.created)?;
            writeln!(
                out,
                "scene                d = {}, E = {:e} V/m, {} particles, seed {}",
                Pretty(m.diameter_m, LENGTH_DISPLAY),
                m.field_v_per_m,
                m.particles,
                m.seed.map_or("-".to_string(), |s| s.to_string())
            )?;
            writeln!(
                out,
                "box                  {} x {}",
                Pretty(m.box_x_m, LENGTH_DISPLAY),
                Pretty(m.box_z_m, LENGTH_DISPLAY)
            )?;
            if m.steps > 0 {
                writeln!(
                    out,
                    "cost                 {} steps of {:.3e} s ({:.4e} s simulated) in {:.1} s wall on {} threads, {:.3e} particle-steps/s",
                    m.steps, m.time_step_s, m.simulated_time_s, m.wall_time_s, m.threads, m.particle_steps_per_second
                )?;
            }
            if let Some(t) = &m.timing {
                writeln!(
                    out,
                    "time went to         list builds {:.2} s, hand-overs {:.2} s; pair pass {:.2}, particle pass {:.2}, barrier waits {:.2} worker-s",
                    t.neighbour_build_s,
                    t.segment_setup_s,
                    t.pair_pass_worker_s,
                    t.particle_pass_worker_s,
                    t.barrier_wait_worker_s
                )?;
                if t.listed_pair_steps > 0 || t.free_particle_steps > 0 || t.gathered_particle_steps > 0 {
                    let steps = m.steps as f64;
                    let share = |count: u64| 100.0 * count as f64 / (steps * m.particles as f64);
                    writeln!(
                        out,
                        "work                 {:.0} listed pairs a step, {:.0} of them touching; particle-steps {:.1} % free, {:.1} % gathering pair forces",
                        t.listed_pair_steps as f64 / steps,
                        t.touching_pair_steps as f64 / steps,
                        share(t.free_particle_steps),
                        share(t.gathered_particle_steps)
                    )?;
                }
            }
            match &m.measurements {
                None => writeln!(
                    out,
                    "measurements         none: {}",
                    m.measurement_error.as_deref().unwrap_or("not derived")
                )?,
                Some(x) => {
                    writeln!(out, "height               {}", Pretty(x.height_m, LENGTH_DISPLAY))?;
                    writeln!(out, "packing fraction     {:.4}", x.packing_fraction)?;
                    writeln!(out, "coordination number  {:.3}", x.coordination_number)?;
                    writeln!(
                        out,
                        "contact diameter     {} at the surface (x {:.4} modulus correction), growing {:.3e} per diameter of depth",
                        Pretty(x.contact_diameter_surface_m, LENGTH_DISPLAY),
                        x.contact_correction,
                        x.contact_diameter_depth_slope
                    )?;
                    match x.sigma_eff_10d_relative {
                        Some(s) => writeln!(out, "sigma_eff / sigma_m  {s:.4e} at H = 10 d")?,
                        None => writeln!(out, "sigma_eff / sigma_m  - (the packing is thinner than 10 d / 0.9)")?,
                    }
                    if let Some(b) = x.backbone_fraction {
                        writeln!(
                            out,
                            "backbone             {:.1} % of the H = 10 d cake's particles",
                            100.0 * b
                        )?;
                    }
                    writeln!(out, "by depth:")?;
                    for (h, s) in x.sigma_eff_by_depth.depth_m.iter().zip(&x.sigma_eff_by_depth.value) {
                        writeln!(
                            out,
                            "  cake depth {:>10}  sigma_eff / sigma_m {s:.4e}",
                            Pretty(*h, LENGTH_DISPLAY).to_string()
                        )?;
                    }
                    let c = &x.contact_diameter_by_depth;
                    for ((h, dc), n) in c.depth_m.iter().zip(&c.value).zip(&c.count) {
                        writeln!(
                            out,
                            "  depth {:>10} below the top  contact diameter {} ({n} contacts)",
                            Pretty(*h, LENGTH_DISPLAY).to_string(),
                            Pretty(*dc, LENGTH_DISPLAY)
                        )?;
                    }
                }
            }
        }
    }
    Ok(Outcome::Complete)
}

fn verify(args: &VerifyArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let root = &args.store.data;
    let ids: Vec<String> = if args.ids.is_empty() {
        store::list(root)?.into_iter().map(|l| l.id).collect()
    } else {
        args.ids.clone()
    };
    if ids.is_empty() {
        bail!("there are no runs in '{}' to verify", root.display());
    }
    let mut bad = 0;
    for id in &ids {
        let verdict = (|| -> anyhow::Result<String> {
            let folder = store::folder(root, id)?;
            let (manifest, packing) = store::load_packing(&folder)?;
            match (
                &manifest.measurements,
                store::measure(&packing, manifest.youngs_modulus_sim_pa),
            ) {
                (Some(stored), Ok(derived)) => match store::measure::first_difference(stored, &derived, 1e-9) {
                    None => Ok("ok: files match their checksums and the measurements derive again".to_string()),
                    Some(difference) => bail!("measurements differ: {difference}"),
                },
                (None, Err(_)) => Ok("ok: files match their checksums (no measurements, as stored)".to_string()),
                (None, Ok(_)) => bail!("the particles give measurements but none are stored"),
                (Some(_), Err(e)) => bail!("measurements are stored but the particles give none: {e}"),
            }
        })();
        match verdict {
            Ok(text) => writeln!(out, "{id:<32} {text}")?,
            Err(e) => {
                bad += 1;
                writeln!(out, "{id:<32} FAILED: {e:#}")?;
            }
        }
    }
    writeln!(out, "{} of {} runs verified", ids.len() - bad, ids.len())?;
    Ok(if bad > 0 { Outcome::Partial } else { Outcome::Complete })
}

fn rerun(args: &RerunArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let (folder, manifest) = open(&args.store, &args.id)?;
    let Some(scene) = &manifest.scene else {
        bail!(
            "run '{}' was imported from {}; it has no scene to repeat",
            manifest.id,
            manifest.source.name()
        );
    };
    let threads = args.threads.unwrap_or(manifest.threads.max(1));
    let cancel = super::dem::cancel_on_ctrl_c();
    let bar = super::dem::run_bar(args.quiet);
    let steps = (manifest.status == "steps-done").then_some(manifest.steps);
    let again = super::dem::execute(scene, None, steps, threads, &cancel, &mut |p| {
        super::dem::show_progress(&bar, p)
    })?;
    bar.finish_and_clear();
    if again.status == "cancelled" {
        bail!(
            "the rerun was cancelled after {} steps; nothing compared",
            again.sim.steps
        );
    }
    let (_, files) = super::dem::to_stored(&manifest.id, &again);
    let stored = store::read_text(&folder, store::PARTICLES)?;
    writeln!(
        out,
        "rerun of {} on {}: {} after {} steps in {:.1} s (stored: {} after {} steps on {})",
        manifest.id,
        super::dem::workers_sentence(again.threads, threads),
        again.status,
        again.sim.steps,
        again.wall_s,
        manifest.status,
        manifest.steps,
        super::dem::workers_sentence(manifest.threads, manifest.threads)
    )?;
    if stored == files.particles_csv && again.sim.steps == manifest.steps {
        writeln!(
            out,
            "identical: every position, radius and velocity is bit for bit the stored one"
        )?;
        Ok(Outcome::Complete)
    } else {
        let differing = stored
            .lines()
            .zip(files.particles_csv.lines())
            .skip(1)
            .position(|(a, b)| a != b)
            .map_or("the step counts differ".to_string(), |k| {
                format!("particle {k} differs first")
            });
        writeln!(out, "DIFFERENT: {differing}")?;
        Ok(Outcome::Partial)
    }
}

fn rm(args: &RmArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    for id in &args.ids {
        store::remove(&args.store.data, id)?;
        writeln!(out, "removed {}", args.store.data.join(id).display())?;
    }
    Ok(Outcome::Complete)
}

fn import(args: &ImportArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let parts: Vec<&str> = args.box_sides.split(',').collect();
    if parts.len() != 2 {
        bail!("--box '{}' must be two lengths, LX,LZ", args.box_sides);
    }
    let box_x_m = units::parse_positive(parts[0], units::LENGTH)?;
    let box_z_m = units::parse_positive(parts[1], units::LENGTH)?;
    let (positions, radii) = read_packing_file(&args.file, args.normal)?;
    let packing = crate::analysis::Packing {
        positions,
        radii,
        box_x_m,
        box_z_m,
    };
    packing.validate().context(super::analyze::ROW_NOTE)?;
    let (measurements, measurement_error) = match store::measure(&packing, args.youngs_simulated) {
        Ok(m) => (Some(m), None),
        Err(e) => (None, Some(e.to_string())),
    };
    let source = match args.source {
        ImportSource::Liggghts => Source::Liggghts,
        ImportSource::Lammps => Source::Lammps,
    };
    let mut manifest = Manifest::imported(&args.id, source, args.field, &packing, args.youngs_simulated);
    manifest.measurements = measurements;
    manifest.measurement_error = measurement_error;
    let files = store::RunFiles::particles_only(&packing);
    let path = store::write_run(&args.store.data, &manifest, &files, false)?;
    writeln!(
        out,
        "imported {} particles from {} as run '{}' ({}); {}",
        manifest.particles,
        args.file.display(),
        manifest.id,
        path.display(),
        match (&manifest.measurements, &manifest.measurement_error) {
            (Some(m), _) => format!("packing fraction {:.4}", m.packing_fraction),
            (None, Some(e)) => format!("no measurements: {e}"),
            (None, None) => String::new(),
        }
    )?;
    Ok(Outcome::Complete)
}
