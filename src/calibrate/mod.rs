//! Recalibration of the Chapter 6 coefficients against stored DEM runs,
//! with argmin's Gauss-Newton and line search. Pure: observations in,
//! fitted coefficients and their error metrics out.
//!
//! One fit per relation, each in the space its errors live in:
//! - Eq. 6.8, (rho0, i, j, k, l) to the packing fraction over (d, E), relative errors;
//! - Eq. 6.9, (z0, m, n) to the coordination over the measured rho, relative errors;
//! - Eq. 6.14, (u, w) to the surface contact diameter over (d, E), log errors.
//!   6.14 has one redundant parameter: `u d^(1/3) (v E^2 d^2 + w d)^(1/3)`
//!   depends on u, v, w only through `u^3 v` and `u^3 w`, so v is held at the
//!   base set's value (the thesis's 0.305) and u, w are fitted;
//! - Eq. 6.19, x to the contact diameter over depth, `d_c / d_c0` against H*;
//! - Eqs. 6.21/6.23, C0 (and for the empirical model i, j, k, l) to
//!   sigma_eff / sigma_m at H = 10 d, log errors, with the refitted 6.8, 6.9,
//!   6.14 and 6.19 inside.
//!
//! Parameters that must keep a sign are fitted through exponentials (k =
//! -exp(kappa), l = exp(lambda), positive scales = exp): this removes the
//! degenerate valley (k to -infinity, l to 0) where Gauss-Newton otherwise
//! slides. Every fit has an iteration cap, non-finite residuals are replaced
//! by a large penalty (Gauss-Newton loops on NaN), several starts are tried
//! and the termination reason of the best is reported; a fit with no
//! converged start is reported as such.

use argmin::core::{Executor, Jacobian, Operator, State, TerminationReason};
use argmin::solver::gaussnewton::GaussNewtonLS;
use argmin::solver::linesearch::MoreThuenteLineSearch;
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use serde::Serialize;

use crate::model::{self, Coefficients, ConductivityModel};
use crate::store::Measurements;

/// One run's measurements as the fits see them.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Run id.
    pub id: String,
    /// Particle diameter [m].
    pub diameter_m: f64,
    /// Field [V/m].
    pub field_v_per_m: f64,
    /// Core packing fraction.
    pub packing_fraction: f64,
    /// Core coordination number.
    pub coordination_number: f64,
    /// Contact diameter at the surface [m].
    pub contact_diameter_surface_m: f64,
    /// (H*, d_c / d_c0) of the depth bins the surface value was fitted on.
    pub contact_depth: Vec<(f64, f64)>,
    /// sigma_eff / sigma_m at H = 10 d.
    pub sigma_10d_relative: Option<f64>,
}

impl Observation {
    /// From a stored run's measurements.
    pub fn from_measurements(id: &str, diameter_m: f64, field_v_per_m: f64, m: &Measurements) -> Observation {
        let dc0 = m.contact_diameter_surface_m;
        Observation {
            id: id.to_string(),
            diameter_m,
            field_v_per_m,
            packing_fraction: m.packing_fraction,
            coordination_number: m.coordination_number,
            contact_diameter_surface_m: dc0,
            contact_depth: crate::store::measure::surface_fit_bins(m)
                .map(|(depth, dc)| (depth / m.diameter_m, dc / dc0))
                .collect(),
            sigma_10d_relative: m.sigma_eff_10d_relative,
        }
    }
}

/// The relations that are fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Relation {
    /// Eq. 6.8.
    PackingFraction,
    /// Eq. 6.9.
    Coordination,
    /// Eq. 6.14.
    ContactDiameter,
    /// Eq. 6.19.
    Depth,
    /// Eq. 6.21, previous model.
    Previous,
    /// Eq. 6.21, empirical model.
    Empirical,
    /// Eq. 6.23, modified model.
    Modified,
}

impl Relation {
    /// All, in fitting order.
    pub const ALL: [Relation; 7] = [
        Relation::PackingFraction,
        Relation::Coordination,
        Relation::ContactDiameter,
        Relation::Depth,
        Relation::Previous,
        Relation::Empirical,
        Relation::Modified,
    ];

