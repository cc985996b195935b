//! `dustcake dem run`: a DEM run with a progress bar; Ctrl-C cancels
//! cleanly. The output folder is written aside and renamed into place, so
//! a killed run never leaves a folder that looks whole.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use std::time::Instant;

use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};

use super::Outcome;
use crate::analysis::Packing;
use crate::dem::{DemError, DemScene, FieldShape, HistorySample, Simulation, SizeDistribution};
use crate::store;
use crate::units;

/// `dustcake dem ...`.
#[derive(Debug, Clone, Subcommand)]
pub enum DemCommand {
    /// Form a packing under a field and write it to a folder.
    Run(DemRunArgs),
}

/// Field shapes on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ShapeChoice {
    /// The same field everywhere.
    Uniform,
    /// Circular (Table 4.2).
    Circular,
    /// Rectangular (Table 4.2).
    Rectangular,
    /// Elliptical (Table 4.2).
    Elliptical,
}

fn positive(kind: units::Kind) -> impl Fn(&str) -> Result<f64, units::UnitError> + Clone {
    move |text| units::parse_positive(text, kind)
}

fn non_negative_number(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v >= 0.0 && v.is_finite() => Ok(v),
        _ => Err(format!("'{text}' is not a number at or above zero")),
    }
}

/// Arguments of `dustcake dem run`. Scene values override the preset's.
#[derive(Debug, Clone, Args)]
pub struct DemRunArgs {
    /// A DEM scene (TOML); without one, the thesis's defaults.
    #[arg(long, value_name = "FILE")]
    pub preset: Option<PathBuf>,
    /// Particle diameter (monodisperse), or the median with --gsd.
    #[arg(long, value_parser = positive(units::LENGTH), allow_hyphen_values = true)]
    pub diameter: Option<f64>,
    /// Geometric standard deviation of a log-normal size distribution (> 1).
    #[arg(long)]
    pub gsd: Option<f64>,
    /// Imposed (peak) field, e.g. 1e5V/m.
    #[arg(long, value_parser = positive(units::FIELD), allow_hyphen_values = true)]
    pub field: Option<f64>,
    /// Field shape over the plate.
    #[arg(long, value_enum)]
    pub field_shape: Option<ShapeChoice>,
    /// Arrangement k = a/A of a non-uniform field (Eq. 4.4).
    #[arg(long)]
    pub arrangement: Option<f64>,
    /// Aspect ratio a/b of an elliptical or rectangular field.
    #[arg(long)]
    pub aspect: Option<f64>,
    /// Number of particles.
    #[arg(long)]
    pub particles: Option<usize>,
    /// Random seed of the arrangement.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Hamaker constant [J]; 0 switches van der Waals off.
    #[arg(long, value_parser = non_negative_number)]
    pub hamaker: Option<f64>,
    /// Coefficient of restitution.
    #[arg(long)]
    pub restitution: Option<f64>,
    /// Simulated Young's modulus [Pa].
    #[arg(long)]
    pub youngs_modulus: Option<f64>,
    /// Sliding friction coefficient.
    #[arg(long, value_parser = non_negative_number)]
    pub sliding_friction: Option<f64>,
    /// Rolling friction coefficient.
    #[arg(long, value_parser = non_negative_number)]
    pub rolling_friction: Option<f64>,
    /// Box side in diameters.
    #[arg(long)]
    pub box_side: Option<f64>,
    /// Initial solid fraction.
    #[arg(long)]
    pub solid_fraction: Option<f64>,
    /// Time step as a fraction of the Rayleigh time.
    #[arg(long)]
    pub time_step_fraction: Option<f64>,
    /// Leave out the image force.
    #[arg(long)]
    pub no_image_force: bool,
    /// Start from these particles (CSV with header x,y,z,radius in metres,
    /// y normal to the plate; extra columns ignored) at rest, instead of a
    /// random arrangement.
    #[arg(long, value_name = "FILE")]
    pub initial: Option<PathBuf>,
    /// Run exactly this many steps and stop (for benchmarks).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Output folder (must not exist).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

impl DemRunArgs {
    /// The scene after overrides.
    pub fn scene(&self) -> anyhow::Result<DemScene> {
        let mut scene = match &self.preset {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read DEM scene '{}'", path.display()))?;
                DemScene::from_toml_str(&text).with_context(|| format!("cannot use DEM scene '{}'", path.display()))?
            }
            None => DemScene::default(),
        };
        let median = self.diameter.unwrap_or(scene.sizes.median_m());
        scene.sizes = match (self.gsd, scene.sizes) {
            (Some(gsd), _) => SizeDistribution::LogNormal {
                median_m: median,
                geometric_std: gsd,
            },
            (None, SizeDistribution::LogNormal { geometric_std, .. }) => SizeDistribution::LogNormal {
                median_m: median,
                geometric_std,
            },
            (None, SizeDistribution::Monodisperse { .. }) => SizeDistribution::Monodisperse { diameter_m: median },
        };
        let set = |slot: &mut f64, value: Option<f64>| {
            if let Some(value) = value {
                *slot = value;
            }
        };
        set(&mut scene.field.field_v_per_m, self.field);
        set(&mut scene.field.arrangement_k, self.arrangement);
        set(&mut scene.field.aspect_ratio, self.aspect);
        set(&mut scene.material.hamaker_j, self.hamaker);
        set(&mut scene.material.restitution, self.restitution);
        set(&mut scene.material.youngs_modulus_pa, self.youngs_modulus);
        set(&mut scene.material.sliding_friction, self.sliding_friction);
        set(&mut scene.material.rolling_friction, self.rolling_friction);
        set(&mut scene.box_side_diameters, self.box_side);
        set(&mut scene.initial_solid_fraction, self.solid_fraction);
        set(&mut scene.run.time_step_fraction, self.time_step_fraction);
        if let Some(shape) = self.field_shape {
            scene.field.shape = match shape {
                ShapeChoice::Uniform => FieldShape::Uniform,
                ShapeChoice::Circular => FieldShape::Circular,
                ShapeChoice::Rectangular => FieldShape::Rectangular,
                ShapeChoice::Elliptical => FieldShape::Elliptical,
            };
        }
        if self.no_image_force {
            scene.field.image_force = false;
        }
        if let Some(n) = self.particles {
            scene.particles = n;
        }
        if let Some(seed) = self.seed {
            scene.seed = seed;
        }
        scene.validate()?;
        Ok(scene)
    }
}

