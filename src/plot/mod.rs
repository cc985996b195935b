//! SVG plots with plotters. Each function returns the SVG as a string; the
//! shells decide where it goes. No fonts are needed: the SVG backend writes
//! `<text>` elements that the viewer renders.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::deposit::{Circuit, Curve, Scene, StopReason};
use crate::model::ConductivityModel;
use crate::units::{FIELD_DISPLAY, LENGTH_DISPLAY, Pretty, Sci};

/// Why a plot could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// Nothing to draw.
    #[error("there is no curve to plot")]
    Empty,
    /// The drawing backend failed.
    #[error("cannot draw the plot: {0}")]
    Backend(String),
}

fn backend<E: std::fmt::Debug>(error: E) -> PlotError {
    PlotError::Backend(format!("{error:?}"))
}

/// Size of the field-decay figure in pixels.
pub const DECAY_SIZE: (u32, u32) = (1100, 860);

fn model_colour(model: ConductivityModel) -> RGBColor {
    match model {
        ConductivityModel::Previous => RGBColor(31, 119, 180),
        ConductivityModel::Empirical => RGBColor(230, 120, 0),
        ConductivityModel::Modified => RGBColor(44, 160, 44),
    }
}

fn circuit_dash(circuit: Circuit) -> Option<(u32, u32)> {
    match circuit {
        Circuit::ConstantVoltage => None,
        Circuit::ConstantCurrent => Some((10, 6)),
        Circuit::Layered => Some((3, 4)),
    }
}

fn series_label(curve: &Curve) -> String {
    format!("{} / {}", curve.model, curve.circuit)
}

/// A one-line description of a scene for a plot title.
pub fn scene_title(scene: &Scene) -> String {
    format!(
        "{}: d = {}, E = {}, gap {}, σ_m = {} S/m, σ_gas = {} S/m, rate {}",
        scene.name,
        Pretty(scene.diameter_m, LENGTH_DISPLAY),
        Pretty(scene.field_v_per_m, FIELD_DISPLAY),
        Pretty(scene.gap_m, LENGTH_DISPLAY),
        Sci(scene.sigma_particle_s_per_m),
        Sci(scene.sigma_gas_s_per_m),
        scene.rate
    )
}

/// Draws a line in the given colour, solid or dashed.
fn draw_line<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate<From = (f64, f64)>>(
    chart: &mut ChartContext<'a, DB, CT>,
    points: Vec<(f64, f64)>,
    colour: RGBColor,
    width: u32,
    dash: Option<(u32, u32)>,
    label: Option<String>,
) -> Result<(), PlotError> {
    let style = colour.stroke_width(width);
    let annotation = match dash {
        None => chart.draw_series(LineSeries::new(points, style)).map_err(backend)?,
        Some((size, spacing)) => chart
            .draw_series(DashedLineSeries::new(points, size, spacing, style))
            .map_err(backend)?,
    };
    if let Some(label) = label {
        annotation.label(label).legend(move |(x, y)| {
            // The legend sample shows the same dash pattern as the line.
            let (on, off) = dash.map_or((24, 0), |(on, off)| (on as i32, off as i32));
            let segment = |k: i32| {
                let start = (k * (on + off)).min(24);
                PathElement::new(vec![(start, 0), ((start + on).min(24), 0)], style)
            };
            EmptyElement::at((x, y)) + segment(0) + segment(1) + segment(2) + segment(3)
        });
    }
    Ok(())
}