    /// Kebab-case name.
    pub fn name(self) -> &'static str {
        match self {
            Relation::PackingFraction => "packing-fraction",
            Relation::Coordination => "coordination",
            Relation::ContactDiameter => "contact-diameter",
            Relation::Depth => "depth",
            Relation::Previous => "previous",
            Relation::Empirical => "empirical",
            Relation::Modified => "modified",
        }
    }

    /// The thesis's equation.
    pub fn equation(self) -> &'static str {
        match self {
            Relation::PackingFraction => "Eq. 6.8",
            Relation::Coordination => "Eq. 6.9",
            Relation::ContactDiameter => "Eq. 6.14",
            Relation::Depth => "Eq. 6.19",
            Relation::Previous | Relation::Empirical => "Eq. 6.21",
            Relation::Modified => "Eq. 6.23",
        }
    }

    /// The thesis's own coefficient of determination, where it gives one.
    pub fn thesis_reported_r2(self) -> Option<f64> {
        match self {
            Relation::Coordination => Some(0.9027),
            Relation::ContactDiameter => Some(0.9998),
            Relation::Depth => Some(0.9853),
            Relation::Empirical => Some(0.9967),
            Relation::Modified => Some(0.9882),
            _ => None,
        }
    }

    /// What is measured, for labels.
    pub fn quantity(self) -> &'static str {
        match self {
            Relation::PackingFraction => "packing fraction",
            Relation::Coordination => "coordination number",
            Relation::ContactDiameter => "surface contact diameter [m]",
            Relation::Depth => "d_c / d_c0 at depth",
            Relation::Previous | Relation::Empirical | Relation::Modified => "sigma_eff / sigma_m at H = 10 d",
        }
    }
}

/// Where residuals are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Space {
    /// `predicted / measured - 1`.
    Relative,
    /// `ln predicted - ln measured`.
    Log,
    /// `predicted - measured` (for ratios near one).
    Absolute,
}

impl Space {
    fn residual(self, predicted: f64, measured: f64) -> f64 {
        let r = match self {
            Space::Relative => predicted / measured - 1.0,
            Space::Log => predicted.ln() - measured.ln(),
            Space::Absolute => predicted - measured,
        };
        // Gauss-Newton loops forever on NaN: a non-physical prediction is a large residual instead.
        if r.is_finite() { r } else { PENALTY }
    }
}

const PENALTY: f64 = 1e3;

/// How a parameter is mapped to the unconstrained one that is fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transform {
    /// Fitted as is.
    Identity,
    /// Positive: fitted as its logarithm.
    Exp,
    /// Negative: fitted as the logarithm of minus it.
    NegExp,
}

impl Transform {
    fn to_internal(self, value: f64) -> f64 {
        match self {
            Transform::Identity => value,
            Transform::Exp => value.ln(),
            Transform::NegExp => (-value).ln(),
        }
    }
    fn to_external(self, value: f64) -> f64 {
        match self {
            Transform::Identity => value,
            Transform::Exp => value.exp(),
            Transform::NegExp => -value.exp(),
        }
    }
    /// d external / d internal.
    fn slope(self, external: f64) -> f64 {
        match self {
            Transform::Identity => 1.0,
            Transform::Exp | Transform::NegExp => external,
        }
    }
}

/// One data point: inputs and the measured value.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Run id (with the depth for Eq. 6.19's points).
    pub id: String,
    /// The run it comes from: cross-validation leaves out a run at a time.
    pub run: String,
    /// Inputs: (d, E, H*) or (rho, 0, 0) for Eq. 6.9.
    pub x: [f64; 3],
    /// Measured value.
    pub y: f64,
}

type Predictor = dyn Fn(&[f64], &[f64; 3]) -> f64 + Sync;
type Reference<'a> = dyn Fn(&[f64; 3]) -> f64 + 'a;

/// A fit's definition.
struct Spec<'a> {
    relation: Relation,
    names: Vec<&'static str>,
    transforms: Vec<Transform>,
    space: Space,
    /// External parameters and inputs to the prediction (NaN if non-physical).
    predict: Box<Predictor>,
    /// The prediction with the reference (thesis) coefficients.
    reference: Box<Reference<'a>>,
    /// Starting values (external).
    start: Vec<f64>,
    /// The thesis's values of the same parameters, for the report.
    thesis_values: Vec<f64>,
}