/// Reads `x,y,z,radius` columns (by header name) of a particle CSV.
pub fn read_particles(path: &Path) -> anyhow::Result<(Vec<[f64; 3]>, Vec<f64>)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read particles '{}'", path.display()))?;
    let mut lines = text.lines().enumerate();
    let (_, header) = lines.next().with_context(|| format!("'{}' is empty", path.display()))?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |name: &str| {
        names
            .iter()
            .position(|n| *n == name)
            .with_context(|| format!("'{}' has no column '{name}' in its header '{header}'", path.display()))
    };
    let columns = [column("x")?, column("y")?, column("z")?, column("radius")?];
    let mut positions = Vec::new();
    let mut radii = Vec::new();
    for (index, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        let mut values = [0.0; 4];
        for (value, &c) in values.iter_mut().zip(&columns) {
            *value = fields
                .get(c)
                .and_then(|f| f.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .with_context(|| {
                    format!(
                        "line {} of '{}' is not a row of numbers: '{line}'",
                        index + 1,
                        path.display()
                    )
                })?;
        }
        if values[3] <= 0.0 {
            bail!(
                "line {} of '{}' has a radius of {} m; it must be positive",
                index + 1,
                path.display(),
                values[3]
            );
        }
        positions.push([values[0], values[1], values[2]]);
        radii.push(values[3]);
    }
    if positions.is_empty() {
        bail!("'{}' holds no particles", path.display());
    }
    Ok((positions, radii))
}

/// Runs `dem`.
pub fn run(command: &DemCommand, out: &mut impl Write) -> anyhow::Result<Outcome> {
    match command {
        DemCommand::Run(args) => run_one(args, out),
    }
}

