//! The TUI's state and its pure update function.
//!
//! `update(&mut App, Action)` changes the state and returns the effects
//! (file reads and writes) the event loop must carry out; their results come
//! back as actions. Nothing here touches the terminal or the file system, so
//! every behaviour is testable without either.

use std::path::PathBuf;

use super::dem::{DemJob, DemOutcome, DemRunning};
use crate::deposit::{Circuit, Curve, DecayOptions, DepositionRate, Scene, simulate};
use crate::model::{self, Coefficients, ConductivityModel, Inputs, Prediction};
use crate::units::{self, Depth};

/// One editable input of the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// Particle diameter.
    Diameter,
    /// Clean-plate field.
    Field,
    /// Depth of the one-off predictions.
    Depth,
    /// Particle conductivity.
    SigmaParticle,
    /// Gas conductivity.
    SigmaGas,
    /// Deposition rate.
    Rate,
    /// Particle solid density.
    Density,
    /// Electrode-plate gap.
    Gap,
    /// Rap threshold E*/E.
    Threshold,
    /// Layer breakdown strength.
    Breakdown,
    /// How long to follow the deposit.
    Duration,
    /// Coefficient set.
    Coefficients,
}

impl Field {
    /// Every field, in screen order.
    pub const ALL: [Field; 12] = [
        Field::Diameter,
        Field::Field,
        Field::Depth,
        Field::SigmaParticle,
        Field::SigmaGas,
        Field::Rate,
        Field::Density,
        Field::Gap,
        Field::Threshold,
        Field::Breakdown,
        Field::Duration,
        Field::Coefficients,
    ];

    /// The label shown on screen.
    pub fn label(self) -> &'static str {
        match self {
            Field::Diameter => "diameter",
            Field::Field => "field",
            Field::Depth => "depth",
            Field::SigmaParticle => "σ particle",
            Field::SigmaGas => "σ gas",
            Field::Rate => "rate",
            Field::Density => "density",
            Field::Gap => "gap",
            Field::Threshold => "threshold",
            Field::Breakdown => "breakdown",
            Field::Duration => "duration",
            Field::Coefficients => "coefficients",
        }
    }

    /// The field's value as shown, with its unit.
    pub fn display(self, scene: &Scene, coefficients_name: &str) -> String {
        use units::{FIELD_DISPLAY, LENGTH_DISPLAY, Pretty, Sci, TIME_DISPLAY};
        match self {
            Field::Diameter => Pretty(scene.diameter_m, LENGTH_DISPLAY).to_string(),
            Field::Field => Pretty(scene.field_v_per_m, FIELD_DISPLAY).to_string(),
            Field::Depth => match scene.depth {
                Depth::Diameters(count) => format!("{} d", Sci(count)),
                Depth::Metres(metres) => Pretty(metres, LENGTH_DISPLAY).to_string(),
            },
            Field::SigmaParticle => format!("{} S/m", Sci(scene.sigma_particle_s_per_m)),
            Field::SigmaGas => format!("{} S/m", Sci(scene.sigma_gas_s_per_m)),
            Field::Rate => scene.rate.to_string(),
            Field::Density => format!("{} kg/m3", Sci(scene.particle_density_kg_per_m3)),
            Field::Gap => Pretty(scene.gap_m, LENGTH_DISPLAY).to_string(),
            Field::Threshold => format!("{} E*/E", Sci(scene.threshold)),
            Field::Breakdown => Pretty(scene.breakdown_field_v_per_m, FIELD_DISPLAY).to_string(),
            Field::Duration => Pretty(scene.duration_s, TIME_DISPLAY).to_string(),
            Field::Coefficients => coefficients_name.to_string(),
        }
    }

    /// The value as a user would type it, to start an edit from.
    fn edit_text(self, scene: &Scene, coefficients_name: &str) -> String {
        self.display(scene, coefficients_name)
            .replace(' ', "")
            .replace("E*/E", "")
            .replace("µm", "um")
    }

    /// Parses `text` and stores it in `scene`; coefficients are handled by the caller.
    fn set(self, scene: &mut Scene, text: &str) -> Result<(), String> {
        let error = |e: units::UnitError| e.to_string();
        let text = text.trim();
        match self {
            Field::Diameter => scene.diameter_m = units::parse_positive(text, units::LENGTH).map_err(error)?,
            Field::Field => scene.field_v_per_m = units::parse_positive(text, units::FIELD).map_err(error)?,
            Field::Depth => scene.depth = Depth::parse(text).map_err(error)?,
            Field::SigmaParticle => {
                scene.sigma_particle_s_per_m = units::parse_positive(text, units::CONDUCTIVITY).map_err(error)?
            }
            Field::SigmaGas => {
                scene.sigma_gas_s_per_m = units::parse_positive(text, units::CONDUCTIVITY).map_err(error)?
            }
            Field::Rate => scene.rate = DepositionRate::parse(text).map_err(error)?,
            Field::Density => {
                scene.particle_density_kg_per_m3 = units::parse_positive(text, units::DENSITY).map_err(error)?
            }
            Field::Gap => scene.gap_m = units::parse_positive(text, units::LENGTH).map_err(error)?,
            Field::Threshold => {
                let value = units::parse(text, units::RATIO).map_err(error)?;
                if !(value > 0.0 && value < 1.0) {
                    return Err(format!("'{text}' is not a threshold: E*/E must be between 0 and 1"));
                }
                scene.threshold = value;
            }
            Field::Breakdown => {
                scene.breakdown_field_v_per_m = units::parse_positive(text, units::FIELD).map_err(error)?
            }
            Field::Duration => scene.duration_s = units::parse_positive(text, units::TIME).map_err(error)?,
            Field::Coefficients => {}
        }
        Ok(())
    }

    /// Nudges the value one step up (`direction` +1) or down (-1): log steps
    /// of a tenth of a decade for d, E, conductivities and rate, linear steps
    /// elsewhere.
    fn nudge(self, scene: &mut Scene, direction: f64) {
        let log_step = 10f64.powf(0.1 * direction);
        match self {
            Field::Diameter => scene.diameter_m *= log_step,
            Field::Field => scene.field_v_per_m *= log_step,
            Field::SigmaParticle => scene.sigma_particle_s_per_m *= log_step,
            Field::SigmaGas => scene.sigma_gas_s_per_m *= log_step,
            Field::Rate => {
                scene.rate = match scene.rate {
                    DepositionRate::Particles(v) => DepositionRate::Particles(v * log_step),
                    DepositionRate::Mass(v) => DepositionRate::Mass(v * log_step),
                }
            }
            Field::Depth => {
                scene.depth = match scene.depth {
                    Depth::Diameters(count) => Depth::Diameters((count + direction).max(1.0)),
                    Depth::Metres(metres) => Depth::Metres(metres * log_step),
                }
            }
            Field::Density => {
                scene.particle_density_kg_per_m3 = (scene.particle_density_kg_per_m3 + 100.0 * direction).max(100.0)
            }
            Field::Gap => scene.gap_m = (scene.gap_m + 1e-3 * direction).max(1e-3),
            Field::Threshold => scene.threshold = (scene.threshold + 0.05 * direction).clamp(0.05, 0.95),
            Field::Breakdown => {
                scene.breakdown_field_v_per_m = (scene.breakdown_field_v_per_m + 1e5 * direction).max(1e5)
            }
            Field::Duration => scene.duration_s = (scene.duration_s + 300.0 * direction).max(300.0),
            Field::Coefficients => {}
        }
    }
}