/// The field-decay figure: E*/E against time with the threshold and events
/// (upper panel), and deposit depth and layer field (lower panel).
pub fn decay_svg(scene: &Scene, curves: &[Curve]) -> Result<String, PlotError> {
    if curves.is_empty() || curves.iter().all(|c| c.points.is_empty()) {
        return Err(PlotError::Empty);
    }
    let end_min = scene.duration_s / 60.0;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, DECAY_SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(backend)?;
        let root = root
            .titled(&scene_title(scene), ("sans-serif", 17).into_font().color(&BLACK))
            .map_err(backend)?;
        let (upper, lower) = root.split_vertically(500);

        // Upper panel: E*/E.
        let mut chart = ChartBuilder::on(&upper)
            .margin(12)
            .margin_right(30)
            .caption("Gas field as the deposit grows", ("sans-serif", 15))
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..end_min, 0f64..1.05f64)
            .map_err(backend)?;
        chart
            .configure_mesh()
            .x_desc("time [min]")
            .y_desc("E*/E [-]")
            .light_line_style(RGBColor(128, 128, 128).mix(0.15))
            .draw()
            .map_err(backend)?;
        // Failed regions first, so the lines stay on top.
        for curve in curves {
            if let Some(failed) = curve.events.failed_s {
                let colour = model_colour(curve.model);
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(failed / 60.0, 0.0), (end_min, 1.05)],
                        colour.mix(0.07).filled(),
                    )))
                    .map_err(backend)?;
            }
        }
        let threshold = scene.threshold;
        draw_line(
            &mut chart,
            vec![(0.0, threshold), (end_min, threshold)],
            RGBColor(120, 120, 120),
            1,
            Some((6, 4)),
            Some(format!("rap threshold E*/E = {threshold}")),
        )?;
        for curve in curves {
            let points = curve.points.iter().map(|p| (p.time_s / 60.0, p.field_ratio)).collect();
            draw_line(
                &mut chart,
                points,
                model_colour(curve.model),
                2,
                circuit_dash(curve.circuit),
                Some(series_label(curve)),
            )?;
        }
        // Event markers: rap by (circle on the threshold), back corona
        // (triangle), method failed (cross, labelled).
        let ratio_at = |curve: &Curve, time_s: f64| {
            curve
                .points
                .iter()
                .min_by(|a, b| (a.time_s - time_s).abs().total_cmp(&(b.time_s - time_s).abs()))
                .map_or(0.0, |p| p.field_ratio)
        };
        for curve in curves {
            let colour = model_colour(curve.model);
            if let Some(t) = curve.events.rap_by_s {
                chart
                    .draw_series(std::iter::once(Circle::new((t / 60.0, threshold), 5, colour.filled())))
                    .map_err(backend)?;
            }
            if let Some(t) = curve.events.back_corona_s {
                chart
                    .draw_series(std::iter::once(TriangleMarker::new(
                        (t / 60.0, ratio_at(curve, t)),
                        7,
                        colour.filled(),
                    )))
                    .map_err(backend)?;
            }
            if let Some(t) = curve.events.failed_s {
                chart
                    .draw_series(std::iter::once(Cross::new(
                        (t / 60.0, ratio_at(curve, t)),
                        7,
                        colour.stroke_width(3),
                    )))
                    .map_err(backend)?;
            }
        }
        // The failures in words, one line each, at the top right.
        let failures = curves.iter().filter_map(|curve| {
            let t = curve.events.failed_s?;
            let reason = match curve.events.failure {
                Some(StopReason::SupplyCannotDriveCurrent) => "E* = 0, supply cannot drive the current",
                Some(StopReason::DepositReachedGap) => "deposit filled the gap",
                _ => "reduced model non-physical",
            };
            Some((
                curve,
                format!(
                    "{} / {} failed at {:.1} min: {reason}",
                    curve.model,
                    curve.circuit,
                    t / 60.0
                ),
            ))
        });
        for (line, (curve, text)) in failures.enumerate() {
            chart
                .draw_series(std::iter::once(Text::new(
                    text,
                    (end_min * 0.985, 1.03 - 0.045 * line as f64),
                    ("sans-serif", 12)
                        .into_font()
                        .color(&model_colour(curve.model))
                        .pos(Pos::new(HPos::Right, VPos::Top)),
                )))
                .map_err(backend)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(backend)?;
        // Marker key, in words, so the plot reads without a legend for shapes.
        upper
            .draw(&Text::new(
                "● rap by   ▲ back corona   ✕ method failed (shaded after)",
                (72, 488),
                ("sans-serif", 12).into_font().color(&BLACK),
            ))
            .map_err(backend)?;

        // Lower panel: deposit depth and layer field.
        let depth_max_mm = curves
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.deposit_depth_m * 1e3))
            .fold(0.0f64, f64::max)
            .max(1e-6)
            * 1.08;
        let layer_max = curves
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.layer_field_v_per_m / 1e5))
            .filter(|v| v.is_finite())
            .fold(scene.breakdown_field_v_per_m / 1e5, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(&lower)
            .margin(12)
            .caption(
                "Deposit depth (solid) and field inside the layer (dashed)",
                ("sans-serif", 15),
            )
            .x_label_area_size(40)
            .y_label_area_size(60)
            .right_y_label_area_size(60)
            .build_cartesian_2d(0f64..end_min, 0f64..depth_max_mm)
            .map_err(backend)?
            .set_secondary_coord(0f64..end_min, 0f64..layer_max);
        chart
            .configure_mesh()
            .x_desc("time [min]")
            .y_desc("deposit depth [mm]")
            .light_line_style(RGBColor(128, 128, 128).mix(0.15))
            .draw()
            .map_err(backend)?;
        chart
            .configure_secondary_axes()
            .y_desc("layer field [kV/cm]")
            .draw()
            .map_err(backend)?;
        let breakdown = scene.breakdown_field_v_per_m / 1e5;
        chart
            .draw_secondary_series(DashedLineSeries::new(
                vec![(0.0, breakdown), (end_min, breakdown)],
                6,
                4,
                RGBColor(200, 30, 30).stroke_width(1),
            ))
            .map_err(backend)?
            .label(format!("breakdown strength {breakdown} kV/cm (right axis)"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], RGBColor(200, 30, 30)));
        let mut seen_depth = std::collections::BTreeSet::new();
        for curve in curves {
            let colour = model_colour(curve.model);
            let depth_key = (curve.model, curve.circuit == Circuit::Layered);
            let label = seen_depth.insert(depth_key).then(|| {
                format!(
                    "{} depth{}",
                    curve.model,
                    if curve.circuit == Circuit::Layered {
                        " (layered)"
                    } else {
                        ""
                    }
                )
            });
            let depth = curve
                .points
                .iter()
                .map(|p| (p.time_s / 60.0, p.deposit_depth_m * 1e3))
                .collect();
            draw_line(&mut chart, depth, colour, 2, None, label)?;
            let layer: Vec<(f64, f64)> = curve
                .points
                .iter()
                .map(|p| (p.time_s / 60.0, p.layer_field_v_per_m / 1e5))
                .filter(|(_, v)| v.is_finite())
                .collect();
            chart
                .draw_secondary_series(DashedLineSeries::new(layer, 4, 4, colour.mix(0.8).stroke_width(1)))
                .map_err(backend)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(backend)?;
        root.present().map_err(backend)?;
    }
    Ok(svg)
}

