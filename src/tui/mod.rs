//! The interactive terminal UI for plant engineers: edit a scene, see every
//! prediction and the field-decay curve at once, with what to act on.
//!
//! Shape: [`app::App`] holds the state, [`app::update`] applies an action
//! and returns effects (file I/O) that this loop performs and answers as
//! actions, [`ui::render`] only reads the state. One loop serves input, a
//! tick, and a channel for the background DEM run ([`dem`]), whose reports
//! arrive as actions. `ratatui::init` installs a panic hook that restores
//! the terminal; the loop restores it on quit and on error, and a DEM run
//! still going then is cancelled and stored before the program ends.

pub mod app;
pub mod dem;
pub mod ui;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::time::{Duration, Instant};

use anyhow::Context;
use ratatui::DefaultTerminal;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use crate::dem::DemScene;
use crate::deposit::Scene;
use crate::model::Coefficients;
use crate::store;
use app::{Action, App, Effect, PresetEntry, PresetSource};

/// How often the loop wakes without input.
pub const TICK: Duration = Duration::from_millis(250);

/// The built-in presets and the `*.toml` scenes in `folder` (if it exists).
pub fn discover_presets(folder: &Path) -> Vec<PresetEntry> {
    let mut entries = App::built_in_presets();
    let Ok(listing) = std::fs::read_dir(folder) else {
        return entries;
    };
    let mut files: Vec<PathBuf> = listing
        .filter_map(Result::ok)
        .map(|entry| entry.path())
        .filter(|path| path.extension().is_some_and(|ext| ext == "toml"))
        .collect();
    files.sort();
    for path in files {
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        if !entries.iter().any(|entry| entry.name == name) {
            entries.push(PresetEntry {
                name,
                source: PresetSource::File(path),
            });
        }
    }
    entries
}

/// Runs the TUI on `scene` until the user quits.
pub fn run(scene: Scene, coefficients: Coefficients) -> anyhow::Result<()> {
    let presets = discover_presets(Path::new("presets"));
    let app = App::new(scene, coefficients, presets);
    let (sender, jobs) = std::sync::mpsc::channel::<Action>();
    let mut worker = None;
    let mut terminal = ratatui::init();
    let result = event_loop(&mut terminal, app, &sender, &jobs, &mut worker);
    ratatui::restore();
    if let Some(worker) = worker {
        // Quitting asked it to stop; on an error ask here. It stores the
        // packing as it stands, so nothing of the run is lost.
        worker.cancel.store(true, Ordering::SeqCst);
        if !worker.handle.is_finished() {
            eprintln!("dustcake: storing the cancelled DEM run in {}/ ...", dem::RUNS_FOLDER);
        }
        let _ = worker.handle.join();
        while let Ok(action) = jobs.try_recv() {
            if let Action::DemEnded(ended) = action {
                match *ended {
                    Ok(outcome) => eprintln!(
                        "dustcake: the DEM run ended {} and is stored in {}",
                        outcome.status,
                        outcome.folder.display()
                    ),
                    Err(message) => eprintln!("dustcake: the DEM run failed: {message}"),
                }
            }
        }
    }
    result
}

/// The background DEM run: its cancel flag and its thread.
struct DemWorker {
    cancel: Arc<AtomicBool>,
    handle: std::thread::JoinHandle<()>,
}

