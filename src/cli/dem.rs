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
use serde::Serialize;

use super::Outcome;
use crate::dem::{DemError, DemScene, FieldShape, HistorySample, Simulation, SizeDistribution};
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

/// What `run.toml` records.
#[derive(Debug, Clone, Serialize)]
pub struct RunRecord {
    /// Layout version of the run folder.
    pub schema: u32,
    /// settled, not-settled, cancelled, steps-done or failed.
    pub status: String,
    /// Why it failed, if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// dustcake version that made it.
    pub code_version: String,
    /// Random seed.
    pub seed: u64,
    /// Simulated time [s].
    pub simulated_time_s: f64,
    /// Steps taken.
    pub steps: u64,
    /// Time step [s].
    pub time_step_s: f64,
    /// Wall-clock time of the stepping [s].
    pub wall_time_s: f64,
    /// Particles times steps per wall second.
    pub particle_steps_per_second: f64,
    /// Worker threads.
    pub threads: usize,
    /// Periodic side along x [m].
    pub box_x_m: f64,
    /// Periodic side along z [m].
    pub box_z_m: f64,
    /// The simulated Young's modulus [Pa], for the contact-diameter correction.
    pub youngs_modulus_sim_pa: f64,
    /// Neighbour-list builds.
    pub neighbour_builds: u64,
    /// The scene.
    pub scene: DemScene,
}

/// Writes the run folder: aside, then renamed to `out`.
pub fn write_run(out: &Path, record: &RunRecord, sim: &Simulation, history: &[HistorySample]) -> anyhow::Result<()> {
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = out
        .file_name()
        .with_context(|| format!("'{}' is not a folder name", out.display()))?
        .to_string_lossy()
        .to_string();
    let aside = parent.join(format!(".{name}.partial-{}", std::process::id()));
    if aside.exists() {
        std::fs::remove_dir_all(&aside).with_context(|| format!("cannot clear '{}'", aside.display()))?;
    }
    std::fs::create_dir_all(&aside).with_context(|| format!("cannot create '{}'", aside.display()))?;
    let written = (|| -> anyhow::Result<()> {
        std::fs::write(aside.join("run.toml"), toml::to_string(record)?)?;
        let p = &sim.particles;
        let mut particles = String::from("id,x,y,z,radius,vx,vy,vz\n");
        let mut buffer = ryu::Buffer::new();
        for i in 0..p.len() {
            particles.push_str(&i.to_string());
            for value in [
                p.position[i][0],
                p.position[i][1],
                p.position[i][2],
                p.radius[i],
                p.velocity[i][0],
                p.velocity[i][1],
                p.velocity[i][2],
            ] {
                particles.push(',');
                particles.push_str(buffer.format(value));
            }
            particles.push('\n');
        }
        std::fs::write(aside.join("particles.csv"), particles)?;
        let mut contacts = String::from("i,j,overlap_m,normal_force_n,tangential_force_n\n");
        for c in sim.contacts() {
            contacts.push_str(&format!(
                "{},{},{},{},{}\n",
                c.i,
                c.j,
                buffer.format(c.overlap_m),
                ryu::Buffer::new().format(c.normal_force_n),
                ryu::Buffer::new().format(c.tangential_force_n)
            ));
        }
        std::fs::write(aside.join("contacts.csv"), contacts)?;
        let mut lines = String::from("time_s,kinetic_energy_j,max_speed_m_per_s,deposited\n");
        for h in history {
            lines.push_str(&format!(
                "{},{},{},{}\n",
                ryu::Buffer::new().format(h.time_s),
                ryu::Buffer::new().format(h.kinetic_energy_j),
                ryu::Buffer::new().format(h.max_speed_m_per_s),
                h.deposited
            ));
        }
        std::fs::write(aside.join("history.csv"), lines)?;
        Ok(())
    })();
    if let Err(error) = written {
        let _ = std::fs::remove_dir_all(&aside);
        return Err(error.context(format!("cannot write the run to '{}'", out.display())));
    }
    std::fs::rename(&aside, out).with_context(|| {
        let _ = std::fs::remove_dir_all(&aside);
        format!("cannot move the run into '{}'", out.display())
    })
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

fn run_one(args: &DemRunArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let scene = args.scene()?;
    if args.out.exists() {
        bail!(
            "the output folder '{}' exists already; choose another or remove it",
            args.out.display()
        );
    }
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start the worker threads")?;
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let cancel = Arc::clone(&cancel);
        // A second Ctrl-C while writing is ignored: the folder is renamed whole or not at all.
        let _ = ctrlc::set_handler(move || cancel.store(true, Ordering::SeqCst));
    }
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(1000)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] eta {eta} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let particles = scene.particles;
    let initial = args.initial.as_deref().map(read_particles).transpose()?;
    let (sim, status, error, history, wall) = pool.install(|| -> anyhow::Result<_> {
        let mut sim = match initial {
            Some((positions, radii)) => Simulation::from_arrangement(scene.clone(), positions, radii)?,
            None => Simulation::new(scene.clone())?,
        };
        let mut history = Vec::new();
        let start = Instant::now();
        let mut progress = |p: &crate::dem::Progress| {
            bar.set_position((1000.0 * p.expected_fraction) as u64);
            bar.set_message(format!(
                "t = {:.3e} s, {}/{} deposited, KE {:.2e} J, v_max {:.2e} m/s",
                p.simulated_time_s, p.deposited, p.particles, p.kinetic_energy_j, p.max_speed_m_per_s
            ));
        };
        let result = sim.run(args.steps, 2000, &cancel, &mut progress, &mut history);
        let wall = start.elapsed().as_secs_f64();
        let (status, error) = match result {
            Ok(status) => (status.name().to_string(), None),
            Err(DemError::Unstable { .. }) | Err(DemError::TimeStepTooLarge { .. }) => {
                ("failed".to_string(), result.err().map(|e| e.to_string()))
            }
            Err(other) => return Err(other.into()),
        };
        Ok((sim, status, error, history, wall))
    })?;
    bar.finish_and_clear();
    let record = RunRecord {
        schema: 1,
        status: status.clone(),
        error: error.clone(),
        code_version: env!("CARGO_PKG_VERSION").to_string(),
        seed: sim.scene.seed,
        simulated_time_s: sim.time_s,
        steps: sim.steps,
        time_step_s: sim.dt(),
        wall_time_s: wall,
        particle_steps_per_second: particles as f64 * sim.steps as f64 / wall.max(1e-9),
        threads,
        box_x_m: sim.constants.side_x_m,
        box_z_m: sim.constants.side_z_m,
        youngs_modulus_sim_pa: sim.scene.material.youngs_modulus_pa,
        neighbour_builds: sim.neighbours.builds,
        scene: sim.scene.clone(),
    };
    write_run(&args.out, &record, &sim, &history)?;
    writeln!(
        out,
        "{}{} after {} steps ({:.4e} s simulated) in {:.2} s wall, {:.3e} particle-steps/s on {} threads; wrote {}",
        status,
        error.as_deref().map(|e| format!(" ({e})")).unwrap_or_default(),
        sim.steps,
        sim.time_s,
        wall,
        record.particle_steps_per_second,
        threads,
        args.out.display()
    )?;
    Ok(match status.as_str() {
        "settled" | "steps-done" => Outcome::Complete,
        _ => Outcome::Partial,
    })
}
