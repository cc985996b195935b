//! Unit tests of the reduced models. Reference values come from
//! physics.md's table (computed outside this code), from an independent
//! Python implementation of the same equations (values pasted with the script
//! in the test's comment), and from coefficient sets chosen so the result can
//! be worked out by hand.

use super::*;
use proptest::prelude::*;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn inputs(d: f64, e: f64, depth_in_diameters: f64) -> Inputs {
    Inputs {
        diameter_m: d,
        field_v_per_m: e,
        depth_m: depth_in_diameters * d,
        sigma_particle_s_per_m: 1.0,
    }
}

/// physics.md section 1 reference table (sigma relative to sigma_m, H = 10 d).
#[test]
fn physics_reference_table() {
    let c = Coefficients::thesis();
    // d, E, rho, z(rho), dc0, previous, empirical, modified; 4 significant figures.
    let table = [
        (1e-6, 1e4, 0.1158, 2.094, 5.815e-9, 1.550e-3, 1.731e-4, 3.589e-4),
        (1e-5, 1e6, 0.5830, 5.529, 3.288e-8, 1.151e-2, 1.188e-2, 1.342e-2),
    ];
    for (d, e, rho, z, dc0, previous, empirical, modified) in table {
        let p = predict(&inputs(d, e, 10.0), &c).unwrap();
        let tolerance = 6e-4; // half a unit in the fourth figure
        assert!(
            rel(p.structure.packing_fraction, rho) < tolerance,
            "rho {}",
            p.structure.packing_fraction
        );
        assert!(
            rel(p.structure.coordination_number, z) < tolerance,
            "z {}",
            p.structure.coordination_number
        );
        assert!(rel(p.structure.contact_diameter_surface_m, dc0) < tolerance);
        assert!(
            rel(p.conductivity.previous.unwrap(), previous) < tolerance,
            "prev {}",
            p.conductivity.previous.unwrap()
        );
        assert!(
            rel(p.conductivity.empirical.unwrap(), empirical) < tolerance,
            "emp {}",
            p.conductivity.empirical.unwrap()
        );
        assert!(
            rel(p.conductivity.modified.unwrap(), modified) < tolerance,
            "mod {}",
            p.conductivity.modified.unwrap()
        );
        assert_eq!(p.validity, Validity::InRange);
    }
}

/// Further points from an independent Python implementation of Eqs. 6.8,
/// 6.9, 6.14, 6.19, 6.21, 6.23 (the script is in the issue-2 note), to ten
/// significant figures, including a depth other than 10 d.
#[test]
fn independent_implementation_points() {
    let c = Coefficients::thesis();
    let points = [
        (
            1e-4,
            1e5,
            10.0,
            [
                5.5195385031e-01,
                5.4130245998e+00,
                1.2855723168e-07,
                1.2856106966e-07,
                4.2437229938e-03,
                4.4660533781e-03,
                4.6829794557e-03,
            ],
        ),
        (
            1e-6,
            1e6,
            10.0,
            [
                5.2693741838e-01,
                5.3009200129e+00,
                5.9670981105e-09,
                5.9673595888e-09,
                1.8732378603e-02,
                1.7949500287e-02,
                1.9734422577e-02,
            ],
        ),
        (
            5e-5,
            5e4,
            50.0,
            [
                4.7370319616e-01,
                4.9932684070e+00,
                7.9180691556e-08,
                7.9183324026e-08,
                4.4159901213e-03,
                4.4307945873e-03,
                4.1822199140e-03,
            ],
        ),
    ];
    for (d, e, depth, expected) in points {
        let p = predict(&inputs(d, e, depth), &c).unwrap();
        let got = [
            p.structure.packing_fraction,
            p.structure.coordination_number,
            p.structure.contact_diameter_surface_m,
            p.structure.contact_diameter_m,
            p.conductivity.previous.unwrap(),
            p.conductivity.empirical.unwrap(),
            p.conductivity.modified.unwrap(),
        ];
        for (index, (g, want)) in got.iter().zip(expected).enumerate() {
            assert!(
                rel(*g, want) < 1e-9,
                "point d={d} E={e} quantity {index}: {g} vs {want}"
            );
        }
    }
}

