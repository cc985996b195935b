//! `dustcake predict`: every reduced-model result for a point or a grid.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use serde_json::{Map, Value, json};

use super::{Outcome, load_coefficients};
use crate::model::{self, Coefficients, ConductivityModel, Inputs, ModelError, Prediction};
use crate::units::{self, Depth, Si, UnitError};

/// A swept quantity in SI: one value, a list, or a log range.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep(pub Vec<f64>);

/// A swept depth.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthSweep(pub Vec<Depth>);

fn length_sweep(text: &str) -> Result<Sweep, UnitError> {
    units::parse_sweep(text, units::LENGTH).map(Sweep)
}
fn field_sweep(text: &str) -> Result<Sweep, UnitError> {
    units::parse_sweep(text, units::FIELD).map(Sweep)
}
fn conductivity_sweep(text: &str) -> Result<Sweep, UnitError> {
    units::parse_sweep(text, units::CONDUCTIVITY).map(Sweep)
}
fn depth_sweep(text: &str) -> Result<DepthSweep, UnitError> {
    Depth::parse_sweep(text).map(DepthSweep)
}

/// Which conductivity models to show.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelChoice {
    /// Eq. 6.21 with C0 = u rho0 z0.
    Previous,
    /// Eq. 6.21, Table 6.2 empirical column.
    Empirical,
    /// Eq. 6.23, Table 6.2 modified column.
    Modified,
    /// The three above, plus Eq. 6.20 and Batchelor-O'Brien (2.55) for comparison.
    All,
}

impl ModelChoice {
    /// The explicit models selected.
    pub fn models(self) -> Vec<ConductivityModel> {
        match self {
            ModelChoice::Previous => vec![ConductivityModel::Previous],
            ModelChoice::Empirical => vec![ConductivityModel::Empirical],
            ModelChoice::Modified => vec![ConductivityModel::Modified],
            ModelChoice::All => ConductivityModel::ALL.to_vec(),
        }
    }
}

/// Output formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Aligned columns with units in the header.
    Table,
    /// One object per point (an array for a sweep).
    Json,
    /// One row per point, SI units named in the header.
    Csv,
}

/// Arguments of `dustcake predict`. Every value takes a unit; a bare number
/// is SI. A list (`1um,10um`) or log range (`1e4..1e6:5`) sweeps that input,
/// and several swept inputs form the full grid.
#[derive(Debug, Clone, Args)]
pub struct PredictArgs {
    /// Particle diameter, e.g. 10um, 10µm, 0.01mm, or 1um,10um,100um, or 1um..100um:5.
    #[arg(long, short = 'd', default_value = "10um", value_parser = length_sweep, allow_hyphen_values = true)]
    pub diameter: Sweep,
    /// Imposed (clean-plate) field, e.g. 1e6V/m, 10kV/cm, 1MV/m, or 1e4..1e6:5.
    #[arg(long, short = 'E', default_value = "1MV/m", value_parser = field_sweep, allow_hyphen_values = true)]
    pub field: Sweep,
    /// Depth below the packing surface: a length (100um) or multiples of d (10d, the thesis's choice).
    #[arg(long, short = 'H', default_value = "10d", value_parser = depth_sweep, allow_hyphen_values = true)]
    pub depth: DepthSweep,
    /// Particle (material) conductivity, e.g. 1e-7S/m (Table 6.3).
    #[arg(long, default_value = "1e-7S/m", value_parser = conductivity_sweep, allow_hyphen_values = true)]
    pub sigma_particle: Sweep,
    /// Coefficient set (TOML); the thesis set is built in.
    #[arg(long, value_name = "FILE")]
    pub coefficients: Option<PathBuf>,
    /// Conductivity models to show.
    #[arg(long, value_enum, default_value_t = ModelChoice::All)]
    pub model: ModelChoice,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
}

/// The grid of inputs, outermost first: diameter, field, depth, sigma.
#[derive(Debug, Clone)]
pub struct Grid {
    diameters: Vec<f64>,
    fields: Vec<f64>,
    depths: Vec<Depth>,
    sigmas: Vec<f64>,
}