/// Where a preset comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum PresetSource {
    /// Compiled into the binary.
    BuiltIn,
    /// A TOML file.
    File(PathBuf),
}

/// A preset the picker offers.
#[derive(Debug, Clone, PartialEq)]
pub struct PresetEntry {
    /// Shown name.
    pub name: String,
    /// Where it is.
    pub source: PresetSource,
}

/// Which conductivity models the decay panel draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelSelection {
    /// All three.
    All,
    /// Just one.
    One(ConductivityModel),
}

impl ModelSelection {
    /// The models selected.
    pub fn models(self) -> Vec<ConductivityModel> {
        match self {
            ModelSelection::All => ConductivityModel::ALL.to_vec(),
            ModelSelection::One(model) => vec![model],
        }
    }

    fn next(self) -> ModelSelection {
        match self {
            ModelSelection::All => ModelSelection::One(ConductivityModel::Previous),
            ModelSelection::One(ConductivityModel::Previous) => ModelSelection::One(ConductivityModel::Empirical),
            ModelSelection::One(ConductivityModel::Empirical) => ModelSelection::One(ConductivityModel::Modified),
            ModelSelection::One(ConductivityModel::Modified) => ModelSelection::All,
        }
    }

    /// Shown name.
    pub fn name(self) -> &'static str {
        match self {
            ModelSelection::All => "all models",
            ModelSelection::One(model) => model.name(),
        }
    }
}

/// A modal overlay.
#[derive(Debug, Clone, PartialEq)]
pub enum Overlay {
    /// The key reference.
    Help,
    /// Choosing a preset; the index is the highlighted entry.
    Presets(usize),
    /// Typing a file name to save the scene to.
    SaveAs(String),
    /// The file exists: overwrite it?
    ConfirmOverwrite(PathBuf),
}

