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
use crate::dem::{DemError, DemScene, FieldShape, HistorySample, RollingLoad, RunStatus, Simulation, SizeDistribution};
use crate::store;
use crate::units;

/// `dustcake dem ...`.
#[derive(Debug, Clone, Subcommand)]
pub enum DemCommand {
    /// Form a packing under a field and write it to a folder.
    Run(Box<DemRunArgs>),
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

/// The rolling-friction load on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RollingLoadChoice {
    /// The normal contact force, elastic plus damping (the thesis's Table 3.1).
    Contact,
    /// The contact force less the van der Waals pull.
    Net,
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
    /// The normal force in the rolling-friction torque mu_r R |F_n| (Eq. 2.23).
    #[arg(long, value_enum)]
    pub rolling_load: Option<RollingLoadChoice>,
    /// Box side in diameters.
    #[arg(long)]
    pub box_side: Option<f64>,
    /// Initial solid fraction.
    #[arg(long)]
    pub solid_fraction: Option<f64>,
    /// Time step as a fraction of the Rayleigh time.
    #[arg(long)]
    pub time_step_fraction: Option<f64>,
    /// Leave out the image force (the same as --image-force off).
    #[arg(long, conflicts_with = "image_force")]
    pub no_image_force: bool,
    /// Include the image force (Eq. 3.5): on or off.
    #[arg(long, value_name = "ON|OFF", value_parser = clap::builder::BoolishValueParser::new())]
    pub image_force: Option<bool>,
    /// A quarter of the field at each corner of the box (Chapter 4): on or off.
    #[arg(long, value_name = "ON|OFF", value_parser = clap::builder::BoolishValueParser::new())]
    pub corner_quarters: Option<bool>,
    /// Weakest field anywhere, as a fraction of the peak field (stands for the far field).
    #[arg(long)]
    pub floor_fraction: Option<f64>,
    /// Solid density, e.g. 2500kg/m3.
    #[arg(long, value_parser = positive(units::DENSITY), allow_hyphen_values = true)]
    pub density: Option<f64>,
    /// Poisson's ratio.
    #[arg(long, allow_hyphen_values = true)]
    pub poisson_ratio: Option<f64>,
    /// Minimum separation h_min of the van der Waals force, e.g. 1nm.
    #[arg(long, value_parser = positive(units::LENGTH), allow_hyphen_values = true)]
    pub min_separation: Option<f64>,
    /// Van der Waals cut-off: where the force has fallen to this fraction of its value at h_min.
    #[arg(long)]
    pub vdw_cutoff_fraction: Option<f64>,
    /// Also keep van der Waals out to where it has fallen to this fraction of the field force q E (0: off).
    #[arg(long)]
    pub vdw_field_cutoff_fraction: Option<f64>,
    /// Dielectric constant of the particles (Pauthenier charge).
    #[arg(long)]
    pub dielectric_constant: Option<f64>,
    /// Verlet skin as a fraction of the median diameter (with an adaptive skin, the largest).
    #[arg(long)]
    pub skin_fraction: Option<f64>,
    /// Choose each neighbour list's skin from how fast the particles move (changes no result, only speed): on or off.
    #[arg(long, value_name = "ON|OFF", value_parser = clap::builder::BoolishValueParser::new())]
    pub adaptive_skin: Option<bool>,
    /// Settled when the fastest particle stays below this fraction of the characteristic impact speed ...
    #[arg(long)]
    pub settle_speed_fraction: Option<f64>,
    /// ... for this many steps, with every particle in the packing.
    #[arg(long)]
    pub settle_steps: Option<u64>,
    /// Simulated-time cap as a multiple of the top particle's free-fall time (the run then ends as not settled).
    #[arg(long)]
    pub max_time_factor: Option<f64>,
    /// An overlap beyond this fraction of the smaller radius stops the run as unstable.
    #[arg(long)]
    pub max_overlap_fraction: Option<f64>,
    /// The scene's short name (kept in run.toml).
    #[arg(long)]
    pub name: Option<String>,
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
        set(&mut scene.field.floor_fraction, self.floor_fraction);
        set(&mut scene.material.density_kg_per_m3, self.density);
        set(&mut scene.material.poisson_ratio, self.poisson_ratio);
        set(&mut scene.material.minimum_separation_m, self.min_separation);
        set(&mut scene.material.vdw_cutoff_fraction, self.vdw_cutoff_fraction);
        set(
            &mut scene.material.vdw_field_cutoff_fraction,
            self.vdw_field_cutoff_fraction,
        );
        set(&mut scene.material.dielectric_constant, self.dielectric_constant);
        set(&mut scene.run.skin_fraction, self.skin_fraction);
        set(&mut scene.run.settle_speed_fraction, self.settle_speed_fraction);
        set(&mut scene.run.max_time_factor, self.max_time_factor);
        set(&mut scene.run.max_overlap_fraction, self.max_overlap_fraction);
        if let Some(steps) = self.settle_steps {
            scene.run.settle_steps = steps;
        }
        if let Some(on) = self.image_force {
            scene.field.image_force = on;
        }
        if let Some(on) = self.corner_quarters {
            scene.field.corner_quarters = on;
        }
        if let Some(on) = self.adaptive_skin {
            scene.run.adaptive_skin = on;
        }
        if let Some(name) = &self.name {
            scene.name = name.clone();
        }
        if let Some(shape) = self.field_shape {
            scene.field.shape = match shape {
                ShapeChoice::Uniform => FieldShape::Uniform,
                ShapeChoice::Circular => FieldShape::Circular,
                ShapeChoice::Rectangular => FieldShape::Rectangular,
                ShapeChoice::Elliptical => FieldShape::Elliptical,
            };
        }
        if let Some(load) = self.rolling_load {
            scene.material.rolling_load = match load {
                RollingLoadChoice::Contact => RollingLoad::Contact,
                RollingLoadChoice::Net => RollingLoad::Net,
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
    /// Where that wall time went.
    pub timing: crate::dem::StepTiming,
    /// Worker threads the steps ran on (fewer than asked for in a small
    /// scene, see `Simulation::workers`).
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
    // rayon reads 0 as "all cores", but the run's record would then say 0
    // threads and cost no CPU time.
    if threads == 0 {
        bail!("--threads is 0; a run needs at least one worker");
    }
    // The step loop checks its count after a step, so 0 would run one.
    if steps == Some(0) {
        bail!("--steps is 0; give at least 1, or leave it out to run until the packing settles");
    }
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
        let before = sim.timing();
        let start = Instant::now();
        let result = sim.run(steps, 2000, cancel, progress, &mut history);
        let wall_s = start.elapsed().as_secs_f64();
        let timing = sim.timing().since(&before);
        let (status, error) = match result {
            Ok(status) => (status.name().to_string(), None),
            Err(DemError::Unstable { .. }) | Err(DemError::TimeStepTooLarge { .. }) => {
                ("failed".to_string(), result.err().map(|e| e.to_string()))
            }
            Err(other) => return Err(other.into()),
        };
        let threads = sim.workers();
        Ok(Executed {
            sim,
            status,
            error,
            history,
            wall_s,
            timing,
            threads,
        })
    })
}