/// The least-squares problem argmin sees (internal parameters).
struct Problem<'a> {
    samples: &'a [Sample],
    predict: &'a Predictor,
    transforms: &'a [Transform],
    space: Space,
}

impl Problem<'_> {
    fn external(&self, internal: &DVector<f64>) -> Vec<f64> {
        internal
            .iter()
            .zip(self.transforms)
            .map(|(&v, t)| t.to_external(v))
            .collect()
    }
    fn residuals(&self, internal: &DVector<f64>) -> DVector<f64> {
        let p = self.external(internal);
        DVector::from_iterator(
            self.samples.len(),
            self.samples
                .iter()
                .map(|s| self.space.residual((self.predict)(&p, &s.x), s.y)),
        )
    }
}

impl Operator for Problem<'_> {
    type Param = DVector<f64>;
    type Output = DVector<f64>;
    fn apply(&self, param: &Self::Param) -> Result<Self::Output, argmin::core::Error> {
        Ok(self.residuals(param))
    }
}

impl Jacobian for Problem<'_> {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;
    fn jacobian(&self, param: &Self::Param) -> Result<Self::Jacobian, argmin::core::Error> {
        Ok(jacobian(self, param))
    }
}

/// Central differences in the internal parameters.
fn jacobian(problem: &Problem<'_>, param: &DVector<f64>) -> DMatrix<f64> {
    let mut j = DMatrix::zeros(problem.samples.len(), param.len());
    for k in 0..param.len() {
        let h = 1e-6 * param[k].abs().max(1.0);
        let mut up = param.clone();
        up[k] += h;
        let mut down = param.clone();
        down[k] -= h;
        let column = (problem.residuals(&up) - problem.residuals(&down)) / (2.0 * h);
        j.set_column(k, &column);
    }
    j
}

/// A fitted parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Parameter {
    /// Its name in the coefficient file.
    pub name: &'static str,
    /// Fitted value.
    pub value: f64,
    /// Standard error from the Jacobian at the optimum (NaN when the fit
    /// does not determine it).
    pub standard_error: f64,
    /// The reference (thesis) value.
    pub thesis: f64,
}

/// Error metrics of one coefficient set on the data.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    /// Coefficient of determination of the measured values.
    pub r2: f64,
    /// Coefficient of determination of their logarithms (log-space fits).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub r2_log: Option<f64>,
    /// Root-mean-square error, in the measured quantity's unit.
    pub rmse: f64,
    /// Root-mean-square residual in the fit's space.
    pub rms_fit_space: f64,
    /// Largest |predicted / measured - 1|.
    pub max_relative_error: f64,
}

/// What a fit gives.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitReport {
    /// The relation.
    pub relation: Relation,
    /// Its equation.
    pub equation: &'static str,
    /// Residual space.
    pub space: Space,
    /// Data points.
    pub points: usize,
    /// Whether a start converged (argmin's SolverConverged, finite cost).
    pub converged: bool,
    /// The best start's termination reason (or why none converged).
    pub termination: String,
    /// Starts tried and converged.
    pub starts: usize,
    /// Starts that converged.
    pub starts_converged: usize,
    /// Gauss-Newton iterations of the best start.
    pub iterations: u64,
    /// The fitted parameters.
    pub parameters: Vec<Parameter>,
    /// Metrics of the refitted coefficients.
    pub metrics: Metrics,
    /// Leave-one-run-out: the rms residual (fit space) of each point predicted by a fit without its run.
    pub cv_rms_fit_space: f64,
    /// Leave-one-run-out: the largest relative error of a left-out point.
    pub cv_max_relative_error: f64,
    /// Metrics of the thesis coefficients on the same data.
    pub thesis: Metrics,
    /// The thesis's own R^2 for this relation on its data.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub thesis_reported_r2: Option<f64>,
    /// Measured against predicted, per point: (id, measured, refit, thesis).
    #[serde(skip)]
    pub parity: Vec<(String, f64, f64, f64)>,
}