impl Grid {
    /// Builds the grid, refusing one larger than [`units::MAX_SWEEP_POINTS`].
    pub fn new(diameters: Vec<f64>, fields: Vec<f64>, depths: Vec<Depth>, sigmas: Vec<f64>) -> anyhow::Result<Grid> {
        let total = [diameters.len(), fields.len(), depths.len(), sigmas.len()]
            .iter()
            .try_fold(1usize, |acc, &n| acc.checked_mul(n))
            .filter(|&n| n <= units::MAX_SWEEP_POINTS);
        if total.is_none() {
            anyhow::bail!(
                "the grid of {} diameters x {} fields x {} depths x {} conductivities has more than {} points",
                diameters.len(),
                fields.len(),
                depths.len(),
                sigmas.len(),
                units::MAX_SWEEP_POINTS
            );
        }
        Ok(Grid {
            diameters,
            fields,
            depths,
            sigmas,
        })
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.diameters.len() * self.fields.len() * self.depths.len() * self.sigmas.len()
    }

    /// Whether the grid is empty (never, for parsed input).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The points in order, with depth resolved against each diameter.
    pub fn points(&self) -> impl Iterator<Item = Inputs> + '_ {
        self.diameters.iter().flat_map(move |&diameter_m| {
            self.fields.iter().flat_map(move |&field_v_per_m| {
                self.depths.iter().flat_map(move |depth| {
                    self.sigmas.iter().map(move |&sigma_particle_s_per_m| Inputs {
                        diameter_m,
                        field_v_per_m,
                        depth_m: depth.metres(diameter_m),
                        sigma_particle_s_per_m,
                    })
                })
            })
        })
    }
}

/// Runs `predict`.
pub fn run(args: &PredictArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let coefficients = load_coefficients(args.coefficients.as_deref())?;
    let grid = Grid::new(
        args.diameter.0.clone(),
        args.field.0.clone(),
        args.depth.0.clone(),
        args.sigma_particle.0.clone(),
    )?;
    if grid.len() == 1 {
        // A single point that the model refuses is an input error.
        let inputs = grid.points().next().context("the grid has one point")?;
        model::predict(&inputs, &coefficients)?;
    }
    let models = args.model.models();
    let comparisons = args.model == ModelChoice::All;
    let failed = match args.format {
        Format::Table => write_table(out, &grid, &coefficients, &models)?,
        Format::Json => write_json(out, &grid, &coefficients, &models, comparisons)?,
        Format::Csv => write_csv(out, &grid, &coefficients, &models, comparisons)?,
    };
    if failed > 0 {
        out.flush().context("cannot write to standard output")?;
        eprintln!(
            "dustcake: {failed} of {} points have no prediction (non-physical there); they are marked in the output",
            grid.len()
        );
        return Ok(Outcome::Partial);
    }
    Ok(Outcome::Complete)
}

fn each_prediction<'a>(
    grid: &'a Grid,
    coefficients: &'a Coefficients,
) -> impl Iterator<Item = (Inputs, Result<Prediction, ModelError>)> + 'a {
    grid.points()
        .map(move |inputs| (inputs, model::predict(&inputs, coefficients)))
}

