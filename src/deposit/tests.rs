//! Field-deterioration tests. The closed-form references are hand
//! calculations (done in Python outside this code, formulas in comments) for
//! Table 6.3 with the empirical model and the depth coefficient x set to 0,
//! so the deposit conductivity is one number:
//! sigma = 1.187488284e-9 S/m, rho = 0.58304335, growth
//! dH/dt = 2.6e9 pi (1e-5)^3 / 6 / rho = 2.334915249e-6 m/s, a = sigma_gas / sigma = 1.684227.

use super::*;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn no_depth_effect() -> Coefficients {
    let mut c = Coefficients::thesis();
    c.depth.x = 0.0;
    c
}

fn table_6_3() -> Scene {
    Scene::built_in("table-6.3").unwrap()
}

fn point_at(curve: &Curve, time_s: f64) -> DecayPoint {
    *curve
        .points
        .iter()
        .find(|p| (p.time_s - time_s).abs() < 1e-9)
        .unwrap_or_else(|| panic!("no sample at {time_s} s"))
}

const GROWTH: f64 = 2.3349152493515615e-6;

#[test]
fn constant_voltage_against_hand_calculation() {
    // E*/E = H / (H - H_p + a H_p); at 600 s H_p = 1.40095e-3 m.
    let curve = simulate(
        &table_6_3(),
        &no_depth_effect(),
        ConductivityModel::Empirical,
        Circuit::ConstantVoltage,
        &DecayOptions::default(),
    )
    .unwrap();
    for (t, ratio, layer_field) in [
        (600.0, 0.9125280344187622, 1536904.4838104479),
        (1800.0, 0.7766566643873106, 1308066.2345222316),
    ] {
        let p = point_at(&curve, t);
        assert!(rel(p.deposit_depth_m, GROWTH * t) < 1e-12);
        assert!(rel(p.field_ratio, ratio) < 1e-9, "{t}: {}", p.field_ratio);
        assert!(rel(p.layer_field_v_per_m, layer_field) < 1e-9);
        assert!(rel(p.current_density_a_per_m2, 2e-9 * p.gas_field_v_per_m) < 1e-12);
    }
    // Rap by: E*/E = 0.8 where H_p = H (1/0.8 - 1) / (a - 1): t = 1564.835 s.
    assert!((curve.events.rap_by_s.unwrap() - 1564.835136072146).abs() < 2e-3);
    // The layer field 1.68e6 V/m exceeds 1e6 V/m from the start.
    assert_eq!(curve.events.back_corona_s, Some(0.0));
    assert_eq!(curve.events.failure, None);
    assert_eq!(curve.points.len(), 3601);
}

#[test]
fn constant_current_against_hand_calculation() {
    // Eq. 6.25: E*/E = (H - a H_p) / (H - H_p).
    let curve = simulate(
        &table_6_3(),
        &no_depth_effect(),
        ConductivityModel::Empirical,
        Circuit::ConstantCurrent,
        &DecayOptions::default(),
    )
    .unwrap();
    for (t, ratio) in [(600.0, 0.8885263676157628), (1800.0, 0.5039457259978595)] {
        assert!(rel(point_at(&curve, t).field_ratio, ratio) < 1e-9);
    }
    // J is held at sigma_gas E = 2e-3 A/m^2.
    assert!(
        curve
            .points
            .iter()
            .all(|p| rel(p.current_density_a_per_m2, 2e-3) < 1e-12)
    );
    // Rap by where H_p = H (1 - 0.8) / (a - 0.8): t = 968.713 s.
    assert!((curve.events.rap_by_s.unwrap() - 968.7127862568861).abs() < 2e-3);
}

#[test]
fn constant_current_fails_exactly_where_the_deposit_carries_the_current() {
    // E* = 0 at H_p = H_total sigma_eff / sigma_gas = 5.937441e-3 m, t = 2542.894 s.
    let curve = simulate(
        &table_6_3(),
        &no_depth_effect(),
        ConductivityModel::Empirical,
        Circuit::ConstantCurrent,
        &DecayOptions::default(),
    )
    .unwrap();
    assert_eq!(curve.events.failure, Some(StopReason::SupplyCannotDriveCurrent));
    let failed = curve.events.failed_s.unwrap();
    assert!((failed - 2542.893761938128).abs() < 2e-3, "{failed}");
    let last = curve.points.last().unwrap();
    assert!(rel(last.deposit_depth_m, 0.005937441422230295) < 1e-6);
    assert!(last.gas_field_v_per_m.abs() < 1e-9 * 1e6 || last.gas_field_v_per_m == 0.0);
    assert_eq!(curve.status(curve.points.len() - 1), "supply-cannot-drive-current");
    assert_eq!(curve.status(0), "ok");
    // The curve stops there and never shows a negative field.
    assert!(curve.points.iter().all(|p| p.gas_field_v_per_m >= 0.0));
    assert!(curve.points.iter().all(|p| p.time_s <= failed));
}

#[test]
fn constant_current_zero_with_the_depth_law_is_the_fixed_point() {
    // With the thesis's depth coefficient sigma_eff depends on H_p; at the
    // failure H_p = H_total sigma_eff(H_p) / sigma_gas still holds.
    let scene = table_6_3();
    let c = Coefficients::thesis();
    let curve = simulate(
        &scene,
        &c,
        ConductivityModel::Modified,
        Circuit::ConstantCurrent,
        &DecayOptions::default(),
    )
    .unwrap();
    let last = curve.points.last().unwrap();
    let fixed_point = scene.gap_m * last.deposit_conductivity_s_per_m / scene.sigma_gas_s_per_m;
    assert!(
        rel(last.deposit_depth_m, fixed_point) < 1e-6,
        "{} vs {fixed_point}",
        last.deposit_depth_m
    );
}