/// Why calibration cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CalibrationError {
    /// Too few points for the parameters.
    #[error(
        "{relation} ({equation}) has {points} data points but {parameters} parameters; it needs more points than parameters"
    )]
    TooFewPoints {
        /// The relation's name.
        relation: &'static str,
        /// Its equation.
        equation: &'static str,
        /// Points available.
        points: usize,
        /// Parameters to fit.
        parameters: usize,
    },
    /// A measured value that cannot be fitted.
    #[error("{relation}: run '{id}' has {quantity} {value}, which cannot be fitted in {space:?} space")]
    BadValue {
        /// The relation's name.
        relation: &'static str,
        /// The run.
        id: String,
        /// What.
        quantity: &'static str,
        /// The value.
        value: f64,
        /// The fit's space.
        space: Space,
    },
}

/// Options of the fits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Starts: the reference values and `starts - 1` perturbations of them.
    pub starts: usize,
    /// Largest relative perturbation of a start.
    pub perturbation: f64,
    /// Gauss-Newton iteration cap per start.
    pub max_iters: u64,
    /// Seed of the perturbations.
    pub seed: u64,
    /// Leave-one-run-out cross-validation.
    pub cross_validate: bool,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            starts: 8,
            perturbation: 0.3,
            max_iters: 200,
            seed: 1,
            cross_validate: true,
        }
    }
}

struct Solved {
    internal: DVector<f64>,
    cost: f64,
    iterations: u64,
    reason: String,
    converged: bool,
}

fn solve_from(problem: Problem<'_>, start: DVector<f64>, max_iters: u64) -> Solved {
    let solver = GaussNewtonLS::new(MoreThuenteLineSearch::new());
    let fallback = start.clone();
    match Executor::new(problem, solver)
        .configure(|state| state.param(start).max_iters(max_iters))
        .run()
    {
        Ok(result) => {
            let state = result.state();
            let reason = state.get_termination_reason().cloned();
            let cost = state.get_best_cost();
            let internal = state
                .get_best_param()
                .cloned()
                .or_else(|| state.get_param().cloned())
                .unwrap_or(fallback);
            Solved {
                converged: matches!(reason, Some(TerminationReason::SolverConverged))
                    && cost.is_finite()
                    && internal.iter().all(|v| v.is_finite()),
                reason: reason.map_or("no termination reason".to_string(), |r| r.text().to_string()),
                cost,
                iterations: state.get_iter(),
                internal,
            }
        }
        Err(error) => Solved {
            internal: fallback,
            cost: f64::INFINITY,
            iterations: 0,
            reason: format!("failed: {error}"),
            converged: false,
        },
    }
}

fn metrics(samples: &[Sample], predicted: &[f64], space: Space) -> Metrics {
    let n = samples.len() as f64;
    let r2_of = |y: &[f64], f: &[f64]| {
        let mean = y.iter().sum::<f64>() / y.len() as f64;
        let total: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
        let residual: f64 = y.iter().zip(f).map(|(a, b)| (a - b).powi(2)).sum();
        1.0 - residual / total
    };
    let y: Vec<f64> = samples.iter().map(|s| s.y).collect();
    let finite: Vec<f64> = predicted
        .iter()
        .map(|p| if p.is_finite() { *p } else { f64::NAN })
        .collect();
    let rmse = (y.iter().zip(&finite).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n).sqrt();
    let log = |v: &[f64]| v.iter().map(|x| x.ln()).collect::<Vec<f64>>();
    Metrics {
        r2: r2_of(&y, &finite),
        r2_log: (space == Space::Log).then(|| r2_of(&log(&y), &log(&finite))),
        rmse,
        rms_fit_space: (y
            .iter()
            .zip(&finite)
            .map(|(a, b)| space.residual(*b, *a).powi(2))
            .sum::<f64>()
            / n)
            .sqrt(),
        max_relative_error: y
            .iter()
            .zip(&finite)
            .map(|(a, b)| {
                if b.is_finite() {
                    (b / a - 1.0).abs()
                } else {
                    f64::INFINITY
                }
            })
            .fold(0.0, f64::max),
    }
}

