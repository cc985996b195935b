//! Screen tests on ratatui's TestBackend: what a plant engineer would read
//! on the screen, checked in the buffer.

use ratatui::Terminal;
use ratatui::backend::TestBackend;

use super::app::{Action, App, Field, update};
use super::ui::render;
use crate::deposit::Scene;
use crate::model::Coefficients;

fn app() -> App {
    App::new(Scene::default(), Coefficients::thesis(), App::built_in_presets())
}

/// The screen as lines of text.
fn screen(app: &App, width: u16, height: u16) -> Vec<String> {
    let mut terminal = Terminal::new(TestBackend::new(width, height)).unwrap();
    terminal.draw(|frame| render(frame, app)).unwrap();
    let buffer = terminal.backend().buffer();
    (0..height)
        .map(|y| {
            (0..width)
                .map(|x| buffer[(x, y)].symbol().to_string())
                .collect::<String>()
        })
        .collect()
}

fn contains(lines: &[String], needle: &str) -> bool {
    lines.iter().any(|line| line.contains(needle))
}

/// Asserts that the screen shows every one of `needles`, printing it if not.
fn assert_shows(lines: &[String], needles: &[&str]) {
    for needle in needles {
        assert!(contains(lines, needle), "missing '{needle}' in\n{}", lines.join("\n"));
    }
}

fn assert_main_screen(lines: &[String]) {
    let text = lines.join("\n");
    // Title, the scene panel with units, the predictions of Table 6.3
    // (rho 0.5830 and z 5.529: physics.md's table), the three models with
    // validity in words, the decay panel and its events, the jobs panel.
    for needle in [
        "dustcake",
        "scene table-6.3",
        "diameter",
        "10 µm",
        "10 kV/cm",
        "2e-9 S/m",
        "1.56e7 /cm2/min",
        "0.5830",
        "5.529",
        "previous",
        "empirical",
        "modified",
        "in range",
        "decay · constant-voltage",
        "rap by",
        "jobs",
    ] {
        assert!(contains(lines, needle), "missing '{needle}' in\n{text}");
    }
}

#[test]
fn main_screen_at_80x24() {
    let lines = screen(&app(), 80, 24);
    assert_main_screen(&lines);
    assert_eq!(lines.len(), 24);
    assert!(contains(&lines, "packing 0.5830  z 5.529"), "compact structure line");
}

#[test]
fn main_screen_at_160x48() {
    let lines = screen(&app(), 160, 48);
    assert_main_screen(&lines);
    // The wide screen has room for words and the chart's axis titles.
    assert!(contains(&lines, "packing fraction 0.5830   coordination 5.529"));
    assert!(contains(&lines, "resistivity [Ω cm]"));
    assert!(contains(&lines, "E*/E"));
    assert!(contains(&lines, "60 min"));
}

#[test]
fn help_overlay_lists_the_keys() {
    let mut app = app();
    update(&mut app, Action::Char('?'));
    let lines = screen(&app, 100, 30);
    for needle in ["keys (Esc closes)", "switch circuit", "export the decay chart", "quit"] {
        assert!(contains(&lines, needle), "missing '{needle}'");
    }
    // Every entry whole at the smallest screen.
    let small = screen(&app, 80, 24);
    assert_shows(
        &small,
        &[
            "export the decay chart (SVG) and predictions (CSV)",
            "measure this d and E with the DEM (in the background)",
            "cancel the DEM run (its packing is kept)",
            "1.56e7/cm2/min, 1g/m2/s.",
        ],
    );
    update(&mut app, Action::Escape);
    assert!(!contains(&screen(&app, 100, 30), "keys (Esc closes)"));
}

#[test]
fn an_inline_error_is_shown_beside_its_field() {
    let mut app = app();
    update(&mut app, Action::Enter);
    app.editing = Some(String::new());
    for c in "20 furlongs".chars() {
        update(&mut app, Action::Char(c));
    }
    update(&mut app, Action::Enter);
    let lines = screen(&app, 100, 30);
    let diameter_row = lines.iter().position(|l| l.contains("diameter")).unwrap();
    assert!(
        lines[diameter_row].contains("10 µm"),
        "the old value stays: {}",
        lines[diameter_row]
    );
    assert!(
        lines[diameter_row + 1].contains("✗ unknown unit"),
        "{}",
        lines[diameter_row + 1]
    );
    assert!(contains(&lines, "diameter: unknown unit 'furlongs'"), "status line");
}

#[test]
fn an_edit_in_progress_shows_the_typed_text() {
    let mut app = app();
    app.selected = Field::ALL.iter().position(|f| *f == Field::Gap).unwrap();
    update(&mut app, Action::Enter);
    update(&mut app, Action::Char('5'));
    let lines = screen(&app, 80, 24);
    assert!(contains(&lines, "10mm5█"), "{}", lines.join("\n"));
}

#[test]
fn too_small_terminal_says_so() {
    let lines = screen(&app(), 79, 24);
    assert!(contains(&lines, "terminal too small: 79x24"), "{}", lines.join("\n"));
    assert!(contains(&screen(&app(), 100, 20), "needs at least 80x24"));
}

#[test]
fn extrapolated_predictions_say_so_in_words() {
    let mut app = app();
    app.scene.diameter_m = 5e-4;
    app.recompute();
    assert!(contains(&screen(&app, 160, 48), "EXTRAPOLATED"));
}