/// The long table: one row per point and model. Returns the count of
/// points that gave no prediction.
pub fn write_table(
    out: &mut impl Write,
    grid: &Grid,
    coefficients: &Coefficients,
    models: &[ConductivityModel],
) -> anyhow::Result<usize> {
    let [d_min, d_max] = coefficients.range.diameter_m;
    let [e_min, e_max] = coefficients.range.field_v_per_m;
    writeln!(
        out,
        "coefficients: {} ({})",
        coefficients.name, coefficients.provenance.source
    )?;
    writeln!(
        out,
        "calibrated range: d {} to {}, E {} to {}",
        Si(d_min, "m"),
        Si(d_max, "m"),
        Si(e_min, "V/m"),
        Si(e_max, "V/m")
    )?;
    writeln!(
        out,
        "{:<10} {:<10} {:<10} {:<8} {:<7} {:<10} {:<10} {:<10} {:<11} {:<11} {:<11} validity",
        "d [m]",
        "E [V/m]",
        "H [m]",
        "rho [-]",
        "z [-]",
        "dc0 [m]",
        "dc [m]",
        "model",
        "sigma [S/m]",
        "res [ohm m]",
        "res [ohm cm]"
    )?;
    let mut failed = 0;
    for (inputs, result) in each_prediction(grid, coefficients) {
        let lead = format!(
            "{:<10.3e} {:<10.3e} {:<10.3e}",
            inputs.diameter_m, inputs.field_v_per_m, inputs.depth_m
        );
        match result {
            Ok(p) => {
                failed += usize::from(!models.iter().all(|&model| p.conductivity.get(model).is_ok()));
                let structure = format!(
                    "{lead} {:<8.4} {:<7.3} {:<10.3e} {:<10.3e}",
                    p.structure.packing_fraction,
                    p.structure.coordination_number,
                    p.structure.contact_diameter_surface_m,
                    p.structure.contact_diameter_m,
                );
                for &model in models {
                    match p.conductivity.get(model) {
                        Ok(sigma) => {
                            let resistivity = model::resistivity_ohm_m(sigma);
                            writeln!(
                                out,
                                "{structure} {:<10} {:<11.3e} {:<11.3e} {:<11.3e} {}",
                                model.name(),
                                sigma,
                                resistivity,
                                units::ohm_m_to_ohm_cm(resistivity),
                                p.validity.name()
                            )?;
                        }
                        Err(error) => writeln!(out, "{structure} {:<10} error: {error}", model.name())?,
                    }
                }
            }
            Err(error) => {
                failed += 1;
                writeln!(out, "{lead} error: {error}")?;
            }
        }
    }
    Ok(failed)
}

fn json_point(
    inputs: &Inputs,
    result: &Result<Prediction, ModelError>,
    models: &[ConductivityModel],
    comparisons: bool,
    coefficients: &Coefficients,
) -> Value {
    let mut object = Map::new();
    object.insert("diameter_m".into(), json!(inputs.diameter_m));
    object.insert("field_v_per_m".into(), json!(inputs.field_v_per_m));
    object.insert("depth_m".into(), json!(inputs.depth_m));
    object.insert("sigma_particle_s_per_m".into(), json!(inputs.sigma_particle_s_per_m));
    object.insert("coefficients".into(), json!(coefficients.name));
    match result {
        Ok(p) => {
            object.insert("packing_fraction".into(), json!(p.structure.packing_fraction));
            object.insert("coordination_number".into(), json!(p.structure.coordination_number));
            object.insert(
                "contact_diameter_surface_m".into(),
                json!(p.structure.contact_diameter_surface_m),
            );
            object.insert("contact_diameter_m".into(), json!(p.structure.contact_diameter_m));
            let mut sigma = Map::new();
            let mut errors = Map::new();
            for &model in models {
                match p.conductivity.get(model) {
                    Ok(value) => {
                        sigma.insert(model.name().into(), json!(value));
                    }
                    Err(error) => {
                        sigma.insert(model.name().into(), Value::Null);
                        errors.insert(model.name().into(), json!(error.to_string()));
                    }
                }
            }
            if comparisons {
                sigma.insert("mechanistic_6_20".into(), json!(p.conductivity.mechanistic));
                sigma.insert("batchelor_obrien_2_55".into(), json!(p.conductivity.batchelor_obrien));
            }
            let ohm_m: Map<String, Value> = sigma
                .iter()
                .map(|(key, value)| (key.clone(), json!(1.0 / value.as_f64().unwrap_or(f64::NAN))))
                .collect();
            let ohm_cm: Map<String, Value> = ohm_m
                .iter()
                .map(|(key, value)| {
                    (
                        key.clone(),
                        json!(units::ohm_m_to_ohm_cm(value.as_f64().unwrap_or(f64::NAN))),
                    )
                })
                .collect();
            object.insert("conductivity_s_per_m".into(), Value::Object(sigma));
            object.insert("resistivity_ohm_m".into(), Value::Object(ohm_m));
            object.insert("resistivity_ohm_cm".into(), Value::Object(ohm_cm));
            object.insert("validity".into(), json!(p.validity.name()));
            if !errors.is_empty() {
                object.insert("errors".into(), Value::Object(errors));
            }
        }
        Err(error) => {
            object.insert("error".into(), json!(error.to_string()));
        }
    }
    Value::Object(object)
}

