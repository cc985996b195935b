//! Drawing the TUI: reads the state, never changes it. Every colour carries
//! its meaning in text too, so the screen reads without colour.

use ratatui::Frame;
use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Clear, Dataset, GraphType, List, ListItem, ListState, Paragraph, Wrap};

use super::app::{App, Field, Overlay};
use crate::deposit::Curve;
use crate::model::{ConductivityModel, Validity};
use crate::units::{self, LENGTH_DISPLAY, Pretty};

/// The smallest terminal the layout is drawn for.
pub const MIN_SIZE: (u16, u16) = (80, 24);

fn model_colour(model: ConductivityModel) -> Color {
    match model {
        ConductivityModel::Previous => Color::Blue,
        ConductivityModel::Empirical => Color::Yellow,
        ConductivityModel::Modified => Color::Green,
    }
}

/// Draws the whole screen.
pub fn render(frame: &mut Frame, app: &App) {
    let area = frame.area();
    if area.width < MIN_SIZE.0 || area.height < MIN_SIZE.1 {
        let message = format!(
            "terminal too small: {}x{}; dustcake needs at least {}x{}. Enlarge the window, or press q to quit.",
            area.width, area.height, MIN_SIZE.0, MIN_SIZE.1
        );
        let [_, middle, _] =
            Layout::vertical([Constraint::Fill(1), Constraint::Length(3), Constraint::Fill(1)]).areas(area);
        frame.render_widget(
            Paragraph::new(message)
                .alignment(Alignment::Center)
                .wrap(Wrap { trim: true }),
            middle,
        );
        return;
    }
    let [title, body, status] =
        Layout::vertical([Constraint::Length(1), Constraint::Fill(1), Constraint::Length(1)]).areas(area);
    render_title(frame, app, title);
    let [left, right] = Layout::horizontal([Constraint::Length(34), Constraint::Fill(1)]).areas(body);
    let scene_height = Field::ALL.len() as u16 + 2 + u16::from(app.field_error.is_some()) * 2;
    let [scene, jobs] = Layout::vertical([Constraint::Length(scene_height), Constraint::Fill(1)]).areas(left);
    render_scene(frame, app, scene);
    render_jobs(frame, app, jobs);
    let [predictions, decay] = Layout::vertical([Constraint::Length(7), Constraint::Fill(1)]).areas(right);
    render_predictions(frame, app, predictions);
    render_decay(frame, app, decay);
    render_status(frame, app, status);
    match &app.overlay {
        Some(Overlay::Help) => render_help(frame, area),
        Some(Overlay::Presets(index)) => render_presets(frame, app, *index, area),
        Some(Overlay::SaveAs(name)) => render_prompt(
            frame,
            area,
            " save scene ",
            &format!("file name: {name}█"),
            "Enter saves (never overwriting without asking), Esc cancels",
        ),
        Some(Overlay::ConfirmOverwrite(path)) => render_prompt(
            frame,
            area,
            " file exists ",
            &format!("{} already exists. Overwrite it?", path.display()),
            "y overwrites, n or Esc keeps the file",
        ),
        None => {}
    }
}

fn render_title(frame: &mut Frame, app: &App, area: Rect) {
    let line = Line::from(vec![
        " dustcake ".bold().reversed(),
        format!(" scene {} · coefficients {} · ", app.scene.name, app.coefficients.name).into(),
        "? help  q quit".dim(),
    ]);
    frame.render_widget(Paragraph::new(line), area);
}

fn render_scene(frame: &mut Frame, app: &App, area: Rect) {
    let mut lines = Vec::new();
    for (index, field) in Field::ALL.iter().enumerate() {
        let selected = index == app.selected;
        let value = match (&app.editing, selected) {
            (Some(buffer), true) => format!("{buffer}█"),
            _ => field.display(&app.scene, &app.scene.coefficients),
        };
        let marker = if selected { "›" } else { " " };
        let style = if selected {
            Style::new().add_modifier(Modifier::REVERSED)
        } else {
            Style::new()
        };
        lines.push(Line::from(vec![
            Span::raw(format!("{marker}{:<13}", field.label())),
            Span::styled(value, style),
        ]));
        if let Some((error_field, message)) = &app.field_error
            && error_field == field
        {
            lines.push(Line::from(Span::styled(
                format!("  ✗ {message}"),
                Style::new().fg(Color::Red),
            )));
        }
    }
    let block = Block::bordered().title(" scene ");
    frame.render_widget(Paragraph::new(lines).block(block).wrap(Wrap { trim: false }), area);
}