fn run_fit(
    spec: &Spec<'_>,
    samples: &[Sample],
    options: &FitOptions,
) -> Result<(FitReport, Vec<f64>), CalibrationError> {
    let p = spec.names.len();
    if samples.len() <= p {
        return Err(CalibrationError::TooFewPoints {
            relation: spec.relation.name(),
            equation: spec.relation.equation(),
            points: samples.len(),
            parameters: p,
        });
    }
    for s in samples {
        let bad = match spec.space {
            Space::Log | Space::Relative => !(s.y.is_finite() && s.y > 0.0),
            Space::Absolute => !s.y.is_finite(),
        };
        if bad {
            return Err(CalibrationError::BadValue {
                relation: spec.relation.name(),
                id: s.id.clone(),
                quantity: spec.relation.quantity(),
                value: s.y,
                space: spec.space,
            });
        }
    }
    fn make<'b>(spec: &'b Spec<'_>, samples: &'b [Sample]) -> Problem<'b> {
        Problem {
            samples,
            predict: spec.predict.as_ref(),
            transforms: &spec.transforms,
            space: spec.space,
        }
    }
    let problem = |samples| make(spec, samples);
    let to_internal = |external: &[f64]| {
        DVector::from_iterator(p, external.iter().zip(&spec.transforms).map(|(&v, t)| t.to_internal(v)))
    };
    // Starts: the reference values, then perturbations of every parameter by up to +-30 %.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(options.seed);
    let mut best: Option<Solved> = None;
    let mut converged_starts = 0;
    let mut reasons = Vec::new();
    for start in 0..options.starts.max(1) {
        let external: Vec<f64> = spec
            .start
            .iter()
            .map(|&v| {
                if start == 0 {
                    v
                } else {
                    v * (1.0 + options.perturbation * rng.random_range(-1.0..=1.0))
                }
            })
            .collect();
        let initial = to_internal(&external);
        if initial.iter().any(|v| !v.is_finite()) {
            reasons.push("a start has the wrong sign for a sign-constrained parameter".to_string());
            continue;
        }
        let solved = solve_from(problem(samples), initial, options.max_iters);
        if solved.converged {
            converged_starts += 1;
        } else {
            reasons.push(solved.reason.clone());
        }
        let better = match &best {
            None => true,
            Some(b) => (solved.converged && !b.converged) || (solved.converged == b.converged && solved.cost < b.cost),
        };
        if better {
            best = Some(solved);
        }
    }
    let best = best.unwrap_or(Solved {
        internal: to_internal(&spec.start),
        cost: f64::INFINITY,
        iterations: 0,
        reason: "no start could be made".to_string(),
        converged: false,
    });
    let fitted = problem(samples);
    let external = fitted.external(&best.internal);
    // Standard errors: cov = s^2 (J^T J)^-1 in the internal parameters, s^2 = SSR / (n - p),
    // carried to the external ones by the transform's slope.
    let j = jacobian(&fitted, &best.internal);
    let residuals = fitted.residuals(&best.internal);
    let dof = (samples.len() - p) as f64;
    let s2 = residuals.norm_squared() / dof;
    let covariance = (j.transpose() * &j).try_inverse();
    let parameters = (0..p)
        .map(|k| {
            let internal_se = covariance.as_ref().map_or(f64::NAN, |c| (s2 * c[(k, k)]).sqrt());
            Parameter {
                name: spec.names[k],
                value: external[k],
                standard_error: (spec.transforms[k].slope(external[k]) * internal_se).abs(),
                thesis: spec.thesis_values[k],
            }
        })
        .collect();
    let predicted: Vec<f64> = samples.iter().map(|s| (spec.predict)(&external, &s.x)).collect();
    let reference: Vec<f64> = samples.iter().map(|s| (spec.reference)(&s.x)).collect();
    // Leave-one-run-out: refit without each run's points from the optimum,
    // predict them. (Eq. 6.19's points of one run share its d_c0 and are not
    // independent, so a run is left out whole; the other relations have one
    // point per run, and this is leave-one-out.)
    let (mut cv_sum, mut cv_max, mut cv_n) = (0.0, 0.0f64, 0usize);
    let mut runs: Vec<&str> = samples.iter().map(|s| s.run.as_str()).collect();
    runs.dedup();
    if options.cross_validate && runs.len() > 2 {
        for run in runs {
            let rest: Vec<Sample> = samples.iter().filter(|s| s.run != run).cloned().collect();
            if rest.len() <= p {
                continue;
            }
            let solved = solve_from(make(spec, &rest), best.internal.clone(), options.max_iters);
            let params = make(spec, &rest).external(&solved.internal);
            for left_out in samples.iter().filter(|s| s.run == run) {
                let prediction = (spec.predict)(&params, &left_out.x);
                cv_sum += spec.space.residual(prediction, left_out.y).powi(2);
                cv_n += 1;
                let relative = (prediction / left_out.y - 1.0).abs();
                cv_max = cv_max.max(if relative.is_finite() { relative } else { f64::INFINITY });
            }
        }
    }
    let report = FitReport {
        relation: spec.relation,
        equation: spec.relation.equation(),
        space: spec.space,
        points: samples.len(),
        converged: best.converged,
        termination: if best.converged {
            best.reason.clone()
        } else {
            format!(
                "no start converged ({})",
                reasons.first().cloned().unwrap_or_else(|| best.reason.clone())
            )
        },
        starts: options.starts.max(1),
        starts_converged: converged_starts,
        iterations: best.iterations,
        parameters,
        metrics: metrics(samples, &predicted, spec.space),
        cv_rms_fit_space: if cv_n > 0 {
            (cv_sum / cv_n as f64).sqrt()
        } else {
            f64::NAN
        },
        cv_max_relative_error: if cv_n > 0 { cv_max } else { f64::NAN },
        thesis: metrics(samples, &reference, spec.space),
        thesis_reported_r2: spec.relation.thesis_reported_r2(),
        parity: samples
            .iter()
            .zip(predicted.iter().zip(&reference))
            .map(|(s, (f, r))| (s.id.clone(), s.y, *f, *r))
            .collect(),
    };
    Ok((report, external))
}