/// JSON: an object for a single point, an array for a sweep.
pub fn write_json(
    out: &mut impl Write,
    grid: &Grid,
    coefficients: &Coefficients,
    models: &[ConductivityModel],
    comparisons: bool,
) -> anyhow::Result<usize> {
    let mut failed = 0;
    let single = grid.len() == 1;
    if !single {
        writeln!(out, "[")?;
    }
    for (index, (inputs, result)) in each_prediction(grid, coefficients).enumerate() {
        failed += usize::from(!point_complete(&result, models));
        if index > 0 {
            writeln!(out, ",")?;
        }
        serde_json::to_writer_pretty(
            &mut *out,
            &json_point(&inputs, &result, models, comparisons, coefficients),
        )?;
    }
    if !single {
        write!(out, "\n]")?;
    }
    writeln!(out)?;
    Ok(failed)
}

/// Whether the structure and every selected model gave a number.
fn point_complete(result: &Result<Prediction, ModelError>, models: &[ConductivityModel]) -> bool {
    result
        .as_ref()
        .is_ok_and(|p| models.iter().all(|&model| p.conductivity.get(model).is_ok()))
}

fn push_number(row: &mut String, buffer: &mut ryu::Buffer, value: f64) {
    row.push_str(buffer.format(value));
}

fn push_quoted(row: &mut String, text: &str) {
    row.push('"');
    row.push_str(&text.replace('"', "\"\""));
    row.push('"');
}

/// CSV: one row per point; conductivity and resistivity per selected model.
pub fn write_csv(
    out: &mut impl Write,
    grid: &Grid,
    coefficients: &Coefficients,
    models: &[ConductivityModel],
    comparisons: bool,
) -> anyhow::Result<usize> {
    let mut names: Vec<&str> = models.iter().map(|model| model.name()).collect();
    if comparisons {
        names.extend(["mechanistic_6_20", "batchelor_obrien_2_55"]);
    }
    let mut header = String::from(
        "diameter_m,field_v_per_m,depth_m,sigma_particle_s_per_m,packing_fraction,coordination_number,contact_diameter_surface_m,contact_diameter_m",
    );
    for name in &names {
        header.push_str(&format!(",conductivity_{name}_s_per_m,resistivity_{name}_ohm_cm"));
    }
    header.push_str(",validity,error");
    writeln!(out, "{header}")?;

    let mut failed = 0;
    let mut row = String::with_capacity(512);
    let mut buffer = ryu::Buffer::new();
    for (inputs, result) in each_prediction(grid, coefficients) {
        row.clear();
        for value in [
            inputs.diameter_m,
            inputs.field_v_per_m,
            inputs.depth_m,
            inputs.sigma_particle_s_per_m,
        ] {
            push_number(&mut row, &mut buffer, value);
            row.push(',');
        }
        match result {
            Ok(p) => {
                for value in [
                    p.structure.packing_fraction,
                    p.structure.coordination_number,
                    p.structure.contact_diameter_surface_m,
                    p.structure.contact_diameter_m,
                ] {
                    push_number(&mut row, &mut buffer, value);
                    row.push(',');
                }
                let mut errors = String::new();
                let comparison_values = [p.conductivity.mechanistic, p.conductivity.batchelor_obrien];
                let explicit = models.iter().map(|&model| p.conductivity.get(model));
                let shown = comparison_values
                    .iter()
                    .take(if comparisons { 2 } else { 0 })
                    .map(|&v| Ok(v));
                for sigma in explicit.chain(shown) {
                    match sigma {
                        Ok(sigma) => {
                            push_number(&mut row, &mut buffer, sigma);
                            row.push(',');
                            push_number(&mut row, &mut buffer, units::ohm_m_to_ohm_cm(1.0 / sigma));
                            row.push(',');
                        }
                        Err(error) => {
                            row.push_str(",,");
                            if !errors.is_empty() {
                                errors.push_str("; ");
                            }
                            errors.push_str(&error.to_string());
                        }
                    }
                }
                row.push_str(p.validity.name());
                row.push(',');
                if !errors.is_empty() {
                    failed += 1;
                    push_quoted(&mut row, &errors);
                }
            }
            Err(error) => {
                failed += 1;
                for _ in 0..(4 + 2 * names.len()) {
                    row.push(',');
                }
                row.push(',');
                push_quoted(&mut row, &error.to_string());
            }
        }
        row.push('\n');
        out.write_all(row.as_bytes())?;
    }
    Ok(failed)
}
