//! The layered deposit: each slice forms under the gas field of its own
//! moment and the slices add in series (physics.md section 2).
//!
//! State: a stack of slices, each with its thickness and the conductivity
//! law of the field it formed under. The resistance per area is the exact
//! sum `R = sum_s int dH / sigma_s(H)` over the slices' current depths, so a
//! slice grows more conductive as it is buried (Eq. 6.19). The gas field is
//! that of the constant-voltage circuit,
//! `E* = E H_total / (H_total - H_p + sigma_gas R)`.
//!
//! Time integration: the explicit midpoint rule (second order). The slice of
//! a step forms under the field predicted at the step's middle. Error
//! control by step doubling: each step is taken once whole and twice in
//! halves; the Richardson estimate of the local error of E*/E is
//! `|E*_halves - E*_whole| / (3 E)`, and the step is accepted when it is at
//! most `tolerance` (the two halves are kept). The next step scales by
//! `0.9 (tolerance / error)^(1/3)`, between 0.2 and 2 times, and never
//! exceeds `max_step_s`.
//!
//! Output between accepted steps is a cubic Hermite interpolation of H_p(t)
//! and R(t), whose time derivatives at each step are known exactly:
//! `dH_p/dt = r_v / rho(E*)` and `dR/dt = dH_p/dt (1/sigma_top + dR/dH_p)`,
//! where `dR/dH_p` is how burying the existing slices lowers their
//! resistance.

use super::{
    Circuit, Curve, DecayError, DecayOptions, DecayPoint, Events, Formation, Scene, StopReason, circuit_point,
    formation, operator_events, refine_crossing, sample_times,
};
use crate::model::{Coefficients, ConductivityModel, DepthLaw, ModelError, Validity};

#[derive(Debug, Clone, Copy)]
struct Slice {
    /// Height of the slice's top above the plate [m].
    top_height: f64,
    thickness: f64,
    law: DepthLaw,
}

#[derive(Debug, Clone, Default)]
struct Stack {
    slices: Vec<Slice>,
    height: f64,
}

impl Stack {
    fn push(&mut self, thickness: f64, law: DepthLaw) {
        self.height += thickness;
        self.slices.push(Slice {
            top_height: self.height,
            thickness,
            law,
        });
    }

    fn truncate(&mut self, len: usize) {
        self.slices.truncate(len);
        self.height = self.slices.last().map_or(0.0, |slice| slice.top_height);
    }

    /// Resistance per area [ohm m^2].
    fn resistance(&self) -> f64 {
        self.slices
            .iter()
            .map(|slice| {
                slice
                    .law
                    .resistance_per_area(self.height - slice.top_height, slice.thickness)
            })
            .sum()
    }

    /// How the resistance changes as the whole stack is buried deeper [ohm m]:
    /// d/dD of `ln((1 + B (D + t)) / (1 + B D)) / (A B)` is
    /// `-(B t / A) / ((1 + B (D + t)) (1 + B D))`.
    fn burial_rate(&self) -> f64 {
        self.slices
            .iter()
            .map(|slice| {
                let depth = self.height - slice.top_height;
                let DepthLaw {
                    surface_s_per_m: a,
                    slope_per_m: b,
                } = slice.law;
                -(b * slice.thickness / a) / ((1.0 + b * (depth + slice.thickness)) * (1.0 + b * depth))
            })
            .sum()
    }
}

/// An accepted step's state and exact time derivatives, for dense output.
#[derive(Debug, Clone, Copy)]
struct Node {
    time_s: f64,
    height: f64,
    height_rate: f64,
    resistance: f64,
    resistance_rate: f64,
}

fn hermite(t: f64, a: &Node, b: &Node, value: impl Fn(&Node) -> (f64, f64)) -> f64 {
    let span = b.time_s - a.time_s;
    if span <= 0.0 {
        return value(b).0;
    }
    let s = (t - a.time_s) / span;
    let (s2, s3) = (s * s, s * s * s);
    let (va, da) = value(a);
    let (vb, db) = value(b);
    (2.0 * s3 - 3.0 * s2 + 1.0) * va
        + (s3 - 2.0 * s2 + s) * span * da
        + (-2.0 * s3 + 3.0 * s2) * vb
        + (s3 - s2) * span * db
}

struct Integrator<'a> {
    scene: &'a Scene,
    coefficients: &'a Coefficients,
    model: ConductivityModel,
    clean: Formation,
    follow_field: bool,
    solid_rate: f64,
    stack: Stack,
}

impl Integrator<'_> {
    fn form(&self, field_v_per_m: f64) -> Result<Formation, ModelError> {
        if self.follow_field {
            formation(self.scene, self.coefficients, self.model, field_v_per_m)
        } else {
            Ok(self.clean)
        }
    }

    fn gas_field(&self) -> f64 {
        let scene = self.scene;
        scene.voltage_v() / (scene.gap_m - self.stack.height + scene.sigma_gas_s_per_m * self.stack.resistance())
    }

    /// One explicit-midpoint step of `dt` from gas field `field_start`; the
    /// new slice stays on the stack. Returns E* at the step's end.
    fn midpoint_step(&mut self, field_start: f64, dt: f64) -> Result<f64, ModelError> {
        let start = self.form(field_start)?;
        let len = self.stack.slices.len();
        self.stack
            .push(self.solid_rate / start.packing_fraction * 0.5 * dt, start.law);
        let field_mid = self.gas_field();
        self.stack.truncate(len);
        let middle = self.form(field_mid)?;
        self.stack
            .push(self.solid_rate / middle.packing_fraction * dt, middle.law);
        Ok(self.gas_field())
    }

    fn node(&self, time_s: f64, now: &Formation) -> Node {
        let height_rate = self.solid_rate / now.packing_fraction;
        Node {
            time_s,
            height: self.stack.height,
            height_rate,
            resistance: self.stack.resistance(),
            resistance_rate: height_rate * (1.0 / now.law.surface_s_per_m + self.stack.burial_rate()),
        }
    }
}