/// Something that happened, from a key or from the outside.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Move to the previous field (or picker entry).
    Up,
    /// Move to the next field (or picker entry).
    Down,
    /// Next field.
    Tab,
    /// Previous field.
    BackTab,
    /// Start or accept an edit, or choose in a picker.
    Enter,
    /// Cancel an edit or close an overlay.
    Escape,
    /// A typed character.
    Char(char),
    /// Delete the last typed character.
    Backspace,
    /// Quit.
    Quit,
    /// A periodic tick (nothing yet; background jobs will report through it).
    Tick,
    /// A preset file was read (or could not be).
    PresetLoaded(Result<Scene, String>),
    /// A coefficient file was read (or could not be).
    CoefficientsLoaded(String, Result<Coefficients, String>),
    /// A save found the file already there.
    SaveExists(PathBuf),
    /// Files were written (or the write failed).
    Written(Result<Vec<PathBuf>, String>),
    /// The DEM run reports, `elapsed_s` of wall time after it started.
    DemProgress {
        /// The run's report.
        progress: crate::dem::Progress,
        /// Wall time since the start [s].
        elapsed_s: f64,
    },
    /// The DEM run ended and was stored, or it could not run or be stored.
    DemEnded(Box<Result<DemOutcome, String>>),
}

/// What the event loop must do for the state.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// Read a preset file and answer with [`Action::PresetLoaded`].
    LoadPreset(PathBuf),
    /// Read a coefficient file and answer with [`Action::CoefficientsLoaded`].
    LoadCoefficients(PathBuf),
    /// Write the scene; unless `overwrite`, answer [`Action::SaveExists`] if the file is there.
    SaveScene {
        /// Target file.
        path: PathBuf,
        /// The TOML text.
        text: String,
        /// Replace an existing file.
        overwrite: bool,
    },
    /// Write the decay chart and the predictions, under names not yet taken.
    Export {
        /// Stem for both file names.
        stem: String,
        /// The SVG chart.
        svg: String,
        /// The predictions CSV.
        csv: String,
    },
    /// Start a DEM run of this scene in the background; it answers with
    /// [`Action::DemProgress`] and, once stored, [`Action::DemEnded`].
    StartDem(Box<crate::dem::DemScene>),
    /// Ask the DEM run to stop; it still ends with [`Action::DemEnded`].
    CancelDem,
}

/// The whole TUI state.
#[derive(Debug, Clone)]
pub struct App {
    /// The scene being explored.
    pub scene: Scene,
    /// Its coefficient set.
    pub coefficients: Coefficients,
    /// The highlighted field.
    pub selected: usize,
    /// The text being typed, when editing the selected field.
    pub editing: Option<String>,
    /// The last invalid entry's message, shown beside its field.
    pub field_error: Option<(Field, String)>,
    /// The decay panel's circuit.
    pub circuit: Circuit,
    /// The decay panel's models.
    pub models: ModelSelection,
    /// The presets the picker offers.
    pub presets: Vec<PresetEntry>,
    /// A modal overlay, if open.
    pub overlay: Option<Overlay>,
    /// One line of news (a written file, a loaded preset, an error).
    pub status: String,
    /// Predictions at the scene's point, or why there are none.
    pub prediction: Result<Prediction, String>,
    /// The decay curves, or why there are none.
    pub curves: Result<Vec<Curve>, String>,
    /// The DEM run started from the jobs panel.
    pub dem: DemJob,
    /// Set when the user quits.
    pub should_quit: bool,
}

/// Samples per decay curve in the panel: enough for a terminal chart and
/// cheap to recompute on every edit (events are found exactly regardless).
pub const CHART_SAMPLES: f64 = 400.0;

impl App {
    /// A new app on `scene` with the given presets.
    pub fn new(scene: Scene, coefficients: Coefficients, presets: Vec<PresetEntry>) -> App {
        let mut app = App {
            scene,
            coefficients,
            selected: 0,
            editing: None,
            field_error: None,
            circuit: Circuit::ConstantVoltage,
            models: ModelSelection::All,
            presets,
            overlay: None,
            status: "Enter edits a field, ? shows the keys".to_string(),
            prediction: Err(String::new()),
            curves: Ok(Vec::new()),
            dem: DemJob::Idle,
            should_quit: false,
        };
        app.recompute();
        app
    }

    /// The highlighted field.
    pub fn selected_field(&self) -> Field {
        Field::ALL[self.selected]
    }

    /// The built-in presets, for a picker without files.
    pub fn built_in_presets() -> Vec<PresetEntry> {
        crate::deposit::scene::BUILT_IN_PRESETS
            .iter()
            .map(|(name, _)| PresetEntry {
                name: (*name).to_string(),
                source: PresetSource::BuiltIn,
            })
            .collect()
    }