fn render_jobs(frame: &mut Frame, app: &App, area: Rect) {
    use super::dem::DemJob;
    let block = Block::bordered().title(" jobs ");
    let text = super::dem::lines(&app.dem, &app.coefficients);
    let style = match &app.dem {
        DemJob::Idle => Style::new().add_modifier(Modifier::DIM),
        DemJob::Failed(_) => Style::new().fg(Color::Red),
        DemJob::Running(_) | DemJob::Ended(_) => Style::new(),
    };
    // The warning reads in words; the colour only draws the eye to it.
    let lines: Vec<Line> = text
        .into_iter()
        .map(|line| {
            if line.starts_with("models off") {
                Line::styled(line, Style::new().fg(Color::Yellow).bold())
            } else {
                Line::from(line)
            }
        })
        .collect();
    frame.render_widget(
        Paragraph::new(lines)
            .style(style)
            .block(block)
            .wrap(Wrap { trim: true }),
        area,
    );
}

fn validity_span(validity: Validity) -> Span<'static> {
    match validity {
        Validity::InRange => Span::styled("in range", Style::new().fg(Color::Green)),
        Validity::Extrapolated => Span::styled("EXTRAPOLATED", Style::new().fg(Color::Yellow).bold()),
    }
}

fn render_predictions(frame: &mut Frame, app: &App, area: Rect) {
    let block = Block::bordered().title(format!(
        " predictions at d = {}, E = {}, H = {} ",
        Pretty(app.scene.diameter_m, LENGTH_DISPLAY),
        Pretty(app.scene.field_v_per_m, units::FIELD_DISPLAY),
        Field::Depth.display(&app.scene, "")
    ));
    let lines = match &app.prediction {
        Err(message) => vec![Line::from(Span::styled(
            format!("no prediction: {message}"),
            Style::new().fg(Color::Red),
        ))],
        Ok(p) => {
            // Wide terminals get words, narrow ones symbols; both keep units and validity.
            let wide = area.width >= 74;
            let structure = if wide {
                format!(
                    "packing fraction {:.4}   coordination {:.3}   contact diameter {} (surface {})",
                    p.structure.packing_fraction,
                    p.structure.coordination_number,
                    Pretty(p.structure.contact_diameter_m, LENGTH_DISPLAY),
                    Pretty(p.structure.contact_diameter_surface_m, LENGTH_DISPLAY),
                )
            } else {
                format!(
                    "packing {:.4}  z {:.3}  dc {}",
                    p.structure.packing_fraction,
                    p.structure.coordination_number,
                    Pretty(p.structure.contact_diameter_m, LENGTH_DISPLAY),
                )
            };
            let header = if wide {
                format!(
                    "{:<10} {:>11} {:>19}  validity",
                    "model", "σ [S/m]", "resistivity [Ω cm]"
                )
            } else {
                format!("{:<9} {:>9} {:>10}  validity", "model", "σ [S/m]", "res [Ω cm]")
            };
            let mut lines = vec![Line::from(structure), Line::from(header).bold()];
            for model in ConductivityModel::ALL {
                let line = match p.conductivity.get(model) {
                    Ok(sigma) => {
                        let resistivity = units::ohm_m_to_ohm_cm(1.0 / sigma);
                        let numbers = if wide {
                            format!(" {sigma:>11.3e} {resistivity:>19.3e}  ")
                        } else {
                            format!(" {sigma:>9.2e} {resistivity:>10.2e}  ")
                        };
                        let width = if wide { 10 } else { 9 };
                        Line::from(vec![
                            Span::styled(
                                format!("{:<width$}", model.name()),
                                Style::new().fg(model_colour(model)),
                            ),
                            Span::raw(numbers),
                            validity_span(p.validity),
                        ])
                    }
                    Err(error) => Line::from(vec![
                        Span::raw(format!("{:<10} ", model.name())),
                        Span::styled(format!("no value: {error}"), Style::new().fg(Color::Red)),
                    ]),
                };
                lines.push(line);
            }
            lines
        }
    };
    frame.render_widget(Paragraph::new(lines).block(block), area);
}