/// "2 threads", or "1 thread of the 2 asked for (one per 256 particles at
/// most)" when the scene was too small for them all.
pub fn workers_sentence(used: usize, asked: usize) -> String {
    let noun = |n: usize| if n == 1 { "thread" } else { "threads" };
    if used < asked {
        format!(
            "{used} {} of the {asked} asked for (one per 256 particles at most)",
            noun(used)
        )
    } else {
        format!("{used} {}", noun(used))
    }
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
        // The workers spin at their barriers, so each is busy for the wall time.
        cpu_time_s: run.wall_s * run.threads as f64,
        particle_steps_per_second: particles as f64 * sim.steps as f64 / run.wall_s.max(1e-9),
        threads: run.threads,
        neighbour_builds: sim.neighbours.builds,
        timing: Some(run.timing),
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
        indicatif::ProgressBar::new(BAR_LENGTH)
    };
    bar.set_style(bar_style(RunPhase::Falling, false));
    bar
}

/// A run's bar among others (a sweep's), led by the run's id.
pub fn named_run_bar(id: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(BAR_LENGTH);
    bar.set_prefix(id.to_string());
    bar.set_style(bar_style(RunPhase::Falling, true));
    bar
}

/// Positions on a run's bar.
const BAR_LENGTH: u64 = 1000;