    /// Recomputes predictions and curves from the scene.
    pub fn recompute(&mut self) {
        let inputs = Inputs {
            diameter_m: self.scene.diameter_m,
            field_v_per_m: self.scene.field_v_per_m,
            depth_m: self.scene.depth.metres(self.scene.diameter_m),
            sigma_particle_s_per_m: self.scene.sigma_particle_s_per_m,
        };
        self.prediction = model::predict(&inputs, &self.coefficients).map_err(|e| e.to_string());
        let options = DecayOptions {
            output_step_s: self.scene.duration_s / CHART_SAMPLES,
            tolerance: 1e-9,
            max_step_s: self.scene.duration_s / 60.0,
            ..DecayOptions::default()
        };
        self.curves = self
            .models
            .models()
            .into_iter()
            .map(|model| {
                simulate(&self.scene, &self.coefficients, model, self.circuit, &options)
                    .map_err(|e| format!("{model}: {e}"))
            })
            .collect();
    }

    /// The predictions as CSV (the same columns as `dustcake predict --format csv`).
    pub fn predictions_csv(&self) -> String {
        use crate::cli::predict::{Grid, write_csv};
        let grid = Grid::new(
            vec![self.scene.diameter_m],
            vec![self.scene.field_v_per_m],
            vec![self.scene.depth],
            vec![self.scene.sigma_particle_s_per_m],
        );
        let mut bytes = Vec::new();
        if let Ok(grid) = grid {
            let _ = write_csv(&mut bytes, &grid, &self.coefficients, &ConductivityModel::ALL, true);
        }
        String::from_utf8(bytes).unwrap_or_default()
    }

    fn set_error(&mut self, field: Field, message: String) {
        self.status = format!("{}: {message}", field.label());
        self.field_error = Some((field, message));
    }
}

/// Applies one action; returns what the event loop must do.
pub fn update(app: &mut App, action: Action) -> Vec<Effect> {
    // Answers from the event loop first: they arrive whatever is on screen.
    match action {
        Action::PresetLoaded(result) => {
            match result {
                Ok(scene) => load_scene(app, scene),
                Err(message) => app.status = message,
            }
            return Vec::new();
        }
        Action::CoefficientsLoaded(name, result) => {
            match result {
                Ok(coefficients) => {
                    app.coefficients = coefficients;
                    app.scene.coefficients = name;
                    app.field_error = None;
                    app.status = format!("coefficients '{}' loaded", app.coefficients.name);
                    app.recompute();
                }
                Err(message) => app.set_error(Field::Coefficients, message),
            }
            return Vec::new();
        }
        Action::SaveExists(path) => {
            app.status = format!("{} exists: overwrite it? (y/n)", path.display());
            app.overlay = Some(Overlay::ConfirmOverwrite(path));
            return Vec::new();
        }
        Action::Written(result) => {
            app.status = match result {
                Ok(paths) => format!(
                    "wrote {}",
                    paths
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(" and ")
                ),
                Err(message) => message,
            };
            return Vec::new();
        }
        Action::Quit => return quit(app),
        Action::Tick => return Vec::new(),
        Action::DemProgress { progress, elapsed_s } => {
            if let DemJob::Running(run) = &mut app.dem {
                run.settling = super::dem::is_settling(&progress, run.settling);
                run.progress = Some((progress, elapsed_s));
            }
            return Vec::new();
        }
        Action::DemEnded(result) => {
            match *result {
                Ok(outcome) => {
                    app.status = format!(
                        "DEM run {} after {} steps in {:.1} s ({:.2e} particle-steps/s on {}); stored in {}",
                        outcome.status,
                        outcome.steps,
                        outcome.wall_s,
                        outcome.particle_steps_per_second,
                        crate::cli::dem::workers_sentence(outcome.threads, outcome.threads),
                        outcome.folder.display()
                    );
                    app.dem = DemJob::Ended(outcome);
                }
                Err(message) => {
                    app.status = format!("DEM run failed: {message}");
                    app.dem = DemJob::Failed(message);
                }
            }
            return Vec::new();
        }
        _ => {}
    }
    match app.overlay.clone() {
        Some(overlay) => update_overlay(app, overlay, action),
        None if app.editing.is_some() => update_editing(app, action),
        None => update_browsing(app, action),
    }
}

fn load_scene(app: &mut App, scene: Scene) {
    let name = scene.name.clone();
    let wants = scene.coefficients.clone();
    app.scene = scene;
    app.field_error = None;
    app.editing = None;
    app.status = format!("preset '{name}' loaded");
    if wants == "thesis" {
        app.coefficients = Coefficients::thesis();
    } else if wants != app.coefficients.name {
        app.status = format!(
            "preset '{name}' loaded; its coefficients '{wants}' are not loaded, keeping '{}'",
            app.coefficients.name
        );
        app.scene.coefficients = app.coefficients.name.clone();
    }
    app.recompute();
}