/// Follows the layered deposit; see the module documentation.
pub fn simulate(
    scene: &Scene,
    coefficients: &Coefficients,
    model: ConductivityModel,
    options: &DecayOptions,
) -> Result<Curve, DecayError> {
    let clean = formation(scene, coefficients, model, scene.field_v_per_m)?;
    let mut integrator = Integrator {
        scene,
        coefficients,
        model,
        clean,
        follow_field: options.follow_field,
        solid_rate: scene.solid_volume_rate(),
        stack: Stack::default(),
    };
    let field = scene.field_v_per_m;
    let duration = scene.duration_s;
    let tolerance = options.tolerance.max(1e-15);
    let mut nodes = vec![integrator.node(0.0, &clean)];
    let mut events = Events {
        extrapolated_from_s: (clean.validity == Validity::Extrapolated).then_some(0.0),
        ..Events::default()
    };
    let mut time = 0.0;
    let mut gas_field = field;
    let mut dt = options.max_step_s.min(duration).min(1.0);
    let mut steps = 0;
    let mut largest_error: f64 = 0.0;
    let minimum_step = 1e-9 * duration;

    while time < duration * (1.0 - 1e-15) {
        dt = dt.min(options.max_step_s).min(duration - time);
        let len = integrator.stack.slices.len();
        let trial = integrator.midpoint_step(gas_field, dt).and_then(|whole| {
            integrator.stack.truncate(len);
            let half = integrator.midpoint_step(gas_field, 0.5 * dt)?;
            let halves = integrator.midpoint_step(half, 0.5 * dt)?;
            Ok((whole, halves))
        });
        let (whole, halves) = match trial {
            Ok(pair) => pair,
            Err(error) => {
                integrator.stack.truncate(len);
                events.failure = Some(StopReason::ModelNonPhysical(error));
                events.failed_s = Some(time);
                break;
            }
        };
        let error = (halves - whole).abs() / (3.0 * field);
        if error > tolerance && dt > minimum_step {
            integrator.stack.truncate(len);
            dt *= (0.9 * (tolerance / error).cbrt()).clamp(0.2, 1.0);
            continue;
        }
        time += dt;
        gas_field = halves;
        steps += 1;
        largest_error = largest_error.max(error);
        dt *= if error > 0.0 {
            (0.9 * (tolerance / error).cbrt()).clamp(0.2, 2.0)
        } else {
            2.0
        };
        let now = match integrator.form(gas_field) {
            Ok(now) => now,
            Err(error) => {
                // The next slice cannot form: the method fails here.
                let last = nodes[nodes.len() - 1];
                nodes.push(Node {
                    time_s: time,
                    height: integrator.stack.height,
                    height_rate: last.height_rate,
                    resistance: integrator.stack.resistance(),
                    resistance_rate: last.resistance_rate,
                });
                events.failure = Some(StopReason::ModelNonPhysical(error));
                events.failed_s = Some(time);
                break;
            }
        };
        if events.extrapolated_from_s.is_none() && now.validity == Validity::Extrapolated {
            events.extrapolated_from_s = Some(time);
        }
        nodes.push(integrator.node(time, &now));
        if integrator.stack.height >= scene.gap_m {
            let (a, b) = (nodes[nodes.len() - 2], nodes[nodes.len() - 1]);
            let reached = refine_crossing(a.time_s, b.time_s, |t| {
                hermite(t, &a, &b, |n| (n.height, n.height_rate)) >= scene.gap_m
            });
            events.failure = Some(StopReason::DepositReachedGap);
            events.failed_s = Some(reached);
            break;
        }
    }

    let end = events.failed_s.unwrap_or(duration);
    let point_at = |t: f64| dense_point(scene, &nodes, clean.law.surface_s_per_m, t);
    let mut points: Vec<DecayPoint> = sample_times(end, options.output_step_s)
        .filter(|&t| t < end || events.failure.is_none())
        .map(point_at)
        .collect();
    if let Some(failed) = events.failed_s {
        let last = point_at(failed);
        if last.gas_field_v_per_m.is_finite() && last.gas_field_v_per_m > 0.0 {
            points.push(last);
        }
    }
    let mut point_at = point_at;
    operator_events(scene, &points, &mut point_at, &mut events);
    Ok(Curve {
        model,
        circuit: Circuit::Layered,
        points,
        events,
        steps,
        error_estimate: largest_error,
    })
}

fn dense_point(scene: &Scene, nodes: &[Node], surface_s_per_m: f64, time_s: f64) -> DecayPoint {
    // Nodes are few (one per accepted step): a binary search finds the span.
    let after = nodes
        .partition_point(|node| node.time_s < time_s)
        .clamp(1, nodes.len() - 1);
    let (a, b) = if nodes.len() == 1 {
        (nodes[0], nodes[0])
    } else {
        (nodes[after - 1], nodes[after])
    };
    let height = hermite(time_s, &a, &b, |n| (n.height, n.height_rate)).max(0.0);
    let resistance = hermite(time_s, &a, &b, |n| (n.resistance, n.resistance_rate)).max(0.0);
    circuit_point(scene, Circuit::Layered, time_s, height, resistance, surface_s_per_m)
}