/// What a run is doing, as its bar shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunPhase {
    /// Particles are still falling (or a fixed number of steps is under
    /// way): the bar's ETA stands on the expected time.
    Falling,
    /// Everything is down, or the expected time has passed: the end
    /// depends on when the packing comes to rest, which nothing predicts,
    /// so the bar gives the settling test's state and the cap instead of an
    /// ETA.
    Settling,
}

fn bar_style(phase: RunPhase, named: bool) -> indicatif::ProgressStyle {
    let template = match (phase, named) {
        (RunPhase::Falling, false) => "{elapsed_precise} [{bar:30}] eta {eta} {wide_msg}",
        (RunPhase::Settling, false) => "{elapsed_precise} {wide_msg}",
        (RunPhase::Falling, true) => "{prefix:28} [{bar:20}] {elapsed} eta {eta} {wide_msg}",
        (RunPhase::Settling, true) => "{prefix:28} {elapsed} {wide_msg}",
    };
    indicatif::ProgressStyle::with_template(template).unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
}

/// The phase a report shows. A run of fixed steps counts its steps and
/// never settles; otherwise the run is settling once every particle is
/// down or the expected time is up, and stays so (`was_settling`) when a
/// particle bounces free again.
pub fn run_phase(p: &crate::dem::Progress, was_settling: bool) -> RunPhase {
    let down = p.deposited == p.particles || p.expected_fraction >= 1.0;
    if p.step_limit.is_none() && (down || was_settling) {
        RunPhase::Settling
    } else {
        RunPhase::Falling
    }
}

/// The bar's fraction done: of the steps asked for, or of the expected
/// time (full once settling).
pub fn run_fraction(p: &crate::dem::Progress, phase: RunPhase) -> f64 {
    match (p.step_limit, phase) {
        (Some(limit), _) => (p.steps as f64 / limit.max(1) as f64).min(1.0),
        (None, RunPhase::Settling) => 1.0,
        (None, RunPhase::Falling) => p.expected_fraction.min(1.0),
    }
}

/// The bar's line. While settling it says what the run waits for (the
/// fastest particle below the settle speed for so many steps in a row)
/// and the latest it can end: the simulated-time cap, and how much wall
/// time that is at the pace so far (`elapsed` since the run began).
pub fn progress_message(p: &crate::dem::Progress, phase: RunPhase, elapsed: std::time::Duration) -> String {
    if phase == RunPhase::Falling {
        return format!(
            "t = {:.3e} s, {}/{} deposited, KE {:.2e} J, v_max {:.2e} m/s",
            p.simulated_time_s, p.deposited, p.particles, p.kinetic_energy_j, p.max_speed_m_per_s
        );
    }
    let left_s = wall_left_to_cap_s(p, elapsed.as_secs_f64());
    // Past the expected time with particles still in the air (a slow
    // tail, or one bounced free), the run is not settling yet.
    let (label, down) = if p.deposited < p.particles {
        ("coming down", format!(", {}/{} deposited", p.deposited, p.particles))
    } else {
        ("settling", String::new())
    };
    format!(
        "{label}, at most {} more: v_max {:.2e} m/s (calm below {:.2e} for {}/{} steps), cap t = {:.3e} s{down}",
        rounded_up(left_s),
        p.max_speed_m_per_s,
        p.settle_speed_m_per_s,
        p.calm_steps,
        p.settle_steps,
        p.max_time_s,
    )
}