/// A coefficient set whose results follow by hand: i = 0, j = -1, l = 0 make
/// phi = 1 + exp(k); with k = -ln 2, phi = 3/2. m = n makes Z = 1. u = 1,
/// v = 0, w = 1 make dc0 = d^(2/3).
fn hand_set() -> Coefficients {
    let mut c = Coefficients::thesis();
    let shape = coefficients::Shape {
        i: 0.0,
        j: -1.0,
        k: -std::f64::consts::LN_2,
        l: 0.0,
    };
    c.packing_fraction.rho0 = 0.4;
    c.packing_fraction.shape = shape;
    c.coordination = coefficients::Coordination {
        z0: 2.0,
        m: 3.0,
        n: 3.0,
    };
    c.contact_diameter = coefficients::ContactDiameter { u: 1.0, v: 0.0, w: 1.0 };
    c.depth.x = 0.0;
    c.empirical = coefficients::Explicit { c0: 2.0, shape };
    c.modified = coefficients::Explicit { c0: 2.0, shape };
    c
}

#[test]
fn hand_calculated_set() {
    let c = hand_set();
    let d = 8e-6; // d^(1/3) = 0.02, d^(2/3) = 4e-4
    let p = predict(&inputs(d, 1e5, 10.0), &c).unwrap();
    assert!(rel(p.structure.packing_fraction, 0.6) < 1e-12); // 0.4 * 1.5
    assert!(rel(p.structure.coordination_number, 2.0) < 1e-12);
    assert!(rel(p.structure.contact_diameter_surface_m, 4e-4) < 1e-12);
    // previous: C0 = u rho0 z0 = 0.8; sigma = 0.8 * 1.5 * d^(-1/3) * 1 * (w)^(1/3) = 1.2 / 0.02 = 60.
    assert!(
        rel(p.conductivity.previous.unwrap(), 60.0) < 1e-12,
        "{}",
        p.conductivity.previous.unwrap()
    );
    // empirical: C0 = 2: 2 * 1.5 / 0.02 = 150; modified: 2 * 2.25 / 0.02 = 225.
    assert!(rel(p.conductivity.empirical.unwrap(), 150.0) < 1e-12);
    assert!(rel(p.conductivity.modified.unwrap(), 225.0) < 1e-12);
    // mechanistic 6.20: rho z dc / d = 0.6 * 2 * 4e-4 / 8e-6 = 60; B-O divides by pi.
    assert!(rel(p.conductivity.mechanistic, 60.0) < 1e-12);
    assert!(rel(p.conductivity.batchelor_obrien, 60.0 / std::f64::consts::PI) < 1e-12);
}

#[test]
fn depth_factor_is_linear_in_normalised_depth() {
    // Eq. 6.19 by hand: x d^(2/3) E^(3/2) H/d + 1 with d = 1e-6 (d^(2/3) = 1e-4),
    // E = 1e6 (E^(3/2) = 1e9), H = 10 d, x = 4.382e-11: 4.382e-11 * 1e-4 * 1e9 * 10 + 1.
    let c = Coefficients::thesis();
    let factor = depth_factor(1e-6, 1e6, 1e-5, &c);
    assert!(rel(factor, 1.0 + 4.382e-5) < 1e-12, "{factor}");
}

#[test]
fn previous_and_mechanistic_differ_only_by_where_z_is_evaluated() {
    // Composing 6.8, 6.9, 6.14 and 6.19 into 6.20 gives 6.21 with Z(rho) in
    // place of Z(phi): their ratio is exactly Z(phi)/Z(rho).
    let c = Coefficients::thesis();
    for (d, e) in [(1e-6, 1e4), (1e-5, 1e5), (1e-4, 1e6)] {
        let p = predict(&inputs(d, e, 10.0), &c).unwrap();
        let phi = p.structure.packing_fraction / c.packing_fraction.rho0;
        let ratio = coordination_factor(phi, &c.coordination)
            / coordination_factor(p.structure.packing_fraction, &c.coordination);
        assert!(rel(p.conductivity.previous.unwrap() / p.conductivity.mechanistic, ratio) < 1e-12);
    }
}