/// The samples of each relation.
pub fn samples(relation: Relation, observations: &[Observation]) -> Vec<Sample> {
    let mut out = Vec::new();
    for o in observations {
        let (d, e) = (o.diameter_m, o.field_v_per_m);
        let id = o.id.clone();
        match relation {
            Relation::PackingFraction => out.push(Sample {
                run: id.clone(),
                id,
                x: [d, e, 0.0],
                y: o.packing_fraction,
            }),
            Relation::Coordination => out.push(Sample {
                run: id.clone(),
                id,
                x: [o.packing_fraction, 0.0, 0.0],
                y: o.coordination_number,
            }),
            Relation::ContactDiameter => out.push(Sample {
                run: id.clone(),
                id,
                x: [d, e, 0.0],
                y: o.contact_diameter_surface_m,
            }),
            Relation::Depth => {
                for &(h, ratio) in &o.contact_depth {
                    out.push(Sample {
                        run: id.clone(),
                        id: format!("{id} at H* {h:.1}"),
                        x: [d, e, h],
                        y: ratio,
                    });
                }
            }
            Relation::Previous | Relation::Empirical | Relation::Modified => {
                if let Some(sigma) = o.sigma_10d_relative {
                    out.push(Sample {
                        run: id.clone(),
                        id,
                        x: [d, e, 10.0],
                        y: sigma,
                    });
                }
            }
        }
    }
    out
}

/// The shape factor's (i, j, k, l) from parameters 1 to 4 of a fit (0 is rho0 or C0).
fn shape_of(q: &[f64]) -> model::coefficients::Shape {
    model::coefficients::Shape {
        i: q[1],
        j: q[2],
        k: q[3],
        l: q[4],
    }
}

fn nan_on_error(value: Result<f64, model::ModelError>) -> f64 {
    value.unwrap_or(f64::NAN)
}