/// The most wall time a run can still take: the simulated time left to
/// its cap at the pace so far (`elapsed_s` of wall since it began);
/// infinite before any time has passed.
pub fn wall_left_to_cap_s(p: &crate::dem::Progress, elapsed_s: f64) -> f64 {
    let pace = p.simulated_time_s / elapsed_s.max(1e-9);
    if pace > 0.0 {
        (p.max_time_s - p.simulated_time_s).max(0.0) / pace
    } else {
        f64::INFINITY
    }
}

/// A wall-time bound in the largest unit that keeps it at or above 1,
/// rounded up to two significant figures (`47 s`, `25 min`, `1.5 h`): a
/// bound should not read more exact than the pace it stands on. Anything
/// up to a second is `1 s`.
pub fn rounded_up(seconds: f64) -> String {
    if !seconds.is_finite() {
        return "an unknown time".to_string();
    }
    if seconds <= 1.0 {
        return "1 s".to_string();
    }
    let &(unit, factor) = units::TIME_DISPLAY
        .iter()
        .find(|(_, factor)| seconds >= *factor)
        .unwrap_or(&("s", 1.0));
    let scaled = seconds / factor;
    let step = 10f64.powf(scaled.log10().floor() - 1.0);
    let value = (scaled / step).ceil() * step;
    let decimals = (-(step.log10().round()) as i32).max(0) as usize;
    format!("{value:.decimals$} {unit}")
}

/// Shows a run's progress on its bar.
pub fn show_progress(bar: &indicatif::ProgressBar, p: &crate::dem::Progress) {
    let was_settling = p.step_limit.is_none() && bar.position() >= BAR_LENGTH;
    let phase = run_phase(p, was_settling);
    // The style first (it does not draw), then the message: a draw between
    // them would show the new line in the old style or the other way round.
    if phase == RunPhase::Settling && !was_settling {
        bar.set_style(bar_style(phase, !bar.prefix().is_empty()));
    }
    bar.set_message(progress_message(p, phase, bar.elapsed()));
    bar.set_position((BAR_LENGTH as f64 * run_fraction(p, phase)) as u64);
}

/// Why a run ended as not settled, and what it stands on: the cap came
/// first, with the settle test's state at the end (deposited, the fastest
/// particle against the settle speed), and what to change.
pub fn not_settled_sentence(sim: &Simulation) -> String {
    let c = &sim.constants;
    let particles = sim.particles.len();
    let down = if sim.deposited < particles {
        format!("{} of {particles} particles were in the packing", sim.deposited)
    } else {
        format!("all {particles} particles were in the packing")
    };
    format!(
        "the cap of {} free-fall times (t = {:.4e} s) came first: {down}, and the fastest moved at {:.2e} m/s \
         against the settle speed {:.2e} m/s; the packing is stored as it stood, marked not settled \
         (--max-time-factor raises the cap)",
        units::Sci(sim.scene.run.max_time_factor),
        c.max_time_s,
        sim.max_speed_m_per_s,
        c.settle_speed,
    )
}

/// The packing's structure in one line, as `run.toml` stores it (so the
/// user need not run `analyze` for the two numbers a run is for).
pub fn measurement_summary(m: &store::Measurements) -> String {
    let conductivity = m
        .sigma_eff_10d_relative
        .map(|s| format!("; sigma_eff/sigma_m {} for a cake 10 d deep", units::Sci(s)))
        .unwrap_or_default();
    format!(
        "packing fraction {:.4} and coordination number {:.3} in the core of a packing {} high (2 d left out at the \
         plate and below the top){conductivity}",
        m.packing_fraction,
        m.coordination_number,
        units::Pretty(m.height_m, units::LENGTH_DISPLAY)
    )
}

