//! `dustcake decay`: how fast the cake eats the field, and when to act.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use serde_json::{Value, json};

use super::predict::ModelChoice;
use super::{Outcome, load_coefficients, write_atomically};
use crate::deposit::scene::BUILT_IN_PRESETS;
use crate::deposit::{Circuit, Curve, DecayOptions, DepositionRate, Scene, simulate};
use crate::model::{Coefficients, ConductivityModel};
use crate::plot;
use crate::units::{self, Pretty};

/// Which circuits to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CircuitChoice {
    /// Eq. 6.25 as printed (constant current).
    ConstantCurrent,
    /// Fixed voltage, ohmic gas gap in series with the deposit.
    ConstantVoltage,
    /// Fixed voltage, each slice formed under its own moment's field.
    Layered,
    /// All three.
    All,
}

impl CircuitChoice {
    fn circuits(self) -> Vec<Circuit> {
        match self {
            CircuitChoice::ConstantCurrent => vec![Circuit::ConstantCurrent],
            CircuitChoice::ConstantVoltage => vec![Circuit::ConstantVoltage],
            CircuitChoice::Layered => vec![Circuit::Layered],
            CircuitChoice::All => Circuit::ALL.to_vec(),
        }
    }
}

/// Output formats of `decay`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DecayFormat {
    /// Events per model and circuit, with units.
    Table,
    /// Events per model and circuit as JSON.
    Json,
}

fn positive(kind: units::Kind) -> impl Fn(&str) -> Result<f64, units::UnitError> + Clone {
    move |text| units::parse_positive(text, kind)
}

fn fraction(text: &str) -> Result<f64, String> {
    let value = units::parse(text, units::RATIO).map_err(|e| e.to_string())?;
    if value > 0.0 && value < 1.0 {
        Ok(value)
    } else {
        Err(format!("'{text}' is not a fraction between 0 and 1"))
    }
}

/// Arguments of `dustcake decay`. Scene values override the preset's.
#[derive(Debug, Clone, Args)]
pub struct DecayArgs {
    /// A built-in preset (table-6.3, inlet-field, outlet-field, high-resistivity) or a TOML file.
    #[arg(long, default_value = crate::deposit::scene::DEFAULT_PRESET)]
    pub preset: String,
    /// How long to follow the deposit, e.g. 60min, 2h, 900s.
    #[arg(long, value_parser = positive(units::TIME), allow_hyphen_values = true)]
    pub duration: Option<f64>,
    /// Circuits to run.
    #[arg(long, value_enum, default_value_t = CircuitChoice::All)]
    pub circuit: CircuitChoice,
    /// Conductivity models to run (all = previous, empirical and modified).
    #[arg(long, value_enum, default_value_t = ModelChoice::All)]
    pub model: ModelChoice,
    /// E*/E below which to rap, e.g. 0.8 or 80%.
    #[arg(long, value_parser = fraction, allow_hyphen_values = true)]
    pub threshold: Option<f64>,
    /// Particle diameter, e.g. 10um.
    #[arg(long, value_parser = positive(units::LENGTH), allow_hyphen_values = true)]
    pub diameter: Option<f64>,
    /// Clean-plate field, e.g. 4kV/cm.
    #[arg(long, value_parser = positive(units::FIELD), allow_hyphen_values = true)]
    pub field: Option<f64>,
    /// Deposition rate: particles (1.56e7/cm2/min) or mass (1g/m2/s).
    #[arg(long, value_parser = DepositionRate::parse, allow_hyphen_values = true)]
    pub rate: Option<DepositionRate>,
    /// Discharge electrode to plate distance, e.g. 0.15m.
    #[arg(long, value_parser = positive(units::LENGTH), allow_hyphen_values = true)]
    pub gap: Option<f64>,
    /// Ionised-gas conductivity, e.g. 2e-9S/m.
    #[arg(long, value_parser = positive(units::CONDUCTIVITY), allow_hyphen_values = true)]
    pub sigma_gas: Option<f64>,
    /// Particle material conductivity, e.g. 1e-7S/m.
    #[arg(long, value_parser = positive(units::CONDUCTIVITY), allow_hyphen_values = true)]
    pub sigma_particle: Option<f64>,
    /// Particle solid density (for a mass rate), e.g. 2500kg/m3.
    #[arg(long, value_parser = positive(units::DENSITY), allow_hyphen_values = true)]
    pub density: Option<f64>,
    /// Breakdown strength of the layer, e.g. 10kV/cm.
    #[arg(long, value_parser = positive(units::FIELD), allow_hyphen_values = true)]
    pub breakdown: Option<f64>,
    /// Coefficient set (TOML), overriding the preset's.
    #[arg(long, value_name = "FILE")]
    pub coefficients: Option<PathBuf>,
    /// Time between output samples, e.g. 1s, 10s.
    #[arg(long, default_value = "1s", value_parser = positive(units::TIME), allow_hyphen_values = true)]
    pub step: f64,
    /// Layered circuit: accepted local error of E*/E per step.
    #[arg(long, default_value_t = 1e-10)]
    pub tolerance: f64,
    /// Write the field-decay chart as SVG.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Write every sample as long-format CSV.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Output format on standard output.
    #[arg(long, value_enum, default_value_t = DecayFormat::Table)]
    pub format: DecayFormat,
}