/// A finished simulation and how it ended.
pub struct Executed {
    /// The simulation in its final state.
    pub sim: Simulation,
    /// settled, not-settled, cancelled, steps-done or failed.
    pub status: String,
    /// Why it failed, if it did.
    pub error: Option<String>,
    /// Samples every 2000 steps.
    pub history: Vec<HistorySample>,
    /// Wall time of the stepping [s].
    pub wall_s: f64,
    /// Worker threads.
    pub threads: usize,
}

/// Runs `scene` (from `initial` particles at rest, or its random
/// arrangement) on `threads` workers until it ends; `progress` sees every
/// report. An unstable run ends as failed, with its reason.
pub fn execute(
    scene: &DemScene,
    initial: Option<(Vec<[f64; 3]>, Vec<f64>)>,
    steps: Option<u64>,
    threads: usize,
    cancel: &AtomicBool,
    progress: &mut (dyn FnMut(&crate::dem::Progress) + Send),
) -> anyhow::Result<Executed> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start the worker threads")?;
    pool.install(|| -> anyhow::Result<Executed> {
        let mut sim = match initial {
            Some((positions, radii)) => Simulation::from_arrangement(scene.clone(), positions, radii)?,
            None => Simulation::new(scene.clone())?,
        };
        let mut history = Vec::new();
        let start = Instant::now();
        let result = sim.run(steps, 2000, cancel, progress, &mut history);
        let wall_s = start.elapsed().as_secs_f64();
        let (status, error) = match result {
            Ok(status) => (status.name().to_string(), None),
            Err(DemError::Unstable { .. }) | Err(DemError::TimeStepTooLarge { .. }) => {
                ("failed".to_string(), result.err().map(|e| e.to_string()))
            }
            Err(other) => return Err(other.into()),
        };
        Ok(Executed {
            sim,
            status,
            error,
            history,
            wall_s,
            threads,
        })
    })
}

/// The stored form of a finished simulation: the manifest (with its
/// measurements derived, unless the run was cancelled or failed) and files.
pub fn to_stored(id: &str, run: &Executed) -> (store::Manifest, store::RunFiles) {
    let sim = &run.sim;
    let p = &sim.particles;
    let particles = p.len();
    let (measurements, measurement_error) = match run.status.as_str() {
        "settled" | "not-settled" | "steps-done" => {
            let packing = Packing {
                positions: p.position.clone(),
                radii: p.radius.clone(),
                box_x_m: sim.constants.side_x_m,
                box_z_m: sim.constants.side_z_m,
            };
            match store::measure(&packing, Some(sim.scene.material.youngs_modulus_pa)) {
                Ok(m) => (Some(m), None),
                Err(e) => (None, Some(e.to_string())),
            }
        }
        other => (None, Some(format!("the run is {other}"))),
    };
    let manifest = store::Manifest {
        schema: store::SCHEMA,
        id: id.to_string(),
        status: run.status.clone(),
        error: run.error.clone(),
        source: store::Source::Dustcake,
        code_version: store::code_version(),
        created: store::now_rfc3339(),
        seed: Some(sim.scene.seed),
        diameter_m: sim.scene.sizes.median_m(),
        field_v_per_m: sim.scene.field.field_v_per_m,
        particles,
        box_x_m: sim.constants.side_x_m,
        box_z_m: sim.constants.side_z_m,
        youngs_modulus_sim_pa: Some(sim.scene.material.youngs_modulus_pa),
        steps: sim.steps,
        simulated_time_s: sim.time_s,
        time_step_s: sim.dt(),
        wall_time_s: run.wall_s,
        cpu_time_s: run.wall_s * run.threads as f64,
        particle_steps_per_second: particles as f64 * sim.steps as f64 / run.wall_s.max(1e-9),
        threads: run.threads,
        neighbour_builds: sim.neighbours.builds,
        measurement_error,
        measurements,
        files: Default::default(),
        scene: Some(sim.scene.clone()),
    };
    let mut buffer = ryu::Buffer::new();
    let mut contacts = String::from("i,j,overlap_m,normal_force_n,tangential_force_n\n");
    for c in sim.contacts() {
        contacts.push_str(&format!("{},{},", c.i, c.j));
        contacts.push_str(buffer.format(c.overlap_m));
        contacts.push(',');
        contacts.push_str(buffer.format(c.normal_force_n));
        contacts.push(',');
        contacts.push_str(buffer.format(c.tangential_force_n));
        contacts.push('\n');
    }
    let mut history = String::from("time_s,kinetic_energy_j,max_speed_m_per_s,deposited\n");
    for h in &run.history {
        for value in [h.time_s, h.kinetic_energy_j, h.max_speed_m_per_s] {
            history.push_str(buffer.format(value));
            history.push(',');
        }
        history.push_str(&format!("{}\n", h.deposited));
    }
    let files = store::RunFiles {
        particles_csv: store::format_particles(&p.position, &p.radius, &p.velocity),
        contacts_csv: contacts,
        history_csv: history,
    };
    (manifest, files)
}