fn update_browsing(app: &mut App, action: Action) -> Vec<Effect> {
    let count = Field::ALL.len();
    match action {
        Action::Up | Action::BackTab => app.selected = (app.selected + count - 1) % count,
        Action::Down | Action::Tab => app.selected = (app.selected + 1) % count,
        Action::Enter => {
            let field = app.selected_field();
            app.editing = Some(field.edit_text(&app.scene, &app.scene.coefficients));
            app.status = match field {
                Field::Coefficients => "type 'thesis' or a coefficient file, Enter to load, Esc to cancel".to_string(),
                _ => "type a value with its unit, Up/Down nudge, Enter accepts, Esc cancels".to_string(),
            };
        }
        Action::Char('q') => return quit(app),
        Action::Char('d') => return start_dem(app),
        Action::Char('x') => return cancel_dem(app),
        Action::Char('?') => app.overlay = Some(Overlay::Help),
        Action::Char('c') => {
            app.circuit = match app.circuit {
                Circuit::ConstantVoltage => Circuit::ConstantCurrent,
                Circuit::ConstantCurrent => Circuit::Layered,
                Circuit::Layered => Circuit::ConstantVoltage,
            };
            app.recompute();
        }
        Action::Char('m') => {
            app.models = app.models.next();
            app.recompute();
        }
        Action::Char('+') | Action::Char('=') => nudge(app, 1.0),
        Action::Char('-') => nudge(app, -1.0),
        Action::Char('p') => app.overlay = Some(Overlay::Presets(0)),
        Action::Char('s') => app.overlay = Some(Overlay::SaveAs(format!("{}.toml", app.scene.name))),
        Action::Char('e') => return export(app),
        _ => {}
    }
    Vec::new()
}

/// Quits; a DEM run under way is cancelled first, and the event loop
/// waits for it to store its packing.
fn quit(app: &mut App) -> Vec<Effect> {
    app.should_quit = true;
    if app.dem.is_running() {
        return vec![Effect::CancelDem];
    }
    Vec::new()
}

/// Starts a DEM run at the scene's diameter and field, unless one runs.
fn start_dem(app: &mut App) -> Vec<Effect> {
    if app.dem.is_running() {
        app.status = "a DEM run is under way: x cancels it".to_string();
        return Vec::new();
    }
    let scene = super::dem::scene_for(app.scene.diameter_m, app.scene.field_v_per_m);
    if let Err(e) = scene.validate() {
        app.status = format!("cannot start a DEM run: {e}");
        app.dem = DemJob::Failed(e.to_string());
        return Vec::new();
    }
    app.dem = DemJob::Running(DemRunning {
        diameter_m: app.scene.diameter_m,
        field_v_per_m: app.scene.field_v_per_m,
        particles: scene.particles,
        progress: None,
        settling: false,
        cancelling: false,
    });
    app.status = "DEM run started; the jobs panel shows it, x cancels".to_string();
    vec![Effect::StartDem(Box::new(scene))]
}

/// Asks the DEM run to stop.
fn cancel_dem(app: &mut App) -> Vec<Effect> {
    match &mut app.dem {
        DemJob::Running(run) if !run.cancelling => {
            run.cancelling = true;
            app.status = "cancelling the DEM run".to_string();
            vec![Effect::CancelDem]
        }
        DemJob::Running(_) => Vec::new(),
        _ => {
            app.status = "no DEM run to cancel".to_string();
            Vec::new()
        }
    }
}

fn nudge(app: &mut App, direction: f64) {
    let field = app.selected_field();
    if field == Field::Coefficients {
        return;
    }
    let before = app.scene.clone();
    field.nudge(&mut app.scene, direction);
    if let Err(error) = app.scene.validate() {
        app.scene = before;
        app.set_error(field, error.to_string());
        return;
    }
    app.field_error = None;
    app.recompute();
}

fn update_editing(app: &mut App, action: Action) -> Vec<Effect> {
    let field = app.selected_field();
    let Some(buffer) = app.editing.as_mut() else {
        return Vec::new();
    };
    match action {
        Action::Char(c) => buffer.push(c),
        Action::Backspace => {
            buffer.pop();
        }
        Action::Escape => {
            app.editing = None;
            app.status = "edit cancelled".to_string();
        }
        Action::Up | Action::Down if field != Field::Coefficients => {
            // Nudge the accepted value and show it in the edit line.
            let direction = if action == Action::Up { 1.0 } else { -1.0 };
            nudge(app, direction);
            app.editing = Some(field.edit_text(&app.scene, &app.scene.coefficients));
        }
        Action::Enter => {
            let text = buffer.clone();
            app.editing = None;
            if field == Field::Coefficients {
                let name = text.trim().to_string();
                if name == "thesis" {
                    return {
                        update(app, Action::CoefficientsLoaded(name, Ok(Coefficients::thesis())));
                        Vec::new()
                    };
                }
                return vec![Effect::LoadCoefficients(PathBuf::from(name))];
            }
            let mut scene = app.scene.clone();
            match field
                .set(&mut scene, &text)
                .and_then(|()| scene.validate().map_err(|e| e.to_string()))
            {
                Ok(()) => {
                    app.scene = scene;
                    app.field_error = None;
                    app.status = format!(
                        "{} set to {}",
                        field.label(),
                        field.display(&app.scene, &app.scene.coefficients)
                    );
                    app.recompute();
                }
                Err(message) => app.set_error(field, message),
            }
        }
        _ => {}
    }
    Vec::new()
}