#[test]
fn layered_equals_constant_voltage_without_field_dependence() {
    let scene = table_6_3();
    let c = Coefficients::thesis();
    let options = DecayOptions {
        follow_field: false,
        ..DecayOptions::default()
    };
    for model in ConductivityModel::ALL {
        let layered = simulate(&scene, &c, model, Circuit::Layered, &options).unwrap();
        let voltage = simulate(&scene, &c, model, Circuit::ConstantVoltage, &options).unwrap();
        assert_eq!(layered.points.len(), voltage.points.len());
        for (a, b) in layered.points.iter().zip(&voltage.points) {
            assert!(
                (a.field_ratio - b.field_ratio).abs() < 1e-9,
                "{model} at {} s",
                a.time_s
            );
            assert!(rel(a.deposit_depth_m.max(1e-30), b.deposit_depth_m.max(1e-30)) < 1e-9);
        }
    }
}

#[test]
fn layered_converges_as_the_tolerance_tightens() {
    // Tightening the tolerance 100 times and halving the longest step changes
    // E*/E by less than 1e-6 anywhere, for every model.
    let scene = table_6_3();
    let c = Coefficients::thesis();
    for model in ConductivityModel::ALL {
        let coarse = simulate(&scene, &c, model, Circuit::Layered, &DecayOptions::default()).unwrap();
        let fine_options = DecayOptions {
            tolerance: 1e-12,
            max_step_s: 15.0,
            ..DecayOptions::default()
        };
        let fine = simulate(&scene, &c, model, Circuit::Layered, &fine_options).unwrap();
        assert!(fine.steps > coarse.steps);
        let worst = coarse
            .points
            .iter()
            .zip(&fine.points)
            .map(|(a, b)| (a.field_ratio - b.field_ratio).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "{model}: E*/E changed by {worst:e}");
    }
}

#[test]
fn layered_slices_follow_the_falling_field() {
    // A weaker field packs looser (Eq. 6.8), so the layered deposit grows
    // faster than one formed under the clean-plate field, and it holds a
    // lower field than constant voltage.
    let scene = table_6_3();
    let c = Coefficients::thesis();
    let layered = simulate(
        &scene,
        &c,
        ConductivityModel::Empirical,
        Circuit::Layered,
        &DecayOptions::default(),
    )
    .unwrap();
    let voltage = simulate(
        &scene,
        &c,
        ConductivityModel::Empirical,
        Circuit::ConstantVoltage,
        &DecayOptions::default(),
    )
    .unwrap();
    let (l, v) = (point_at(&layered, 1800.0), point_at(&voltage, 1800.0));
    assert!(l.deposit_depth_m > v.deposit_depth_m);
    assert!(l.field_ratio < 1.0 && l.field_ratio > 0.0);
}

#[test]
fn deposit_reaching_the_gap_stops_the_curve() {
    let mut scene = table_6_3();
    scene.gap_m = 0.002; // 2 mm: H_p = 2 mm at 2e-3 / 2.3349e-6 = 856.6 s
    scene.duration_s = 3600.0;
    let curve = simulate(
        &scene,
        &no_depth_effect(),
        ConductivityModel::Empirical,
        Circuit::ConstantVoltage,
        &DecayOptions::default(),
    )
    .unwrap();
    assert_eq!(curve.events.failure, Some(StopReason::DepositReachedGap));
    assert!((curve.events.failed_s.unwrap() - 0.002 / GROWTH).abs() < 1e-6);
    assert_eq!(curve.status(curve.points.len() - 1), "deposit-reached-gap");
    let layered = simulate(
        &scene,
        &no_depth_effect(),
        ConductivityModel::Empirical,
        Circuit::Layered,
        &DecayOptions::default(),
    )
    .unwrap();
    assert_eq!(layered.events.failure, Some(StopReason::DepositReachedGap));
}

#[test]
fn non_physical_scene_is_an_error_not_a_curve() {
    let mut scene = table_6_3();
    scene.diameter_m = 1e-7;
    scene.field_v_per_m = 1e3;
    let error = simulate(
        &scene,
        &Coefficients::thesis(),
        ConductivityModel::Modified,
        Circuit::ConstantVoltage,
        &DecayOptions::default(),
    )
    .unwrap_err();
    assert!(matches!(error, DecayError::Model(_)), "{error}");
    scene.field_v_per_m = -1.0;
    assert!(matches!(
        simulate(
            &scene,
            &Coefficients::thesis(),
            ConductivityModel::Modified,
            Circuit::ConstantVoltage,
            &DecayOptions::default()
        ),
        Err(DecayError::Scene(_))
    ));
}

#[test]
fn every_circuit_works_with_every_model() {
    let scene = table_6_3();
    let curves = simulate_all(
        &scene,
        &Coefficients::thesis(),
        &ConductivityModel::ALL,
        &Circuit::ALL,
        &DecayOptions::default(),
    )
    .unwrap();
    assert_eq!(curves.len(), 9);
    for curve in &curves {
        assert!(
            curve
                .points
                .iter()
                .all(|p| p.gas_field_v_per_m >= 0.0 && p.gas_field_v_per_m.is_finite())
        );
        assert!((curve.points[0].field_ratio - 1.0).abs() < 1e-12, "clean plate: E* = E");
    }
}