fn conductivity_of(model_kind: ConductivityModel, c: &Coefficients, x: &[f64; 3]) -> f64 {
    let inputs = model::Inputs {
        diameter_m: x[0],
        field_v_per_m: x[1],
        depth_m: x[2] * x[0],
        sigma_particle_s_per_m: 1.0,
    };
    nan_on_error(model::conductivity(model_kind, &inputs, c))
}

/// The fit of `relation` with `base` holding every coefficient not fitted
/// (and the starting values), against the thesis set as reference.
fn spec<'a>(relation: Relation, base: &Coefficients, thesis: &'a Coefficients) -> Spec<'a> {
    use Transform::{Exp, Identity, NegExp};
    let b = base.clone();
    match relation {
        Relation::PackingFraction => {
            let p = b.packing_fraction;
            Spec {
                relation,
                names: vec!["rho0", "i", "j", "k", "l"],
                transforms: vec![Exp, Identity, Identity, NegExp, Exp],
                space: Space::Relative,
                predict: Box::new(|q: &[f64], x: &[f64; 3]| {
                    let shape = shape_of(q);
                    let phi = model::shape_factor_unchecked(x[0], x[1], &shape);
                    if phi > 0.0 { q[0] * phi } else { f64::NAN }
                }),
                reference: Box::new(move |x: &[f64; 3]| nan_on_error(model::packing_fraction(x[0], x[1], thesis))),
                start: vec![p.rho0, p.shape.i, p.shape.j, p.shape.k, p.shape.l],
                thesis_values: Vec::new(),
            }
        }
        Relation::Coordination => {
            let c = b.coordination;
            Spec {
                relation,
                names: vec!["z0", "m", "n"],
                transforms: vec![Exp, Exp, Exp],
                space: Space::Relative,
                predict: Box::new(|q: &[f64], x: &[f64; 3]| {
                    let coordination = model::coefficients::Coordination {
                        z0: q[0],
                        m: q[1],
                        n: q[2],
                    };
                    q[0] * model::coordination_factor(x[0], &coordination)
                }),
                reference: Box::new(move |x: &[f64; 3]| nan_on_error(model::coordination_number(x[0], thesis))),
                start: vec![c.z0, c.m, c.n],
                thesis_values: Vec::new(),
            }
        }
        Relation::ContactDiameter => {
            let c = b.contact_diameter;
            let v = c.v;
            Spec {
                relation,
                names: vec!["u", "w"],
                transforms: vec![Exp, Exp],
                space: Space::Log,
                predict: Box::new(move |q: &[f64], x: &[f64; 3]| {
                    let (d, e) = (x[0], x[1]);
                    q[0] * d.cbrt() * (v * e * e * d * d + q[1] * d).cbrt()
                }),
                reference: Box::new(move |x: &[f64; 3]| {
                    nan_on_error(model::contact_diameter_surface(x[0], x[1], thesis))
                }),
                start: vec![c.u, c.w],
                thesis_values: Vec::new(),
            }
        }
        Relation::Depth => Spec {
            relation,
            names: vec!["x"],
            transforms: vec![Identity],
            space: Space::Absolute,
            predict: Box::new(|q: &[f64], x: &[f64; 3]| q[0] * x[0].cbrt().powi(2) * x[1].powf(1.5) * x[2] + 1.0),
            reference: Box::new(move |x: &[f64; 3]| model::depth_factor(x[0], x[1], x[2] * x[0], thesis)),
            start: vec![b.depth.x],
            thesis_values: Vec::new(),
        },
        Relation::Previous | Relation::Modified => {
            let kind = if relation == Relation::Previous {
                ConductivityModel::Previous
            } else {
                ConductivityModel::Modified
            };
            let start = if kind == ConductivityModel::Previous {
                b.previous_c0()
            } else {
                b.modified.c0
            };
            Spec {
                relation,
                names: vec!["c0"],
                transforms: vec![Exp],
                space: Space::Log,
                predict: Box::new(move |q: &[f64], x: &[f64; 3]| {
                    let mut c = b.clone();
                    if kind == ConductivityModel::Previous {
                        c.previous.c0 = Some(q[0]);
                    } else {
                        c.modified.c0 = q[0];
                    }
                    conductivity_of(kind, &c, x)
                }),
                reference: Box::new(move |x: &[f64; 3]| conductivity_of(kind, thesis, x)),
                start: vec![start],
                thesis_values: Vec::new(),
            }
        }
        Relation::Empirical => {
            let e = b.empirical;
            Spec {
                relation,
                names: vec!["c0", "i", "j", "k", "l"],
                transforms: vec![Exp, Identity, Identity, NegExp, Exp],
                space: Space::Log,
                predict: Box::new(move |q: &[f64], x: &[f64; 3]| {
                    let mut c = b.clone();
                    c.empirical.c0 = q[0];
                    c.empirical.shape = shape_of(q);
                    conductivity_of(ConductivityModel::Empirical, &c, x)
                }),
                reference: Box::new(move |x: &[f64; 3]| conductivity_of(ConductivityModel::Empirical, thesis, x)),
                start: vec![e.c0, e.shape.i, e.shape.j, e.shape.k, e.shape.l],
                thesis_values: Vec::new(),
            }
        }
    }
}

