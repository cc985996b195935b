//! Fits on synthetic data made from known coefficients with 3 % noise:
//! every relation must recover them within three of its reported standard
//! errors, from starts perturbed by up to 30 % around values 10-25 % away
//! from the truth. And bad data must be refused with the reason.

use super::*;
use rand_distr::{Distribution, Normal};

/// The truth: every fitted coefficient moved away from the thesis's (v is
/// kept, since 6.14 cannot tell it from u and w).
fn truth() -> Coefficients {
    let mut c = Coefficients::thesis();
    c.packing_fraction.rho0 = 0.60;
    c.packing_fraction.shape = model::coefficients::Shape {
        i: 0.15,
        j: 2.45,
        k: -0.80,
        l: 0.33,
    };
    c.coordination = model::coefficients::Coordination {
        z0: 2.2,
        m: 130.0,
        n: 45.0,
    };
    c.contact_diameter.u = 3.0e-7;
    c.contact_diameter.w = 4.5e6;
    // A depth growth large enough to be measured, as the DEM runs show.
    c.depth.x = 4e-8;
    c.previous.c0 = Some(4.0e-7);
    c.empirical.c0 = 4.2e-7;
    c.empirical.shape = model::coefficients::Shape {
        i: 0.15,
        j: 2.5,
        k: -0.80,
        l: 0.35,
    };
    c.modified.c0 = 6.5e-7;
    c
}

/// 7 diameters x 5 fields, measured with 3 % noise (relative, or in log
/// space for the log-space quantities; absolute 0.03 x the ratio for depth).
fn synthetic(truth: &Coefficients, seed: u64) -> Vec<Observation> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise: Normal<f64> = Normal::new(0.0, 0.03).expect("a valid normal");
    let mut out = Vec::new();
    for &d in &[1e-6, 2e-6, 5e-6, 1e-5, 2e-5, 5e-5, 1e-4] {
        for &e in &[1e4, 5e4, 1e5, 5e5, 1e6] {
            let rho = model::packing_fraction(d, e, truth).expect("truth is physical") * (1.0 + noise.sample(&mut rng));
            let z = model::coordination_number(rho, truth).expect("physical") * (1.0 + noise.sample(&mut rng));
            let dc0 = model::contact_diameter_surface(d, e, truth).expect("physical") * noise.sample(&mut rng).exp();
            let contact_depth = (1..=6)
                .map(|k| {
                    let h = 2.0 * k as f64;
                    let ratio = model::depth_factor(d, e, h * d, truth);
                    (h, ratio * (1.0 + noise.sample(&mut rng)))
                })
                .collect();
            out.push(Observation {
                id: format!("d{d:e}-E{e:e}"),
                diameter_m: d,
                field_v_per_m: e,
                packing_fraction: rho,
                coordination_number: z,
                contact_diameter_surface_m: dc0,
                contact_depth,
                sigma_10d_relative: None,
            });
        }
    }
    out
}

fn with_sigma(observations: &mut [Observation], kind: ConductivityModel, truth: &Coefficients, seed: u64) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise: Normal<f64> = Normal::new(0.0, 0.03).expect("a valid normal");
    for o in observations {
        let sigma = conductivity_of(kind, truth, &[o.diameter_m, o.field_v_per_m, 10.0]);
        o.sigma_10d_relative = Some(sigma * noise.sample(&mut rng).exp());
    }
}

/// The base a fit starts from: the truth, with the fitted relation's
/// parameters set back to the thesis's (10-25 % away).
fn base_for(relation: Relation, truth: &Coefficients) -> Coefficients {
    let thesis = Coefficients::thesis();
    let start = spec(relation, &thesis, &thesis).start;
    let mut base = truth.clone();
    apply(relation, &start, &mut base);
    base
}

fn expected(relation: Relation, truth: &Coefficients) -> Vec<f64> {
    spec(relation, truth, truth).start
}