#[test]
fn preset_picker_lists_built_in_presets() {
    let mut app = app();
    update(&mut app, Action::Char('p'));
    let lines = screen(&app, 100, 30);
    for name in ["table-6.3", "inlet-field", "outlet-field", "high-resistivity"] {
        assert!(contains(&lines, name), "{name}");
    }
}

#[test]
fn key_events_map_to_actions() {
    use ratatui::crossterm::event::{Event, KeyCode, KeyEvent, KeyModifiers};
    let key = |code, modifiers| Event::Key(KeyEvent::new(code, modifiers));
    assert_eq!(
        super::action_for(key(KeyCode::Char('c'), KeyModifiers::CONTROL)),
        Some(Action::Quit)
    );
    assert_eq!(
        super::action_for(key(KeyCode::Char('c'), KeyModifiers::NONE)),
        Some(Action::Char('c'))
    );
    assert_eq!(
        super::action_for(key(KeyCode::Tab, KeyModifiers::NONE)),
        Some(Action::Tab)
    );
    assert_eq!(super::action_for(Event::Resize(100, 40)), None);
}

#[test]
fn the_jobs_panel_offers_a_dem_run_then_shows_what_it_measured() {
    let mut app = app();
    assert!(contains(&screen(&app, 80, 24), "no DEM run yet"));
    // A settling run's lines fit the panel too.
    app.dem = super::dem::DemJob::Running(super::dem::DemRunning {
        diameter_m: 1e-5,
        field_v_per_m: 1e6,
        particles: 3500,
        progress: Some((crate::cli::dem::tests::report(3500, 1.0), 10.0)),
        settling: true,
        cancelling: false,
    });
    let lines = screen(&app, 80, 24);
    assert_shows(
        &lines,
        &[
            "DEM 10 µm, 10 kV/cm, N 3500",
            "calm 120/2000 steps",
            "x cancels (packing is kept)",
        ],
    );
    app.dem = super::dem::DemJob::Ended(super::dem::tests::settled_outcome());
    // Every line fits the panel's six rows at the smallest screen.
    let lines = screen(&app, 80, 24);
    assert_shows(
        &lines,
        &[
            "DEM 10 µm, 10 kV/cm: settled",
            "ρ 0.5974 (Eq 6.8 0.5830 +2.5 %)",
            "z 5.548 (Eq 6.9 5.575 -0.5 %)",
            "N 3500, 17005 steps in 1:05",
            "dem-runs/tui-d10um-E1e6-s1",
        ],
    );
}

/// The background job the event loop starts for `d`: a small strong-field
/// scene (400 spheres in a 6 d box settle in a few thousand steps) runs to
/// rest, reports its progress, and is stored whole under the runs folder,
/// the second run of the same point beside the first, not over it.
#[test]
fn the_dem_job_runs_the_scene_reports_and_stores_it() {
    use std::sync::atomic::AtomicBool;
    let root = tempfile::tempdir().unwrap();
    let mut scene = super::dem::scene_for(1e-5, 1e6);
    scene.particles = 400;
    scene.box_side_diameters = 6.0;
    let (sender, reports) = std::sync::mpsc::channel();
    let cancel = AtomicBool::new(false);
    let outcome = super::run_dem_job(&scene, root.path(), 2, &cancel, &sender).expect("the run is stored");
    assert_eq!(outcome.status, "settled");
    let (rho, z) = outcome.measured.expect("a settled packing is measured");
    assert!((0.5..0.7).contains(&rho) && (4.0..7.0).contains(&z), "{rho} {z}");
    assert_eq!(outcome.folder, root.path().join("tui-d10um-E1e6-s1"));
    let record: toml::Value =
        toml::from_str(&std::fs::read_to_string(outcome.folder.join("run.toml")).unwrap()).unwrap();
    assert_eq!(record["status"].as_str(), Some("settled"));
    assert_eq!(record["steps"].as_integer(), Some(outcome.steps as i64));
    // The first report goes out at once; later ones at most every 200 ms.
    let first = reports.try_recv().expect("a report");
    assert!(matches!(first, Action::DemProgress { .. }), "{first:?}");
    // Cancelled at once, the same point is stored beside the first run.
    let cancelled = AtomicBool::new(true);
    let second = super::run_dem_job(&scene, root.path(), 2, &cancelled, &sender).expect("the run is stored");
    assert_eq!(second.status, "cancelled");
    assert_eq!(second.folder, root.path().join("tui-d10um-E1e6-s1-2"));
    assert!(second.measured.is_none() && second.measurement_error.is_some());
    // A runs folder that cannot be made stops the job before it runs.
    let blocked = root.path().join("a-file");
    std::fs::write(&blocked, "not a folder").unwrap();
    let error = super::run_dem_job(&scene, &blocked.join("runs"), 2, &cancel, &sender).expect_err("no folder");
    assert!(error.starts_with("cannot create the runs folder '"), "{error}");
}

#[test]
fn a_dem_run_that_panics_is_reported_not_left_running() {
    let text = super::panic_sentence(&"index out of bounds");
    assert_eq!(
        text,
        "the run stopped on an internal error (index out of bounds); please report it"
    );
    assert!(super::panic_sentence(&String::from("owned")).contains("(owned)"));
    assert!(super::panic_sentence(&42).contains("(no message)"));
    // The job's thread runs under this guard: a panic comes back as the
    // job's error, which the panel shows as failed.
    let ended = super::guarded(|| panic!("boom {}", 7));
    assert_eq!(
        ended,
        Err("the run stopped on an internal error (boom 7); please report it".to_string())
    );
}