fn minutes(seconds: Option<f64>) -> String {
    seconds.map_or_else(|| "—".to_string(), |s| format!("{:.1}", s / 60.0))
}

fn event_lines(curves: &[Curve]) -> Vec<Line<'static>> {
    let mut lines = Vec::new();
    for curve in curves {
        let events = &curve.events;
        let mut spans = vec![
            Span::styled(
                format!("{:<10}", curve.model.name()),
                Style::new().fg(model_colour(curve.model)),
            ),
            Span::raw(format!(
                " rap by {:>5}  back corona {:>5}",
                minutes(events.rap_by_s),
                minutes(events.back_corona_s)
            )),
        ];
        if let (Some(t), Some(reason)) = (events.failed_s, events.failure) {
            spans.push(Span::styled(
                format!("  FAILED {:.1}: {}", t / 60.0, reason.code()),
                Style::new().fg(Color::Red),
            ));
        }
        if let Some(t) = events.extrapolated_from_s {
            spans.push(Span::styled(
                format!("  extrapolated from {:.1}", t / 60.0),
                Style::new().fg(Color::Yellow),
            ));
        }
        lines.push(Line::from(spans));
    }
    lines
}

fn render_decay(frame: &mut Frame, app: &App, area: Rect) {
    let block = Block::bordered().title(format!(
        " decay · {} · {} (c circuit, m model) ",
        app.circuit,
        app.models.name()
    ));
    let inner = block.inner(area);
    frame.render_widget(block, area);
    let curves = match &app.curves {
        Ok(curves) => curves,
        Err(message) => {
            frame.render_widget(
                Paragraph::new(format!("no curve: {message}"))
                    .red()
                    .wrap(Wrap { trim: true }),
                inner,
            );
            return;
        }
    };
    let events = event_lines(curves);
    let [chart_area, events_area] =
        Layout::vertical([Constraint::Fill(1), Constraint::Length(events.len() as u16 + 1)]).areas(inner);

    let duration_min = app.scene.duration_s / 60.0;
    let series: Vec<Vec<(f64, f64)>> = curves
        .iter()
        .map(|c| c.points.iter().map(|p| (p.time_s / 60.0, p.field_ratio)).collect())
        .collect();
    // Round bounds so the three labels are round numbers: 1.0 unless a
    // conductive cake lifts the field above its clean-plate value.
    let y_max = (series
        .iter()
        .flatten()
        .map(|(_, y)| *y)
        .fold(1.0f64, f64::max)
        .min(10.0)
        * 10.0)
        .ceil()
        / 10.0;
    // From just below the lower of the threshold and the data, so the decay fills the panel.
    let lowest = series
        .iter()
        .flatten()
        .map(|(_, y)| *y)
        .fold(app.scene.threshold, f64::min);
    let y_min = ((lowest - 0.05) * 10.0).floor().max(0.0) / 10.0;
    let threshold = [(0.0, app.scene.threshold), (duration_min, app.scene.threshold)];
    let mut datasets: Vec<Dataset> = curves
        .iter()
        .zip(&series)
        .map(|(curve, points)| {
            Dataset::default()
                .name(curve.model.name())
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::new().fg(model_colour(curve.model)))
                .data(points)
        })
        .collect();
    datasets.push(
        Dataset::default()
            .name(format!("rap at {}", app.scene.threshold))
            .marker(Marker::Dot)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::Red))
            .data(&threshold),
    );
    let x_labels = vec![
        Span::raw("0"),
        Span::raw(format!("{:.0}", duration_min / 2.0)),
        Span::raw(format!("{:.0} min", duration_min)),
    ];
    let y_labels = vec![
        Span::raw(format!("{y_min:.1}")),
        Span::raw(format!("{:.2}", 0.5 * (y_min + y_max))),
        Span::raw(format!("{y_max:.1}")),
    ];
    let chart = Chart::new(datasets)
        .x_axis(Axis::default().title("t").bounds([0.0, duration_min]).labels(x_labels))
        .y_axis(Axis::default().title("E*/E").bounds([y_min, y_max]).labels(y_labels));
    frame.render_widget(chart, chart_area);
    let mut lines = vec![Line::from("events (minutes from a clean plate):").dim()];
    lines.extend(events);
    frame.render_widget(Paragraph::new(lines), events_area);
}