fn check_recovery(relation: Relation, observations: &[Observation], truth: &Coefficients) {
    let options = FitOptions::default();
    let (report, values) =
        fit_relation(relation, observations, &base_for(relation, truth), &options).expect("enough good data");
    assert!(report.converged, "{relation:?}: {}", report.termination);
    // Most 30 %-perturbed starts converge (one of the empirical model's eight
    // stalls at the iteration cap with 12 times the optimum's cost; the best is reported).
    assert!(
        report.starts_converged + 1 >= report.starts,
        "{relation:?}: {} of {} starts converged",
        report.starts_converged,
        report.starts
    );
    for ((p, &want), &got) in report.parameters.iter().zip(&expected(relation, truth)).zip(&values) {
        let se = p.standard_error;
        assert!(se.is_finite() && se > 0.0, "{relation:?} {}: se {se}", p.name);
        assert!(
            (got - want).abs() <= 3.0 * se,
            "{relation:?} {}: fitted {got:e} +- {se:e}, truth {want:e} ({:.1} se away)",
            p.name,
            (got - want).abs() / se
        );
    }
    // The noise is 3 %: the residuals must say so, in- and out-of-sample.
    assert!(
        (0.015..0.045).contains(&report.metrics.rms_fit_space),
        "{relation:?} rms {}",
        report.metrics.rms_fit_space
    );
    assert!(report.cv_rms_fit_space >= report.metrics.rms_fit_space);
    assert!(report.cv_rms_fit_space < 2.0 * report.metrics.rms_fit_space);
}

#[test]
fn the_structure_fits_recover_known_coefficients_within_their_standard_errors() {
    let truth = truth();
    let observations = synthetic(&truth, 7);
    for relation in [
        Relation::PackingFraction,
        Relation::Coordination,
        Relation::ContactDiameter,
        Relation::Depth,
    ] {
        check_recovery(relation, &observations, &truth);
    }
}

#[test]
fn the_conductivity_fits_recover_known_coefficients_within_their_standard_errors() {
    let truth = truth();
    for (relation, kind) in [
        (Relation::Previous, ConductivityModel::Previous),
        (Relation::Empirical, ConductivityModel::Empirical),
        (Relation::Modified, ConductivityModel::Modified),
    ] {
        let mut observations = synthetic(&truth, 11);
        with_sigma(&mut observations, kind, &truth, 13);
        check_recovery(relation, &observations, &truth);
    }
}

#[test]
fn a_full_calibration_builds_a_valid_set_and_beats_the_thesis_on_its_own_data() {
    let truth = truth();
    let mut observations = synthetic(&truth, 3);
    with_sigma(&mut observations, ConductivityModel::Empirical, &truth, 5);
    let calibration = calibrate(&observations, &Coefficients::thesis(), &FitOptions::default());
    assert!(calibration.all_converged(), "{:?}", calibration.failures());
    calibration.coefficients.validate().expect("a usable coefficient set");
    for (_, fit) in &calibration.fits {
        let fit = fit.as_ref().expect("fitted");
        assert!(
            fit.metrics.rms_fit_space <= fit.thesis.rms_fit_space + 1e-12,
            "{:?}: refit {} vs thesis {}",
            fit.relation,
            fit.metrics.rms_fit_space,
            fit.thesis.rms_fit_space
        );
    }
}

#[test]
fn bad_data_is_refused_with_the_reason() {
    let truth = truth();
    let mut observations = synthetic(&truth, 1);
    let options = FitOptions::default();
    let base = Coefficients::thesis();
    // Fewer points than parameters.
    let few = &observations[..4];
    let error = fit_relation(Relation::PackingFraction, few, &base, &options).expect_err("4 points, 5 parameters");
    assert!(error.to_string().contains("4 data points but 5 parameters"), "{error}");
    // No conductivity measured: no points at all.
    let error = fit_relation(Relation::Modified, &observations, &base, &options).expect_err("no sigma");
    assert!(matches!(error, CalibrationError::TooFewPoints { points: 0, .. }));
    // A NaN measurement names its run.
    observations[3].packing_fraction = f64::NAN;
    let error = fit_relation(Relation::PackingFraction, &observations, &base, &options).expect_err("NaN");
    assert!(
        error.to_string().contains(&observations[3].id) && error.to_string().contains("NaN"),
        "{error}"
    );
}

#[test]
fn a_fit_that_cannot_converge_says_so() {
    // One Gauss-Newton iteration is not enough from a start 30 % away.
    let truth = truth();
    let observations = synthetic(&truth, 2);
    let options = FitOptions {
        max_iters: 1,
        starts: 2,
        cross_validate: false,
        ..FitOptions::default()
    };
    let (report, _) = fit_relation(
        Relation::PackingFraction,
        &observations,
        &base_for(Relation::PackingFraction, &truth),
        &options,
    )
    .expect("enough data");
    assert!(!report.converged);
    assert!(
        report.termination.contains("no start converged"),
        "{}",
        report.termination
    );
}