fn update_overlay(app: &mut App, overlay: Overlay, action: Action) -> Vec<Effect> {
    match (overlay, action) {
        (Overlay::Help, Action::Escape | Action::Char('?') | Action::Char('q') | Action::Enter) => app.overlay = None,
        (Overlay::Presets(_), Action::Escape) => app.overlay = None,
        (Overlay::Presets(index), Action::Up) => {
            app.overlay = Some(Overlay::Presets(index.saturating_sub(1)));
        }
        (Overlay::Presets(index), Action::Down) => {
            app.overlay = Some(Overlay::Presets((index + 1).min(app.presets.len().saturating_sub(1))));
        }
        (Overlay::Presets(index), Action::Enter) => {
            app.overlay = None;
            if let Some(entry) = app.presets.get(index).cloned() {
                match entry.source {
                    PresetSource::BuiltIn => match Scene::built_in(&entry.name) {
                        Some(scene) => load_scene(app, scene),
                        None => app.status = format!("no built-in preset '{}'", entry.name),
                    },
                    PresetSource::File(path) => return vec![Effect::LoadPreset(path)],
                }
            }
        }
        (Overlay::SaveAs(_), Action::Escape) => {
            app.overlay = None;
            app.status = "save cancelled".to_string();
        }
        (Overlay::SaveAs(mut name), Action::Char(c)) => {
            name.push(c);
            app.overlay = Some(Overlay::SaveAs(name));
        }
        (Overlay::SaveAs(mut name), Action::Backspace) => {
            name.pop();
            app.overlay = Some(Overlay::SaveAs(name));
        }
        (Overlay::SaveAs(name), Action::Enter) => {
            app.overlay = None;
            let name = name.trim();
            if name.is_empty() {
                app.status = "no file name: nothing saved".to_string();
                return Vec::new();
            }
            return vec![Effect::SaveScene {
                path: PathBuf::from(name),
                text: app.scene.to_toml_string(),
                overwrite: false,
            }];
        }
        (Overlay::ConfirmOverwrite(path), Action::Char('y')) => {
            app.overlay = None;
            return vec![Effect::SaveScene {
                path,
                text: app.scene.to_toml_string(),
                overwrite: true,
            }];
        }
        (Overlay::ConfirmOverwrite(_), Action::Char('n') | Action::Escape) => {
            app.overlay = None;
            app.status = "not overwritten: nothing saved".to_string();
        }
        _ => {}
    }
    Vec::new()
}