fn event_loop(
    terminal: &mut DefaultTerminal,
    mut app: App,
    sender: &Sender<Action>,
    jobs: &Receiver<Action>,
    worker: &mut Option<DemWorker>,
) -> anyhow::Result<()> {
    loop {
        terminal
            .draw(|frame| ui::render(frame, &app))
            .context("cannot draw the terminal")?;
        if app.should_quit {
            return Ok(());
        }
        let mut actions = VecDeque::new();
        if event::poll(TICK).context("cannot read the terminal")? {
            if let Some(action) = action_for(event::read().context("cannot read the terminal")?) {
                actions.push_back(action);
            }
        } else {
            actions.push_back(Action::Tick);
        }
        while let Ok(action) = jobs.try_recv() {
            actions.push_back(action);
        }
        while let Some(action) = actions.pop_front() {
            for effect in app::update(&mut app, action) {
                match effect {
                    Effect::StartDem(scene) => {
                        let cancel = Arc::new(AtomicBool::new(false));
                        let (flag, sender) = (Arc::clone(&cancel), sender.clone());
                        let handle = std::thread::spawn(move || {
                            let ended = guarded(|| {
                                run_dem_job(
                                    &scene,
                                    Path::new(dem::RUNS_FOLDER),
                                    crate::cli::dem::all_cores(),
                                    &flag,
                                    &sender,
                                )
                            });
                            let _ = sender.send(Action::DemEnded(Box::new(ended)));
                        });
                        *worker = Some(DemWorker { cancel, handle });
                    }
                    Effect::CancelDem => {
                        if let Some(worker) = worker.as_ref() {
                            worker.cancel.store(true, Ordering::SeqCst);
                        }
                    }
                    other => actions.push_back(perform(other)),
                }
            }
        }
        if worker.as_ref().is_some_and(|w| w.handle.is_finished()) && !app.dem.is_running() {
            *worker = None;
        }
    }
}

/// Runs a job, turning a panic in it (a bug) into its error: the job must
/// still end, or the panel would show it running forever.
fn guarded(job: impl FnOnce() -> Result<dem::DemOutcome, String>) -> Result<dem::DemOutcome, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(job))
        .unwrap_or_else(|panic| Err(panic_sentence(panic.as_ref())))
}

/// A panic's message as the jobs panel shows it.
fn panic_sentence(panic: &(dyn std::any::Any + Send)) -> String {
    let message = panic
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "no message".to_string());
    format!("the run stopped on an internal error ({message}); please report it")
}

/// How often a DEM run's reports reach the screen at most: the run reports
/// every 2000 steps, hundreds of times a second on a small scene.
const DEM_REPORT_EVERY: Duration = Duration::from_millis(200);

/// Runs `scene` on `threads` workers until it settles, hits its cap, fails
/// or `cancel` is set, sending its reports to `sender` as
/// [`Action::DemProgress`]; then stores it under `root` (as
/// `tui-d<d>-E<E>-s<seed>`, with `-2`, `-3`, ... if taken) whatever its
/// status, and returns what the jobs panel shows.
pub fn run_dem_job(
    scene: &DemScene,
    root: &Path,
    threads: usize,
    cancel: &AtomicBool,
    sender: &Sender<Action>,
) -> Result<dem::DemOutcome, String> {
    // Where the run will go, first: a folder that cannot be made would
    // otherwise lose a finished run.
    std::fs::create_dir_all(root).map_err(|e| format!("cannot create the runs folder '{}': {e}", root.display()))?;
    let start = Instant::now();
    let mut last_sent: Option<Instant> = None;
    let mut progress = |p: &crate::dem::Progress| {
        if last_sent.is_some_and(|t| t.elapsed() < DEM_REPORT_EVERY) {
            return;
        }
        last_sent = Some(Instant::now());
        let _ = sender.send(Action::DemProgress {
            progress: *p,
            elapsed_s: start.elapsed().as_secs_f64(),
        });
    };
    let run =
        crate::cli::dem::execute(scene, None, None, threads, cancel, &mut progress).map_err(|e| format!("{e:#}"))?;
    let base = store::sweep::run_id("tui", scene.sizes.median_m(), scene.field.field_v_per_m, scene.seed);
    let id = std::iter::once(base.clone())
        .chain((2..).map(|n| format!("{base}-{n}")))
        .find(|id| !root.join(id).exists())
        .unwrap_or(base);
    let (manifest, files) = crate::cli::dem::to_stored(&id, &run);
    let folder = store::write_run(root, &manifest, &files, false).map_err(|e| e.to_string())?;
    let reason = match run.status.as_str() {
        "failed" => run.error.clone(),
        "not-settled" => Some(crate::cli::dem::not_settled_sentence(&run.sim)),
        _ => None,
    };
    Ok(dem::DemOutcome {
        diameter_m: scene.sizes.median_m(),
        field_v_per_m: scene.field.field_v_per_m,
        particles: scene.particles,
        status: run.status.clone(),
        reason,
        steps: run.sim.steps,
        wall_s: run.wall_s,
        particle_steps_per_second: manifest.particle_steps_per_second,
        threads: run.threads,
        measured: manifest
            .measurements
            .as_ref()
            .map(|m| (m.packing_fraction, m.coordination_number)),
        measurement_error: manifest.measurement_error.clone(),
        folder,
    })
}