/// One panel: x-axis label, points (x, height in um), caption.
type Panel<'a> = (&'a str, Vec<(f64, f64)>, &'a str);

/// The conductivity figure (after Figure 5.4b): the potential of each
/// conducting particle against its height, and the depth profiles of packing
/// fraction, coordination and contact diameter, heights in micrometres.
pub fn conductivity_svg(
    title: &str,
    potentials: &[(f64, f64)],
    profiles: &crate::analysis::DepthProfiles,
) -> Result<String, PlotError> {
    if potentials.is_empty() {
        return Err(PlotError::Empty);
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1200, 760)).into_drawing_area();
        root.fill(&WHITE).map_err(backend)?;
        let root = root.titled(title, ("sans-serif", 17)).map_err(backend)?;
        let panels = root.split_evenly((2, 2));
        let top_um = profiles.height_m.last().copied().unwrap_or(0.0) * 1e6 * 1.05;
        let v_max = potentials.iter().map(|p| p.1).fold(0.0f64, f64::max).max(1e-12);
        let finite = |v: &[f64]| v.iter().copied().filter(|x| x.is_finite()).fold(0.0f64, f64::max);
        let series: [Panel; 4] = [
            (
                "potential [V]",
                potentials.iter().map(|(h, v)| (*v, h * 1e6)).collect(),
                "potential against height",
            ),
            (
                "packing fraction [-]",
                profiles
                    .height_m
                    .iter()
                    .zip(&profiles.packing_fraction)
                    .map(|(h, v)| (*v, h * 1e6))
                    .collect(),
                "packing fraction",
            ),
            (
                "coordination number [-]",
                profiles
                    .height_m
                    .iter()
                    .zip(&profiles.coordination_number)
                    .filter(|(_, v)| v.is_finite())
                    .map(|(h, v)| (*v, h * 1e6))
                    .collect(),
                "coordination",
            ),
            (
                "contact diameter [nm]",
                profiles
                    .height_m
                    .iter()
                    .zip(&profiles.contact_diameter_m)
                    .filter(|(_, v)| v.is_finite())
                    .map(|(h, v)| (v * 1e9, h * 1e6))
                    .collect(),
                "contact diameter (uncorrected)",
            ),
        ];
        let limits = [
            v_max * 1.05,
            finite(&profiles.packing_fraction).max(0.1) * 1.1,
            finite(&profiles.coordination_number).max(1.0) * 1.1,
            finite(&profiles.contact_diameter_m).max(1e-12) * 1e9 * 1.1,
        ];
        for (k, (panel, (x_label, points, caption))) in panels.iter().zip(series).enumerate() {
            let mut chart = ChartBuilder::on(panel)
                .margin(12)
                .caption(caption, ("sans-serif", 14))
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(0f64..limits[k], 0f64..top_um.max(1e-6))
                .map_err(backend)?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc("height above the plate [µm]")
                .draw()
                .map_err(backend)?;
            if k == 0 {
                chart
                    .draw_series(
                        points
                            .iter()
                            .map(|p| Circle::new(*p, 1, RGBColor(31, 119, 180).filled())),
                    )
                    .map_err(backend)?;
            } else {
                chart
                    .draw_series(LineSeries::new(points, RGBColor(31, 119, 180).stroke_width(2)))
                    .map_err(backend)?;
            }
        }
        root.present().map_err(backend)?;
    }
    Ok(svg)
}