fn export(app: &mut App) -> Vec<Effect> {
    let curves = match &app.curves {
        Ok(curves) if !curves.is_empty() => curves.clone(),
        Ok(_) => {
            app.status = "nothing to export".to_string();
            return Vec::new();
        }
        Err(message) => {
            app.status = format!("nothing to export: {message}");
            return Vec::new();
        }
    };
    // The same chart as `dustcake decay --svg`, at the command's 1 s resolution.
    let options = DecayOptions::default();
    let full: Result<Vec<Curve>, _> = curves
        .iter()
        .map(|c| simulate(&app.scene, &app.coefficients, c.model, c.circuit, &options))
        .collect();
    let svg = match full
        .map_err(|e| e.to_string())
        .and_then(|c| crate::plot::decay_svg(&app.scene, &c).map_err(|e| e.to_string()))
    {
        Ok(svg) => svg,
        Err(message) => {
            app.status = format!("cannot export: {message}");
            return Vec::new();
        }
    };
    vec![Effect::Export {
        stem: app.scene.name.clone(),
        svg,
        csv: app.predictions_csv(),
    }]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn app() -> App {
        App::new(Scene::default(), Coefficients::thesis(), App::built_in_presets())
    }

    fn type_text(app: &mut App, text: &str) {
        for c in text.chars() {
            update(app, Action::Char(c));
        }
    }

    fn edit(app: &mut App, field: Field, text: &str) {
        app.selected = Field::ALL.iter().position(|f| *f == field).unwrap();
        update(app, Action::Enter);
        app.editing = Some(String::new());
        type_text(app, text);
        update(app, Action::Enter);
    }

    #[test]
    fn editing_the_field_changes_predictions_as_the_models_say() {
        // Eq. 6.8: rho rises with E. From 10 kV/cm to 4 kV/cm at 10 um it must fall.
        let mut app = app();
        let before = app.prediction.clone().unwrap().structure.packing_fraction;
        edit(&mut app, Field::Field, "4kV/cm");
        assert!((app.scene.field_v_per_m - 4e5).abs() < 1e-6);
        let after = app.prediction.clone().unwrap().structure.packing_fraction;
        let by_hand = model::packing_fraction(1e-5, 4e5, &Coefficients::thesis()).unwrap();
        assert!(after < before && (after - by_hand).abs() < 1e-12);
        assert!(app.field_error.is_none());
    }

    #[test]
    fn an_invalid_entry_leaves_the_scene_unchanged_and_shows_the_error() {
        let mut app = app();
        let scene = app.scene.clone();
        edit(&mut app, Field::Diameter, "20 furlongs");
        assert_eq!(app.scene, scene);
        let (field, message) = app.field_error.clone().unwrap();
        assert_eq!(field, Field::Diameter);
        assert!(message.contains("unknown unit 'furlongs'"), "{message}");
        edit(&mut app, Field::Threshold, "1.5");
        assert_eq!(app.scene, scene);
        edit(&mut app, Field::Gap, "-1mm");
        assert_eq!(app.scene, scene);
    }

    #[test]
    fn escape_cancels_an_edit() {
        let mut app = app();
        let scene = app.scene.clone();
        update(&mut app, Action::Enter);
        type_text(&mut app, "5um");
        update(&mut app, Action::Escape);
        assert_eq!(app.scene, scene);
        assert!(app.editing.is_none());
    }

    #[test]
    fn nudging_steps_log_for_diameter_and_linear_for_threshold() {
        let mut app = app();
        update(&mut app, Action::Char('+'));
        assert!((app.scene.diameter_m - 1e-5 * 10f64.powf(0.1)).abs() < 1e-18);
        app.selected = Field::ALL.iter().position(|f| *f == Field::Threshold).unwrap();
        update(&mut app, Action::Char('-'));
        assert!((app.scene.threshold - 0.75).abs() < 1e-12);
        // While editing, Up nudges and shows the new value in the edit line.
        app.selected = 0;
        update(&mut app, Action::Enter);
        update(&mut app, Action::Up);
        assert!((app.scene.diameter_m - 1e-5 * 10f64.powf(0.2)).abs() < 1e-17);
        assert!(app.editing.clone().unwrap().ends_with("um"));
    }

    #[test]
    fn loading_a_preset_replaces_the_scene() {
        let mut app = app();
        update(&mut app, Action::Char('p'));
        let index = app.presets.iter().position(|p| p.name == "inlet-field").unwrap();
        for _ in 0..index {
            update(&mut app, Action::Down);
        }
        update(&mut app, Action::Enter);
        assert_eq!(app.scene, Scene::built_in("inlet-field").unwrap());
        assert!(app.status.contains("inlet-field"));
        // A preset file is read by the event loop, then handed back.
        app.presets.push(PresetEntry {
            name: "mine".into(),
            source: PresetSource::File("mine.toml".into()),
        });
        update(&mut app, Action::Char('p'));
        for _ in 0..10 {
            update(&mut app, Action::Down);
        }
        assert_eq!(
            update(&mut app, Action::Enter),
            vec![Effect::LoadPreset("mine.toml".into())]
        );
        update(
            &mut app,
            Action::PresetLoaded(Ok(Scene::built_in("outlet-field").unwrap())),
        );
        assert_eq!(app.scene.name, "outlet-field");
    }

    #[test]
    fn saving_never_overwrites_without_asking() {
        let mut app = app();
        update(&mut app, Action::Char('s'));
        let effects = update(&mut app, Action::Enter);
        let [
            Effect::SaveScene {
                path,
                overwrite: false,
                text,
            },
        ] = effects.as_slice()
        else {
            panic!("{effects:?}")
        };
        assert_eq!(Scene::from_toml_str(text).unwrap(), app.scene);
        update(&mut app, Action::SaveExists(path.clone()));
        assert!(matches!(app.overlay, Some(Overlay::ConfirmOverwrite(_))));
        assert!(update(&mut app, Action::Char('n')).is_empty());
        update(&mut app, Action::SaveExists(path.clone()));
        let effects = update(&mut app, Action::Char('y'));
        assert!(matches!(
            effects.as_slice(),
            [Effect::SaveScene { overwrite: true, .. }]
        ));
    }

    #[test]
    fn circuit_and_model_keys_switch_the_decay_panel() {
        let mut app = app();
        assert_eq!(app.curves.as_ref().unwrap().len(), 3);
        update(&mut app, Action::Char('c'));
        assert_eq!(app.circuit, Circuit::ConstantCurrent);
        assert!(
            app.curves
                .as_ref()
                .unwrap()
                .iter()
                .all(|c| c.circuit == Circuit::ConstantCurrent)
        );
        update(&mut app, Action::Char('m'));
        assert_eq!(app.curves.as_ref().unwrap().len(), 1);
        assert_eq!(app.curves.as_ref().unwrap()[0].model, ConductivityModel::Previous);
    }

    #[test]
    fn export_produces_the_decay_chart_and_predictions() {
        let mut app = app();
        let effects = update(&mut app, Action::Char('e'));
        let [Effect::Export { svg, csv, stem }] = effects.as_slice() else {
            panic!("{effects:?}")
        };
        assert_eq!(stem, "table-6.3");
        assert!(svg.starts_with("<svg") && svg.contains("empirical / constant-voltage"));
        assert!(csv.starts_with("diameter_m,") && csv.lines().count() == 2);
    }

    /// `d` asks the event loop to run the DEM at the scene's own d and E
    /// (the point the predictions panel shows), once at a time; `x` asks it
    /// to stop; the run's reports and its end come back as actions.
    #[test]
    fn d_measures_the_scenes_point_with_the_dem_and_x_cancels_it() {
        let mut app = app();
        app.scene.diameter_m = 2e-6;
        app.scene.field_v_per_m = 3e5;
        let effects = update(&mut app, Action::Char('d'));
        let [Effect::StartDem(scene)] = effects.as_slice() else {
            panic!("{effects:?}")
        };
        assert_eq!(scene.sizes.median_m().to_bits(), 2e-6f64.to_bits());
        assert_eq!(scene.field.field_v_per_m.to_bits(), 3e5f64.to_bits());
        assert!(app.dem.is_running());
        // One run at a time.
        assert!(update(&mut app, Action::Char('d')).is_empty());
        assert!(app.status.contains("x cancels"), "{}", app.status);
        // Reports update the panel's run; once all is down it is settling.
        update(
            &mut app,
            Action::DemProgress {
                progress: crate::cli::dem::tests::report(3500, 0.3),
                elapsed_s: 4.0,
            },
        );
        let DemJob::Running(run) = &app.dem else {
            panic!("{:?}", app.dem)
        };
        assert!(
            run.settling
                && run
                    .progress
                    .is_some_and(|(p, t)| p.deposited == 3500 && t.to_bits() == 4f64.to_bits())
        );
        assert_eq!(update(&mut app, Action::Char('x')), vec![Effect::CancelDem]);
        assert!(matches!(&app.dem, DemJob::Running(run) if run.cancelling));
        // A second x while it stops asks nothing more.
        assert!(update(&mut app, Action::Char('x')).is_empty());
        update(&mut app, Action::DemEnded(Box::new(Err("cannot write".to_string()))));
        assert_eq!(app.dem, DemJob::Failed("cannot write".to_string()));
        assert!(update(&mut app, Action::Char('x')).is_empty());
        assert_eq!(app.status, "no DEM run to cancel");
        // A report arriving after the end changes nothing.
        update(
            &mut app,
            Action::DemProgress {
                progress: crate::cli::dem::tests::report(1, 0.3),
                elapsed_s: 5.0,
            },
        );
        assert_eq!(app.dem, DemJob::Failed("cannot write".to_string()));
        // A new run, stored: the status line gives its cost in full.
        assert_eq!(update(&mut app, Action::Char('d')).len(), 1);
        let outcome = super::super::dem::tests::settled_outcome();
        update(&mut app, Action::DemEnded(Box::new(Ok(outcome.clone()))));
        assert_eq!(app.dem, DemJob::Ended(outcome));
        assert_eq!(
            app.status,
            "DEM run settled after 17005 steps in 65.0 s (1.20e7 particle-steps/s on 2 threads); stored in \
             dem-runs/tui-d10um-E1e6-s1"
        );
    }

    /// A point the DEM cannot take is refused before anything starts.
    #[test]
    fn a_dem_run_that_cannot_start_says_why() {
        let mut app = app();
        app.scene.field_v_per_m = 0.0;
        assert!(update(&mut app, Action::Char('d')).is_empty());
        assert!(
            matches!(&app.dem, DemJob::Failed(m) if m.contains("field")),
            "{:?}",
            app.dem
        );
        assert!(app.status.starts_with("cannot start a DEM run: "), "{}", app.status);
    }

    /// Quitting with a run under way cancels it (the event loop then waits
    /// for it to store its packing), so nothing of the run is lost.
    #[test]
    fn quitting_during_a_dem_run_cancels_it() {
        let mut app = app();
        update(&mut app, Action::Char('d'));
        assert_eq!(update(&mut app, Action::Char('q')), vec![Effect::CancelDem]);
        assert!(app.should_quit);
    }

    #[test]
    fn quit_keys() {
        let mut app = app();
        update(&mut app, Action::Char('q'));
        assert!(app.should_quit);
        let mut app = super::tests::app();
        update(&mut app, Action::Quit);
        assert!(app.should_quit);
    }
}