/// The measured packing fraction and coordination against the reduced
/// models they calibrate (thesis coefficients): Eq. 6.8 at the scene's d
/// and E, Eq. 6.9 at the measured packing fraction (the pairing of
/// data/validation). The models are for monodisperse spheres in a uniform
/// field; for other scenes the line says why there is no comparison.
pub fn model_comparison(scene: &DemScene, packing_fraction: f64, coordination_number: f64) -> String {
    let SizeDistribution::Monodisperse { diameter_m } = scene.sizes else {
        return "no comparison with Eqs. 6.8 and 6.9: they are for spheres of one size, and these are log-normal"
            .to_string();
    };
    if scene.field.shape != FieldShape::Uniform {
        return format!(
            "no comparison with Eqs. 6.8 and 6.9: they are for a uniform field, and this one is {}",
            format!("{:?}", scene.field.shape).to_lowercase()
        );
    }
    let coefficients = crate::model::Coefficients::thesis();
    // "Eq. 6.8 gives 0.5830 (measured +2.5 %)", or why it gives nothing.
    let clause =
        |equation: &str, at: &str, measured: f64, model: Result<f64, crate::model::ModelError>, digits| match model {
            Ok(value) => format!(
                "{equation} gives {value:.digits$}{at} (measured {:+.1} %)",
                100.0 * (measured / value - 1.0)
            ),
            Err(e) => format!("{equation} gives no value{at} ({e})"),
        };
    let field = scene.field.field_v_per_m;
    format!(
        "against the reduced models (thesis coefficients): {}, {}",
        clause(
            "Eq. 6.8",
            "",
            packing_fraction,
            crate::model::packing_fraction(diameter_m, field, &coefficients),
            4
        ),
        clause(
            "Eq. 6.9",
            " at the measured packing fraction",
            coordination_number,
            crate::model::coordination_number(packing_fraction, &coefficients),
            3
        )
    )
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
        "{}{} after {} steps ({:.4e} s simulated) in {:.2} s wall, {:.3e} particle-steps/s on {}; wrote {}",
        run.status,
        run.error.as_deref().map(|e| format!(" ({e})")).unwrap_or_default(),
        run.sim.steps,
        run.sim.time_s,
        run.wall_s,
        manifest.particle_steps_per_second,
        workers_sentence(run.threads, threads),
        args.out.display()
    )?;
    if run.status == RunStatus::NotSettled.name() {
        writeln!(out, "{}", not_settled_sentence(&run.sim))?;
    }
    if let Some(m) = &manifest.measurements {
        // Only a settled packing is the packing the scene forms.
        let stood = match run.status.as_str() {
            "settled" => "",
            "steps-done" => "as it stood after the steps asked for: ",
            "cancelled" => "as it stood when cancelled: ",
            _ => "as it stood, not settled: ",
        };
        writeln!(out, "{stood}{}", measurement_summary(m))?;
        writeln!(
            out,
            "{}",
            model_comparison(&scene, m.packing_fraction, m.coordination_number)
        )?;
    }
    if let Some(reason) = &manifest.measurement_error {
        eprintln!("dustcake: no measurements stored: {reason}");
    }
    Ok(match run.status.as_str() {
        "settled" | "steps-done" => Outcome::Complete,
        _ => Outcome::Partial,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use clap::Parser;
    use std::collections::BTreeMap;

    /// A report of a 3500-particle run that is not of fixed steps (the
    /// TUI's tests use it too).
    pub(crate) fn report(deposited: usize, expected_fraction: f64) -> crate::dem::Progress {
        crate::dem::Progress {
            steps: 100_000,
            simulated_time_s: 0.01,
            deposited,
            particles: 3500,
            kinetic_energy_j: 1e-15,
            max_speed_m_per_s: 3.2e-5,
            expected_fraction,
            step_limit: None,
            settle_speed_m_per_s: 8e-6,
            calm_steps: 120,
            settle_steps: 2000,
            max_time_s: 0.31,
        }
    }

    #[test]
    fn a_run_settles_once_everything_is_down_or_the_expected_time_is_up_and_stays_so() {
        assert_eq!(run_phase(&report(3000, 0.5), false), RunPhase::Falling);
        assert_eq!(run_phase(&report(3500, 0.5), false), RunPhase::Settling);
        assert_eq!(run_phase(&report(3400, 1.0), false), RunPhase::Settling);
        // A particle that bounces free again does not send the bar back.
        assert_eq!(run_phase(&report(3499, 0.7), true), RunPhase::Settling);
        // A run of fixed steps counts its steps whatever lies on the plate.
        let fixed = crate::dem::Progress {
            step_limit: Some(400_000),
            ..report(3500, 1.0)
        };
        assert_eq!(run_phase(&fixed, true), RunPhase::Falling);
        assert!((run_fraction(&fixed, RunPhase::Falling) - 0.25).abs() < 1e-12);
        assert!((run_fraction(&report(3000, 0.4), RunPhase::Falling) - 0.4).abs() < 1e-12);
        assert_eq!(
            run_fraction(&report(3500, 0.4), RunPhase::Settling).to_bits(),
            1f64.to_bits()
        );
    }

    #[test]
    fn a_settling_run_shows_its_settle_test_and_the_latest_it_can_end() {
        // 0.01 s simulated in 10 s of wall: the 0.30 s to the cap take at
        // most 300 s more at that pace.
        let line = |deposited, expected_fraction, phase| {
            progress_message(
                &report(deposited, expected_fraction),
                phase,
                std::time::Duration::from_secs(10),
            )
        };
        let message = line(3500, 1.0, RunPhase::Settling);
        assert_eq!(
            message,
            "settling, at most 5.0 min more: v_max 3.20e-5 m/s (calm below 8.00e-6 for 120/2000 steps), \
             cap t = 3.100e-1 s"
        );
        let loose = line(3499, 1.0, RunPhase::Settling);
        assert!(
            loose.starts_with("coming down, at most 5.0 min more: ") && loose.ends_with(", 3499/3500 deposited"),
            "{loose}"
        );
        let falling = line(1200, 0.3, RunPhase::Falling);
        assert_eq!(
            falling,
            "t = 1.000e-2 s, 1200/3500 deposited, KE 1.00e-15 J, v_max 3.20e-5 m/s"
        );
    }

    /// Eqs. 6.8 and 6.9 are for one size in a uniform field: at the thesis's
    /// (10 um, 1e6 V/m) row (rho 0.5830, physics.md) the line sets the
    /// measurement beside them; a log-normal or non-uniform scene gets why
    /// not instead of a number.
    #[test]
    fn a_measurement_is_set_beside_the_models_only_where_they_apply() {
        let mut scene = DemScene::default();
        scene.field.field_v_per_m = 1e6;
        let line = model_comparison(&scene, 0.5974, 5.548);
        assert!(
            line.starts_with(
                "against the reduced models (thesis coefficients): Eq. 6.8 gives 0.5830 (measured +2.5 %), Eq. 6.9 \
                 gives 5.575 at the measured packing fraction (measured -0.5 %)"
            ),
            "{line}"
        );
        scene.field.shape = FieldShape::Elliptical;
        assert!(model_comparison(&scene, 0.5, 5.0).ends_with("for a uniform field, and this one is elliptical"));
        scene.sizes = SizeDistribution::LogNormal {
            median_m: 1e-5,
            geometric_std: 1.5,
        };
        assert!(model_comparison(&scene, 0.5, 5.0).contains("spheres of one size"));
        // A measured packing fraction outside (0, 1) has no Eq. 6.9.
        scene.sizes = SizeDistribution::Monodisperse { diameter_m: 1e-5 };
        scene.field.shape = FieldShape::Uniform;
        assert!(model_comparison(&scene, 0.0, 0.0).contains(
            "Eq. 6.9 gives no value at the measured packing fraction (Eq. 6.9 gives packing fraction (input) = 0,"
        ));
    }

    #[test]
    fn a_wall_time_bound_is_rounded_up_to_two_figures_in_a_readable_unit() {
        assert_eq!(rounded_up(46.71), "47 s");
        assert_eq!(rounded_up(60.0), "1.0 min");
        assert_eq!(rounded_up(1500.0), "25 min");
        assert_eq!(rounded_up(5350.0), "1.5 h");
        assert_eq!(rounded_up(1.5), "1.5 s");
        assert_eq!(rounded_up(0.5), "1 s");
        assert_eq!(rounded_up(0.0), "1 s");
        assert_eq!(rounded_up(f64::INFINITY), "an unknown time");
    }

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        args: DemRunArgs,
    }

    /// A scene as its TOML keys (`material.hamaker_j`, ...) and values.
    fn keys(scene: &DemScene) -> BTreeMap<String, toml::Value> {
        fn walk(prefix: &str, value: &toml::Value, out: &mut BTreeMap<String, toml::Value>) {
            match value {
                toml::Value::Table(table) => {
                    for (key, inner) in table {
                        let name = if prefix.is_empty() {
                            key.clone()
                        } else {
                            format!("{prefix}.{key}")
                        };
                        walk(&name, inner, out);
                    }
                }
                leaf => {
                    out.insert(prefix.to_string(), leaf.clone());
                }
            }
        }
        let mut out = BTreeMap::new();
        walk("", &toml::Value::try_from(scene).expect("a scene serialises"), &mut out);
        out
    }

    fn same(a: &toml::Value, b: &toml::Value) -> bool {
        match (a.as_float(), b.as_float()) {
            (Some(x), Some(y)) => (x - y).abs() <= 1e-12 * x.abs().max(y.abs()),
            _ => a == b,
        }
    }

    /// The issue asks that every scene value can be set from the command
    /// line. Each flag below sets one TOML key of the scene to a value
    /// unlike its default; the scene must hold exactly those values, and
    /// the keys set must be all the scene's keys, so a scene value added
    /// without a flag fails here.
    #[test]
    fn every_scene_value_can_be_set_from_the_command_line() {
        use toml::Value::{Boolean, Float, Integer, String as Text};
        let cases: Vec<(&str, &str, &str, toml::Value)> = vec![
            ("--name", "cli-scene", "name", Text("cli-scene".into())),
            ("--particles", "1234", "particles", Integer(1234)),
            ("--diameter", "20um", "sizes.diameter_m", Float(20e-6)),
            ("--density", "2.0g/cm3", "material.density_kg_per_m3", Float(2000.0)),
            ("--youngs-modulus", "2e7", "material.youngs_modulus_pa", Float(2e7)),
            ("--poisson-ratio", "0.25", "material.poisson_ratio", Float(0.25)),
            ("--sliding-friction", "0.3", "material.sliding_friction", Float(0.3)),
            ("--rolling-friction", "0.01", "material.rolling_friction", Float(0.01)),
            ("--rolling-load", "net", "material.rolling_load", Text("net".into())),
            ("--restitution", "0.7", "material.restitution", Float(0.7)),
            ("--hamaker", "1e-19", "material.hamaker_j", Float(1e-19)),
            (
                "--min-separation",
                "0.4nm",
                "material.minimum_separation_m",
                Float(0.4e-9),
            ),
            (
                "--vdw-cutoff-fraction",
                "0.02",
                "material.vdw_cutoff_fraction",
                Float(0.02),
            ),
            (
                "--vdw-field-cutoff-fraction",
                "0.05",
                "material.vdw_field_cutoff_fraction",
                Float(0.05),
            ),
            ("--dielectric-constant", "4", "material.dielectric_constant", Float(4.0)),
            ("--box-side", "12", "box_side_diameters", Float(12.0)),
            ("--solid-fraction", "0.05", "initial_solid_fraction", Float(0.05)),
            ("--seed", "7", "seed", Integer(7)),
            ("--field", "3kV/cm", "field.field_v_per_m", Float(3e5)),
            ("--field-shape", "elliptical", "field.shape", Text("elliptical".into())),
            ("--arrangement", "0.4", "field.arrangement_k", Float(0.4)),
            ("--aspect", "3", "field.aspect_ratio", Float(3.0)),
            ("--corner-quarters", "off", "field.corner_quarters", Boolean(false)),
            ("--floor-fraction", "0.1", "field.floor_fraction", Float(0.1)),
            ("--image-force", "off", "field.image_force", Boolean(false)),
            ("--time-step-fraction", "0.1", "run.time_step_fraction", Float(0.1)),
            ("--skin-fraction", "0.2", "run.skin_fraction", Float(0.2)),
            ("--adaptive-skin", "off", "run.adaptive_skin", Boolean(false)),
            (
                "--settle-speed-fraction",
                "0.002",
                "run.settle_speed_fraction",
                Float(0.002),
            ),
            ("--settle-steps", "500", "run.settle_steps", Integer(500)),
            ("--max-time-factor", "10", "run.max_time_factor", Float(10.0)),
            ("--max-overlap-fraction", "0.3", "run.max_overlap_fraction", Float(0.3)),
        ];
        let mut argv = vec!["dem-run", "--out", "unused"];
        for (flag, value, _, _) in &cases {
            argv.extend([*flag, *value]);
        }
        let scene = Wrapper::try_parse_from(&argv)
            .expect("the flags parse")
            .args
            .scene()
            .expect("the scene is valid");
        let (default, got) = (keys(&DemScene::default()), keys(&scene));
        for (flag, value, key, expected) in &cases {
            let before = default.get(*key).unwrap_or_else(|| panic!("{key} is not a scene key"));
            assert!(
                !same(before, expected),
                "{flag} {value} must differ from the default of {key}"
            );
            assert!(same(&got[*key], expected), "{flag} {value} gave {key} = {}", got[*key]);
        }
        let set: Vec<&str> = cases.iter().map(|c| c.2).collect();
        // `sizes.kind` follows --gsd (below).
        let unset: Vec<&String> = default
            .keys()
            .filter(|k| k.as_str() != "sizes.kind" && !set.contains(&k.as_str()))
            .collect();
        assert!(unset.is_empty(), "scene keys without a command-line flag: {unset:?}");

        // A log-normal distribution: --gsd with the median from --diameter.
        let lognormal = Wrapper::try_parse_from(["dem-run", "--out", "x", "--diameter", "5um", "--gsd", "1.6"])
            .expect("the flags parse")
            .args
            .scene()
            .expect("the scene is valid");
        let got = keys(&lognormal);
        assert_eq!(got["sizes.kind"], Text("log-normal".into()));
        assert!(same(&got["sizes.median_m"], &Float(5e-6)));
        assert!(same(&got["sizes.geometric_std"], &Float(1.6)));
        // The image force can be switched back on over a preset's off.
        let on = Wrapper::try_parse_from([
            "dem-run",
            "--out",
            "x",
            "--image-force",
            "on",
            "--skin-fraction",
            "0.05",
        ])
        .expect("the flags parse")
        .args
        .scene()
        .expect("the scene is valid");
        assert!(on.field.image_force);
    }

    /// A run-control value out of range is refused with its key and value.
    #[test]
    fn a_bad_run_control_value_names_its_key() {
        let error = Wrapper::try_parse_from(["dem-run", "--out", "x", "--skin-fraction", "2"])
            .expect("the flags parse")
            .args
            .scene()
            .expect_err("a skin of two diameters is refused");
        let text = format!("{error:#}");
        assert!(text.contains("run.skin_fraction") && text.contains('2'), "{text}");
    }
}