/// A parity plot (the thesis's Figures 6.5, 6.7, 6.10, 6.14, 6.16, 6.19):
/// predicted against measured for the refitted and the thesis coefficients,
/// with the identity and +-10 % lines. `points` are (measured, refit,
/// thesis); `log` draws both axes in decades (values must be positive).
pub fn parity_svg(title: &str, quantity: &str, points: &[(f64, f64, f64)], log: bool) -> Result<String, PlotError> {
    let finite: Vec<(f64, f64, f64)> = points
        .iter()
        .copied()
        .filter(|p| p.0.is_finite() && (!log || p.0 > 0.0))
        .collect();
    if finite.is_empty() {
        return Err(PlotError::Empty);
    }
    let map = |v: f64| if log { v.log10() } else { v };
    let usable = |v: f64| v.is_finite() && (!log || v > 0.0);
    let values: Vec<f64> = finite
        .iter()
        .flat_map(|p| [p.0, p.1, p.2])
        .filter(|v| usable(*v))
        .map(map)
        .collect();
    let (low, high) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)));
    let pad = if log { 0.1 } else { 0.05 * (high - low).max(1e-12) };
    let (low, high) = (low - pad, high + pad);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 700)).into_drawing_area();
        root.fill(&WHITE).map_err(backend)?;
        let label = |v: &f64| {
            if log {
                format!("{:.2e}", 10f64.powf(*v))
            } else {
                format!("{v:.3}")
            }
        };
        let mut chart = ChartBuilder::on(&root)
            .margin(16)
            .caption(title, ("sans-serif", 16))
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(low..high, low..high)
            .map_err(backend)?;
        chart
            .configure_mesh()
            .x_desc(format!("measured {quantity}"))
            .y_desc(format!("predicted {quantity}"))
            .x_label_formatter(&label)
            .y_label_formatter(&label)
            .draw()
            .map_err(backend)?;
        let grey = RGBColor(120, 120, 120);
        let line = |factor: f64| -> Vec<(f64, f64)> {
            (0..=50)
                .map(|k| {
                    let x = low + (high - low) * k as f64 / 50.0;
                    let y = if log { x + factor.log10() } else { x * factor };
                    (x, y)
                })
                .collect()
        };
        chart
            .draw_series(LineSeries::new(line(1.0), grey.stroke_width(1)))
            .map_err(backend)?
            .label("predicted = measured")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey));
        for factor in [0.9, 1.1] {
            chart
                .draw_series(DashedLineSeries::new(line(factor), 6, 4, grey.stroke_width(1)))
                .map_err(backend)?;
        }
        let blue = RGBColor(31, 119, 180);
        let orange = RGBColor(230, 120, 0);
        chart
            .draw_series(
                finite
                    .iter()
                    .filter(|p| usable(p.2))
                    .map(|p| Cross::new((map(p.0), map(p.2)), 4, orange.stroke_width(1))),
            )
            .map_err(backend)?
            .label("thesis coefficients")
            .legend(move |(x, y)| Cross::new((x + 10, y), 4, orange));
        chart
            .draw_series(
                finite
                    .iter()
                    .filter(|p| usable(p.1))
                    .map(|p| Circle::new((map(p.0), map(p.1)), 4, blue.filled())),
            )
            .map_err(backend)?
            .label("refitted coefficients")
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, blue.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.9))
            .border_style(grey)
            .draw()
            .map_err(backend)?;
        root.present().map_err(backend)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::deposit::{DecayOptions, simulate_all};
    use crate::model::Coefficients;

    #[test]
    fn decay_svg_is_well_formed_and_has_every_series_and_label() {
        let scene = Scene::default();
        let curves = simulate_all(
            &scene,
            &Coefficients::thesis(),
            &ConductivityModel::ALL,
            &Circuit::ALL,
            &DecayOptions {
                output_step_s: 10.0,
                ..DecayOptions::default()
            },
        )
        .unwrap();
        let svg = decay_svg(&scene, &curves).unwrap();
        let document = roxmltree::Document::parse(&svg).expect("well-formed SVG");
        let texts: Vec<String> = document
            .descendants()
            .filter(|n| n.has_tag_name("text"))
            .map(|n| n.text().unwrap_or("").trim().to_string())
            .collect();
        let has = |needle: &str| texts.iter().any(|t| t.contains(needle));
        for curve in &curves {
            assert!(has(&series_label(curve)), "legend entry {}", series_label(curve));
        }
        for label in [
            "time [min]",
            "E*/E [-]",
            "deposit depth [mm]",
            "layer field [kV/cm]",
            "rap threshold",
            "breakdown strength",
            "table-6.3",
        ] {
            assert!(has(label), "missing label {label}");
        }
        // Constant current fails in Table 6.3: its failure is written out.
        assert!(has("constant-current failed at"));
        // One polyline per series in each panel, at least.
        let polylines = document.descendants().filter(|n| n.has_tag_name("polyline")).count();
        assert!(polylines >= 2 * curves.len(), "{polylines} polylines");
    }

    #[test]
    fn nothing_to_plot_is_an_error() {
        assert_eq!(decay_svg(&Scene::default(), &[]), Err(PlotError::Empty));
    }

    #[test]
    fn a_parity_plot_has_both_series_the_identity_and_the_ten_percent_lines() {
        let points = [(0.2, 0.21, 0.3), (0.4, 0.39, 0.35), (0.6, 0.6, 0.55)];
        for log in [false, true] {
            let svg = parity_svg("Eq. 6.8", "packing fraction", &points, log).expect("draws");
            let doc = roxmltree::Document::parse(&svg).expect("well-formed SVG");
            let texts: Vec<String> = doc
                .descendants()
                .filter(|n| n.has_tag_name("text"))
                .filter_map(|n| n.text().map(|t| t.trim().to_string()))
                .collect();
            for label in [
                "Eq. 6.8",
                "measured packing fraction",
                "predicted packing fraction",
                "thesis coefficients",
                "refitted coefficients",
                "predicted = measured",
            ] {
                assert!(texts.iter().any(|t| t == label), "{label} missing: {texts:?}");
            }
            let circles = doc.descendants().filter(|n| n.has_tag_name("circle")).count();
            assert!(circles >= 3, "one dot per refitted point");
        }
        assert_eq!(parity_svg("t", "q", &[], false), Err(PlotError::Empty));
    }
}