/// The action for a terminal event; resizes just redraw.
pub fn action_for(event: Event) -> Option<Action> {
    let Event::Key(KeyEvent {
        code, modifiers, kind, ..
    }) = event
    else {
        return None;
    };
    if kind != KeyEventKind::Press {
        return None;
    }
    if modifiers.contains(KeyModifiers::CONTROL) && code == KeyCode::Char('c') {
        return Some(Action::Quit);
    }
    Some(match code {
        KeyCode::Up => Action::Up,
        KeyCode::Down => Action::Down,
        KeyCode::Tab => Action::Tab,
        KeyCode::BackTab => Action::BackTab,
        KeyCode::Enter => Action::Enter,
        KeyCode::Esc => Action::Escape,
        KeyCode::Backspace => Action::Backspace,
        KeyCode::Char(c) => Action::Char(c),
        _ => return None,
    })
}

/// A file name in the current folder not yet taken: `stem.ext`, `stem-2.ext`, ...
fn free_name(stem: &str, extension: &str) -> PathBuf {
    let first = PathBuf::from(format!("{stem}.{extension}"));
    if !first.exists() {
        return first;
    }
    (2..)
        .map(|n| PathBuf::from(format!("{stem}-{n}.{extension}")))
        .find(|path| !path.exists())
        .unwrap_or(first)
}

/// Carries out an effect and answers with its result.
pub fn perform(effect: Effect) -> Action {
    match effect {
        Effect::LoadPreset(path) => Action::PresetLoaded(
            std::fs::read_to_string(&path)
                .map_err(|e| format!("cannot read preset '{}': {e}", path.display()))
                .and_then(|text| {
                    Scene::from_toml_str(&text).map_err(|e| format!("cannot use preset '{}': {e}", path.display()))
                }),
        ),
        Effect::LoadCoefficients(path) => {
            let name = path.display().to_string();
            let result = crate::cli::load_coefficients(Some(&path)).map_err(|e| format!("{e:#}"));
            Action::CoefficientsLoaded(name, result)
        }
        Effect::SaveScene { path, text, overwrite } => {
            if !overwrite && path.exists() {
                return Action::SaveExists(path);
            }
            Action::Written(
                crate::cli::write_atomically(&path, text.as_bytes())
                    .map(|()| vec![path])
                    .map_err(|e| format!("{e:#}")),
            )
        }
        // The event loop runs these itself; nothing to answer.
        Effect::StartDem(_) | Effect::CancelDem => Action::Tick,
        Effect::Export { stem, svg, csv } => {
            let svg_path = free_name(&format!("dustcake-{stem}-decay"), "svg");
            let csv_path = free_name(&format!("dustcake-{stem}-predictions"), "csv");
            let written = crate::cli::write_atomically(&svg_path, svg.as_bytes())
                .and_then(|()| crate::cli::write_atomically(&csv_path, csv.as_bytes()))
                .map(|()| vec![svg_path, csv_path])
                .map_err(|e| format!("{e:#}"));
            Action::Written(written)
        }
    }
}

#[cfg(test)]
mod tests;