#[test]
fn depth_law_matches_eq_6_19_and_integrates_exactly() {
    let c = Coefficients::thesis();
    let (d, e) = (1e-5, 1e6);
    let law = depth_law(ConductivityModel::Modified, d, e, 1.0, &c).unwrap();
    // slope = x d^(-1/3) E^(3/2) by hand: 4.382e-11 / 0.021544 * 1e9 = 2.0339 1/m.
    assert!(rel(law.slope_per_m, 4.382e-11 / 1e-5f64.cbrt() * 1e9) < 1e-12);
    for depth in [1e-5, 1e-4, 1e-2] {
        let direct = conductivity(ConductivityModel::Modified, &inputs(d, e, depth / d), &c).unwrap();
        assert!(rel(law.at_depth(depth), direct) < 1e-12);
    }
    // Resistance of 0..H against a midpoint sum of 10^5 thin slices.
    let (top, thickness) = (2e-3, 5e-3);
    let slices = 100_000;
    let slice = thickness / slices as f64;
    let summed: f64 = (0..slices)
        .map(|k| slice / law.at_depth(top + (k as f64 + 0.5) * slice))
        .sum();
    assert!(rel(law.resistance_per_area(top, thickness), summed) < 1e-9);
    // With no depth effect, a plain H / sigma, also through the series branch.
    let flat = DepthLaw {
        surface_s_per_m: 2.0,
        slope_per_m: 0.0,
    };
    assert!(rel(flat.resistance_per_area(1.0, 3.0), 1.5) < 1e-15);
}

#[test]
fn conductivity_scales_with_particle_conductivity() {
    let c = Coefficients::thesis();
    let mut one = inputs(1e-5, 1e5, 10.0);
    let a = predict(&one, &c).unwrap();
    one.sigma_particle_s_per_m = 1e-7;
    let b = predict(&one, &c).unwrap();
    assert!(
        rel(
            b.conductivity.modified.unwrap(),
            1e-7 * a.conductivity.modified.unwrap()
        ) < 1e-12
    );
}

#[test]
fn non_physical_inputs_are_errors() {
    let c = Coefficients::thesis();
    for bad in [0.0, -1e-5, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            predict(&inputs(bad, 1e5, 10.0), &c),
            Err(ModelError::NonPositiveInput { .. })
        ));
        assert!(matches!(
            predict(&inputs(1e-5, bad, 10.0), &c),
            Err(ModelError::NonPositiveInput { .. })
        ));
        let mut depth = inputs(1e-5, 1e5, 10.0);
        depth.depth_m = bad;
        assert!(matches!(predict(&depth, &c), Err(ModelError::NonPositiveInput { .. })));
        let mut sigma = inputs(1e-5, 1e5, 10.0);
        sigma.sigma_particle_s_per_m = bad;
        assert!(matches!(predict(&sigma, &c), Err(ModelError::NonPositiveInput { .. })));
    }
}

#[test]
fn far_extrapolation_with_negative_phi_is_an_error() {
    // physics.md: phi turns negative for small E d, e.g. E = 1e3 V/m, d = 1e-7 m.
    // By hand: i ln E - j = 0.14 * 6.9078 - 2.307 = -1.3399; (E d)^l = 1e-4^0.306
    // = 0.0597; exp(-0.919 * 0.0597) = 0.9466; phi = 1 - 1.268 = -0.268.
    let c = Coefficients::thesis();
    let phi = shape_factor_unchecked(1e-7, 1e3, &c.packing_fraction.shape);
    assert!((phi - (-0.268)).abs() < 2e-3, "{phi}");
    let error = predict(&inputs(1e-7, 1e3, 10.0), &c).unwrap_err();
    assert!(matches!(error, ModelError::NonPhysicalShapeFactor { .. }), "{error}");
    assert!(error.to_string().contains("phi = -0.26"), "{error}");
}

#[test]
fn one_model_leaving_its_region_does_not_hide_the_others() {
    // d = 100 um, E = 1e3 V/m: Eq. 6.8's phi is 0.149 by hand (0.1^0.306 = 0.494,
    // exp(-0.919 * 0.494) = 0.635, 1 - 1.340 * 0.635), but the empirical
    // column's phi is 1 + (0.139 ln 1e3 - 2.408) exp(-0.896 * 0.1^0.398) < 0.
    let c = Coefficients::thesis();
    let p = predict(&inputs(1e-4, 1e3, 10.0), &c).unwrap();
    assert!(rel(p.structure.packing_fraction, 0.619 * 0.149) < 0.01);
    assert!(p.conductivity.previous.is_ok() && p.conductivity.modified.is_ok());
    assert!(matches!(
        p.conductivity.empirical,
        Err(ModelError::NonPhysicalShapeFactor {
            equation: "Eq. 6.21",
            ..
        })
    ));
    assert!(!p.conductivity.all_ok());
    assert_eq!(p.validity, Validity::Extrapolated);
}