/// A progress bar of a DEM run, or a hidden one.
pub fn run_bar(quiet: bool) -> indicatif::ProgressBar {
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(1000)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] eta {eta} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

/// Shows a run's progress on its bar.
pub fn show_progress(bar: &indicatif::ProgressBar, p: &crate::dem::Progress) {
    bar.set_position((1000.0 * p.expected_fraction) as u64);
    bar.set_message(format!(
        "t = {:.3e} s, {}/{} deposited, KE {:.2e} J, v_max {:.2e} m/s",
        p.simulated_time_s, p.deposited, p.particles, p.kinetic_energy_j, p.max_speed_m_per_s
    ));
}

/// A cancellation flag set by Ctrl-C.
pub fn cancel_on_ctrl_c() -> Arc<AtomicBool> {
    let cancel = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&cancel);
    // A second Ctrl-C while writing is ignored: the folder is renamed whole or not at all.
    let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
    cancel
}

/// The default worker count: every core.
pub fn all_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Splits `--out DIR` into the store root and the run id.
pub fn root_and_id(out: &Path) -> anyhow::Result<(PathBuf, String)> {
    let root = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let id = out
        .file_name()
        .with_context(|| format!("'{}' is not a folder name", out.display()))?
        .to_string_lossy()
        .to_string();
    if !store::valid_id(&id) {
        bail!("the output folder's name '{id}' cannot name a run: use letters, digits, '-', '_' and '.'");
    }
    Ok((root, id))
}

fn run_one(args: &DemRunArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let scene = args.scene()?;
    if args.out.exists() {
        bail!(
            "the output folder '{}' exists already; choose another or remove it",
            args.out.display()
        );
    }
    let (root, id) = root_and_id(&args.out)?;
    let threads = args.threads.unwrap_or_else(all_cores);
    let cancel = cancel_on_ctrl_c();
    let bar = run_bar(args.quiet);
    let initial = args.initial.as_deref().map(read_particles).transpose()?;
    let run = execute(&scene, initial, args.steps, threads, &cancel, &mut |p| {
        show_progress(&bar, p)
    })?;
    bar.finish_and_clear();
    let (manifest, files) = to_stored(&id, &run);
    store::write_run(&root, &manifest, &files, false)?;
    writeln!(
        out,
        "{}{} after {} steps ({:.4e} s simulated) in {:.2} s wall, {:.3e} particle-steps/s on {} threads; wrote {}",
        run.status,
        run.error.as_deref().map(|e| format!(" ({e})")).unwrap_or_default(),
        run.sim.steps,
        run.sim.time_s,
        run.wall_s,
        manifest.particle_steps_per_second,
        threads,
        args.out.display()
    )?;
    if let Some(reason) = &manifest.measurement_error {
        eprintln!("dustcake: no measurements stored: {reason}");
    }
    Ok(match run.status.as_str() {
        "settled" | "steps-done" => Outcome::Complete,
        _ => Outcome::Partial,
    })
}