/// Resolves a preset name or file into a scene and the folder its relative
/// paths are read from.
pub fn load_scene(preset: &str) -> anyhow::Result<(Scene, Option<PathBuf>)> {
    if let Some(scene) = Scene::built_in(preset) {
        return Ok((scene, None));
    }
    let path = Path::new(preset);
    if !path.exists() {
        let names: Vec<&str> = BUILT_IN_PRESETS.iter().map(|(name, _)| *name).collect();
        bail!(
            "no preset '{preset}': it is neither a built-in preset ({}) nor an existing file",
            names.join(", ")
        );
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read preset '{preset}'"))?;
    let scene = Scene::from_toml_str(&text).with_context(|| format!("cannot use preset '{preset}'"))?;
    Ok((scene, path.parent().map(Path::to_path_buf)))
}

/// The coefficient set a scene names: `thesis`, or a file relative to the preset.
pub fn scene_coefficients(scene: &Scene, base: Option<&Path>) -> anyhow::Result<Coefficients> {
    if scene.coefficients == "thesis" {
        return Ok(Coefficients::thesis());
    }
    let path = Path::new(&scene.coefficients);
    let path = match base {
        Some(base) if path.is_relative() => base.join(path),
        _ => path.to_path_buf(),
    };
    load_coefficients(Some(&path))
}

impl DecayArgs {
    /// The scene after the command-line overrides.
    pub fn scene(&self) -> anyhow::Result<(Scene, Coefficients)> {
        let (mut scene, base) = load_scene(&self.preset)?;
        let overrides = [
            (&mut scene.duration_s, self.duration),
            (&mut scene.threshold, self.threshold),
            (&mut scene.diameter_m, self.diameter),
            (&mut scene.field_v_per_m, self.field),
            (&mut scene.gap_m, self.gap),
            (&mut scene.sigma_gas_s_per_m, self.sigma_gas),
            (&mut scene.sigma_particle_s_per_m, self.sigma_particle),
            (&mut scene.particle_density_kg_per_m3, self.density),
            (&mut scene.breakdown_field_v_per_m, self.breakdown),
        ];
        for (slot, value) in overrides {
            if let Some(value) = value {
                *slot = value;
            }
        }
        if let Some(rate) = self.rate {
            scene.rate = rate;
        }
        scene.validate()?;
        let coefficients = match &self.coefficients {
            Some(path) => load_coefficients(Some(path))?,
            None => scene_coefficients(&scene, base.as_deref())?,
        };
        Ok((scene, coefficients))
    }

    fn models(&self) -> Vec<ConductivityModel> {
        self.model.models()
    }
}

/// A curve and what it cost.
pub struct Timed {
    /// The curve.
    pub curve: Curve,
    /// Wall time to compute it [s].
    pub seconds: f64,
}

/// Runs every requested curve, timing each.
pub fn run_curves(
    scene: &Scene,
    coefficients: &Coefficients,
    models: &[ConductivityModel],
    circuits: &[Circuit],
    options: &DecayOptions,
) -> anyhow::Result<Vec<Timed>> {
    let mut curves = Vec::new();
    for &model in models {
        for &circuit in circuits {
            let start = Instant::now();
            let curve = simulate(scene, coefficients, model, circuit, options)
                .with_context(|| format!("{model} model, {circuit} circuit"))?;
            curves.push(Timed {
                curve,
                seconds: start.elapsed().as_secs_f64(),
            });
        }
    }
    Ok(curves)
}

fn minutes(seconds: Option<f64>) -> String {
    seconds.map_or_else(|| "-".to_string(), |s| format!("{:.2}", s / 60.0))
}

/// The long-format CSV of every sample of every curve.
pub fn write_csv(out: &mut impl Write, curves: &[Curve]) -> std::io::Result<()> {
    writeln!(
        out,
        "model,circuit,time_s,deposit_depth_m,gas_field_v_per_m,field_ratio,current_density_a_per_m2,layer_field_v_per_m,status"
    )?;
    let mut buffer = ryu::Buffer::new();
    let mut row = String::with_capacity(200);
    for curve in curves {
        for (index, p) in curve.points.iter().enumerate() {
            row.clear();
            row.push_str(curve.model.name());
            row.push(',');
            row.push_str(curve.circuit.name());
            for value in [
                p.time_s,
                p.deposit_depth_m,
                p.gas_field_v_per_m,
                p.field_ratio,
                p.current_density_a_per_m2,
                p.layer_field_v_per_m,
            ] {
                row.push(',');
                row.push_str(buffer.format(value));
            }
            row.push(',');
            row.push_str(curve.status(index));
            row.push('\n');
            out.write_all(row.as_bytes())?;
        }
    }
    Ok(())
}

fn ratio_at(curve: &Curve, time_s: f64) -> Option<f64> {
    curve
        .points
        .iter()
        .find(|p| (p.time_s - time_s).abs() < 1e-9)
        .map(|p| p.field_ratio)
}

/// Runs `decay`.
pub fn run(args: &DecayArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let (scene, coefficients) = args.scene()?;
    let options = DecayOptions {
        output_step_s: args.step,
        tolerance: args.tolerance,
        ..DecayOptions::default()
    };
    if !(args.tolerance.is_finite() && args.tolerance > 0.0) {
        bail!(
            "--tolerance is {}, but it must be a positive number such as 1e-10",
            args.tolerance
        );
    }
    let timed = run_curves(
        &scene,
        &coefficients,
        &args.models(),
        &args.circuit.circuits(),
        &options,
    )?;
    let curves: Vec<Curve> = timed.iter().map(|t| t.curve.clone()).collect();

    if let Some(path) = &args.svg {
        let svg = plot::decay_svg(&scene, &curves)?;
        write_atomically(path, svg.as_bytes())?;
    }
    if let Some(path) = &args.csv {
        let mut bytes = Vec::new();
        write_csv(&mut bytes, &curves)?;
        write_atomically(path, &bytes)?;
    }
    match args.format {
        DecayFormat::Table => write_table(out, &scene, &coefficients, &timed)?,
        DecayFormat::Json => {
            let json = decay_json(&scene, &coefficients, &timed);
            serde_json::to_writer_pretty(&mut *out, &json)?;
            writeln!(out)?;
        }
    }
    for (path, what) in [(&args.svg, "chart"), (&args.csv, "samples")] {
        if let Some(path) = path {
            eprintln!("dustcake: wrote the {what} to {}", path.display());
        }
    }
    Ok(Outcome::Complete)
}

fn write_table(
    out: &mut impl Write,
    scene: &Scene,
    coefficients: &Coefficients,
    timed: &[Timed],
) -> anyhow::Result<()> {
    writeln!(out, "{}", plot::scene_title(scene))?;
    writeln!(
        out,
        "threshold E*/E = {}, breakdown {}, duration {}, coefficients {}",
        scene.threshold,
        Pretty(scene.breakdown_field_v_per_m, units::FIELD_DISPLAY),
        Pretty(scene.duration_s, units::TIME_DISPLAY),
        coefficients.name
    )?;
    writeln!(
        out,
        "{:<10} {:<17} {:>8} {:>8} {:>8} {:>11} {:>13} {:>11} {:>9} {:>9}  notes",
        "model",
        "circuit",
        "E*/E 10m",
        "30m",
        "60m",
        "rap by [min]",
        "back corona",
        "failed [min]",
        "steps",
        "time [ms]"
    )?;
    for Timed { curve, seconds } in timed {
        let at = |minute: f64| ratio_at(curve, minute * 60.0).map_or_else(|| "-".to_string(), |r| format!("{r:.4}"));
        let mut notes = Vec::new();
        if let Some(reason) = curve.events.failure {
            notes.push(reason.to_string());
        }
        if let Some(t) = curve.events.extrapolated_from_s {
            notes.push(format!(
                "extrapolated (outside the calibrated range) from {:.2} min",
                t / 60.0
            ));
        }
        if curve.circuit == Circuit::Layered {
            notes.push(format!("local error <= {:.1e} per step", curve.error_estimate));
        }
        writeln!(
            out,
            "{:<10} {:<17} {:>8} {:>8} {:>8} {:>11} {:>13} {:>11} {:>9} {:>9.3}  {}",
            curve.model.name(),
            curve.circuit.name(),
            at(10.0),
            at(30.0),
            at(60.0),
            minutes(curve.events.rap_by_s),
            minutes(curve.events.back_corona_s),
            minutes(curve.events.failed_s),
            curve.steps,
            seconds * 1e3,
            notes.join("; ")
        )?;
    }
    writeln!(
        out,
        "times in minutes from a clean plate; '-' where it does not happen within the duration"
    )?;
    Ok(())
}

fn decay_json(scene: &Scene, coefficients: &Coefficients, timed: &[Timed]) -> Value {
    let curves: Vec<Value> = timed
        .iter()
        .map(|Timed { curve, seconds }| {
            let last = curve.points.last();
            json!({
                "model": curve.model.name(),
                "circuit": curve.circuit.name(),
                "rap_by_s": curve.events.rap_by_s,
                "back_corona_s": curve.events.back_corona_s,
                "failed_s": curve.events.failed_s,
                "failure": curve.events.failure.map(|r| r.code()),
                "failure_reason": curve.events.failure.map(|r| r.to_string()),
                "extrapolated_from_s": curve.events.extrapolated_from_s,
                "final_time_s": last.map(|p| p.time_s),
                "final_field_ratio": last.map(|p| p.field_ratio),
                "final_deposit_depth_m": last.map(|p| p.deposit_depth_m),
                "steps": curve.steps,
                "error_estimate": curve.error_estimate,
                "seconds": seconds,
            })
        })
        .collect();
    json!({
        "scene": scene,
        "coefficients": coefficients.name,
        "curves": curves,
    })
}