fn render_status(frame: &mut Frame, app: &App, area: Rect) {
    let style = if app.field_error.is_some() {
        Style::new().fg(Color::Red)
    } else {
        Style::new()
    };
    frame.render_widget(Paragraph::new(Span::styled(format!(" {}", app.status), style)), area);
}

fn centered(area: Rect, width: u16, height: u16) -> Rect {
    let width = width.min(area.width);
    let height = height.min(area.height);
    Rect {
        x: area.x + (area.width - width) / 2,
        y: area.y + (area.height - height) / 2,
        width,
        height,
    }
}

/// The key reference shown by `?`.
pub const HELP: &[(&str, &str)] = &[
    ("↑ ↓ Tab", "move between scene fields"),
    ("Enter", "edit the field; Enter again accepts"),
    ("Esc", "cancel the edit or close a window"),
    ("↑ ↓ (editing)", "nudge the value one step"),
    ("+ -", "nudge the highlighted field"),
    ("c", "switch circuit"),
    ("m", "switch model (all, one at a time)"),
    ("p", "load a preset"),
    ("s", "save the scene as a TOML preset"),
    ("e", "export the decay chart (SVG) and predictions (CSV)"),
    ("d", "measure this d and E with the DEM (in the background)"),
    ("x", "cancel the DEM run (its packing is kept)"),
    ("?", "this help"),
    ("q  Ctrl-C", "quit"),
];

fn render_help(frame: &mut Frame, area: Rect) {
    // 72 columns: the longest entry and the units line fit whole at 80x24.
    let popup = centered(area, 72, HELP.len() as u16 + 4);
    frame.render_widget(Clear, popup);
    let mut lines: Vec<Line> = HELP
        .iter()
        .map(|(keys, what)| Line::from(vec![Span::raw(format!("{keys:<16}")).bold(), Span::raw(*what)]))
        .collect();
    lines.push(Line::from("Values take units: 20um, 4kV/cm, 1e-7S/m, 1.56e7/cm2/min, 1g/m2/s.").dim());
    frame.render_widget(
        Paragraph::new(lines).block(Block::bordered().title(" keys (Esc closes) ")),
        popup,
    );
}

fn render_presets(frame: &mut Frame, app: &App, index: usize, area: Rect) {
    let popup = centered(area, 50, app.presets.len() as u16 + 4);
    frame.render_widget(Clear, popup);
    let items: Vec<ListItem> = app
        .presets
        .iter()
        .map(|entry| {
            let source = match &entry.source {
                super::app::PresetSource::BuiltIn => "built in".to_string(),
                super::app::PresetSource::File(path) => path.display().to_string(),
            };
            ListItem::new(format!("{:<18} {source}", entry.name))
        })
        .collect();
    let list = List::new(items)
        .block(Block::bordered().title(" presets (Enter loads, Esc cancels) "))
        .highlight_symbol("› ")
        .highlight_style(Style::new().add_modifier(Modifier::REVERSED));
    let mut state = ListState::default().with_selected(Some(index));
    frame.render_stateful_widget(list, popup, &mut state);
}

fn render_prompt(frame: &mut Frame, area: Rect, title: &str, text: &str, hint: &str) {
    let popup = centered(area, 70, 5);
    frame.render_widget(Clear, popup);
    let lines = vec![Line::from(text.to_string()), Line::from(hint.to_string()).dim()];
    frame.render_widget(
        Paragraph::new(lines)
            .block(Block::bordered().title(title.to_string()))
            .wrap(Wrap { trim: true }),
        popup,
    );
}
