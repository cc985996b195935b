//! The interactive terminal UI for plant engineers: edit a scene, see every
//! prediction and the field-decay curve at once, with what to act on.
//!
//! Shape: [`app::App`] holds the state, [`app::update`] applies an action
//! and returns effects (file I/O) that this loop performs and answers as
//! actions, [`ui::render`] only reads the state. One loop serves input, a
//! tick, and a channel for background jobs (DEM runs, in a later version).
//! `ratatui::init` installs a panic hook that restores the terminal; the
//! loop restores it on quit and on error.

pub mod app;
pub mod ui;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::mpsc::Receiver;
use std::time::Duration;

use anyhow::Context;
use ratatui::DefaultTerminal;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use crate::deposit::Scene;
use crate::model::Coefficients;
use app::{Action, App, Effect, PresetEntry, PresetSource};

/// A message from a background job (reserved for DEM runs).
#[derive(Debug, Clone, PartialEq)]
pub enum JobMessage {
    /// A line of progress to show.
    Progress(String),
}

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
    // No job runs yet; the sender stays here so the channel stays open.
    let (_jobs_sender, jobs) = std::sync::mpsc::channel::<JobMessage>();
    let mut terminal = ratatui::init();
    let result = event_loop(&mut terminal, app, &jobs);
    ratatui::restore();
    result
}

fn event_loop(terminal: &mut DefaultTerminal, mut app: App, jobs: &Receiver<JobMessage>) -> anyhow::Result<()> {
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
        while let Ok(JobMessage::Progress(line)) = jobs.try_recv() {
            app.status = line;
        }
        while let Some(action) = actions.pop_front() {
            for effect in app::update(&mut app, action) {
                actions.push_back(perform(effect));
            }
        }
    }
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
