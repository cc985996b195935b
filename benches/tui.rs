//! TUI responsiveness. Target (issue 4): a full update (an edit that
//! recomputes predictions and the decay curves) plus drawing a frame at
//! 160x48 in under 5 ms.

use criterion::{Criterion, criterion_group, criterion_main};
use dustcake::deposit::{Circuit, Scene};
use dustcake::model::Coefficients;
use dustcake::tui::app::{Action, App, update};
use dustcake::tui::ui::render;
use ratatui::Terminal;
use ratatui::backend::TestBackend;

fn edit_and_draw(c: &mut Criterion) {
    for circuit in [Circuit::ConstantVoltage, Circuit::ConstantCurrent, Circuit::Layered] {
        let mut app = App::new(Scene::default(), Coefficients::thesis(), App::built_in_presets());
        app.circuit = circuit;
        app.recompute();
        let mut terminal = Terminal::new(TestBackend::new(160, 48)).expect("test terminal");
        let mut up = true;
        c.bench_function(
            &format!("tui: nudge the diameter + draw 160x48, {circuit}, 3 models"),
            |b| {
                b.iter(|| {
                    // Alternate up and down so the scene stays where it started.
                    update(&mut app, Action::Char(if up { '+' } else { '-' }));
                    up = !up;
                    terminal.draw(|frame| render(frame, &app)).expect("draw");
                })
            },
        );
    }
}

criterion_group!(benches, edit_and_draw);
criterion_main!(benches);