#[test]
fn packing_fraction_at_or_above_one_is_an_error() {
    let mut c = Coefficients::thesis();
    c.packing_fraction.rho0 = 1.5;
    assert!(matches!(
        packing_fraction(1e-4, 1e6, &c),
        Err(ModelError::PackingFractionNotBelowOne { .. })
    ));
}

#[test]
fn outside_the_calibrated_range_is_labelled_extrapolated() {
    let c = Coefficients::thesis();
    assert_eq!(
        predict(&inputs(2e-4, 1e5, 10.0), &c).unwrap().validity,
        Validity::Extrapolated
    );
    assert_eq!(
        predict(&inputs(1e-5, 2e6, 10.0), &c).unwrap().validity,
        Validity::Extrapolated
    );
    assert_eq!(
        predict(&inputs(1e-6, 1e6, 10.0), &c).unwrap().validity,
        Validity::InRange
    );
    // The range belongs to the coefficient set.
    let mut narrow = c.clone();
    narrow.range.field_v_per_m = [1e5, 1e6];
    assert_eq!(
        predict(&inputs(1e-5, 5e4, 10.0), &narrow).unwrap().validity,
        Validity::Extrapolated
    );
}

#[test]
fn resistivity_is_the_reciprocal() {
    assert!(rel(resistivity_ohm_m(1e-9), 1e9) < 1e-15);
    assert!(rel(crate::units::ohm_m_to_ohm_cm(1e9), 1e11) < 1e-15);
}

fn in_range() -> impl Strategy<Value = (f64, f64)> {
    // Log-uniform over the calibrated range.
    (-6.0f64..-4.0, 4.0f64..6.0).prop_map(|(log_d, log_e)| (10f64.powf(log_d), 10f64.powf(log_e)))
}

proptest! {
    #[test]
    fn packing_fraction_rises_with_diameter_and_field((d, e) in in_range(), step in 1.01f64..1.5) {
        let c = Coefficients::thesis();
        let rho = packing_fraction(d, e, &c).unwrap();
        let d_up = (d * step).min(1e-4);
        let e_up = (e * step).min(1e6);
        prop_assume!(d_up > d && e_up > e);
        prop_assert!(packing_fraction(d_up, e, &c).unwrap() > rho);
        prop_assert!(packing_fraction(d, e_up, &c).unwrap() > rho);
    }

    #[test]
    fn coordination_rises_with_packing_fraction(rho in 0.05f64..0.7, step in 1.001f64..1.3) {
        let c = Coefficients::thesis();
        prop_assert!(coordination_number(rho * step, &c).unwrap() > coordination_number(rho, &c).unwrap());
    }

    #[test]
    fn contact_diameter_rises_with_diameter_field_and_depth(
        (d, e) in in_range(), depth in 1.0f64..100.0, step in 1.01f64..1.5
    ) {
        let c = Coefficients::thesis();
        let h = depth * d;
        let dc = contact_diameter(d, e, h, &c).unwrap();
        // Keep the depth fixed in metres when d changes: H* = H / d falls, but
        // the d^(2/3) and dc0 growth dominate (checked for d at fixed H and at fixed H*).
        prop_assert!(contact_diameter(d * step, e, h, &c).unwrap() > dc);
        prop_assert!(contact_diameter(d * step, e, h * step, &c).unwrap() > dc);
        prop_assert!(contact_diameter(d, e * step, h, &c).unwrap() > dc);
        prop_assert!(contact_diameter(d, e, h * step, &c).unwrap() > dc);
    }

    #[test]
    fn every_conductivity_is_positive_and_finite((d, e) in in_range(), depth in 1.0f64..100.0) {
        let c = Coefficients::thesis();
        let p = predict(&inputs(d, e, depth), &c).unwrap();
        for sigma in [p.conductivity.previous.unwrap(), p.conductivity.empirical.unwrap(), p.conductivity.modified.unwrap(),
                      p.conductivity.mechanistic, p.conductivity.batchelor_obrien] {
            prop_assert!(sigma.is_finite() && sigma > 0.0);
        }
        prop_assert_eq!(p.validity, Validity::InRange);
    }
}