/// Writes a relation's fitted parameters into `set`.
fn apply(relation: Relation, values: &[f64], set: &mut Coefficients) {
    match relation {
        Relation::PackingFraction => {
            set.packing_fraction.rho0 = values[0];
            set.packing_fraction.shape = shape_of(values);
        }
        Relation::Coordination => {
            set.coordination = model::coefficients::Coordination {
                z0: values[0],
                m: values[1],
                n: values[2],
            };
        }
        Relation::ContactDiameter => {
            set.contact_diameter.u = values[0];
            set.contact_diameter.w = values[1];
        }
        Relation::Depth => set.depth.x = values[0],
        Relation::Previous => set.previous.c0 = Some(values[0]),
        Relation::Modified => set.modified.c0 = values[0],
        Relation::Empirical => {
            set.empirical.c0 = values[0];
            set.empirical.shape = shape_of(values);
        }
    }
}

/// Every relation's fit, and the coefficient set they make.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// One result per relation, in [`Relation::ALL`]'s order: the report, or
    /// why the relation could not be fitted.
    pub fits: Vec<(Relation, Result<FitReport, CalibrationError>)>,
    /// The base set with every converged fit's parameters in it.
    pub coefficients: Coefficients,
}

impl Calibration {
    /// Whether every relation was fitted and converged.
    pub fn all_converged(&self) -> bool {
        self.fits.iter().all(|(_, f)| f.as_ref().is_ok_and(|f| f.converged))
    }

    /// The relations that were not fitted or did not converge, with why.
    pub fn failures(&self) -> Vec<String> {
        self.fits
            .iter()
            .filter_map(|(relation, fit)| match fit {
                Ok(f) if f.converged => None,
                Ok(f) => Some(format!(
                    "{} ({}): {}",
                    relation.name(),
                    relation.equation(),
                    f.termination
                )),
                Err(e) => Some(e.to_string()),
            })
            .collect()
    }
}

/// Fits one relation, starting from `base` (the thesis set, or a set
/// being built), with the thesis set as reference.
pub fn fit_relation(
    relation: Relation,
    observations: &[Observation],
    base: &Coefficients,
    options: &FitOptions,
) -> Result<(FitReport, Vec<f64>), CalibrationError> {
    let thesis = Coefficients::thesis();
    let mut spec = spec(relation, base, &thesis);
    spec.thesis_values = self::spec(relation, &thesis, &thesis).start;
    run_fit(&spec, &samples(relation, observations), options)
}

/// Fits every relation in order; the conductivity fits use the refitted
/// structure relations (a relation whose fit did not converge keeps the
/// base value, and is reported).
pub fn calibrate(observations: &[Observation], base: &Coefficients, options: &FitOptions) -> Calibration {
    let mut set = base.clone();
    let mut fits = Vec::new();
    for relation in Relation::ALL {
        let result = fit_relation(relation, observations, &set, options).map(|(report, values)| {
            if report.converged {
                apply(relation, &values, &mut set);
            }
            report
        });
        fits.push((relation, result));
    }
    Calibration {
        fits,
        coefficients: set,
    }
}

#[cfg(test)]
mod tests;
