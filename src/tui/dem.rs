//! A DEM run started from the TUI: the "measurement" of the scene's point
//! (d, E) that the reduced models of the predictions panel stand on, run in
//! the background while the engineer goes on exploring, and its packing
//! fraction and coordination set beside Eqs. 6.8 and 6.9.
//!
//! The state and its lines for the jobs panel live here, pure; the event
//! loop (`super::run_dem_job`) runs the simulation and stores the run.

use std::path::PathBuf;

use crate::cli::dem::{RunPhase, rounded_up, run_fraction, run_phase, wall_left_to_cap_s};
use crate::dem::{DemScene, Progress, SizeDistribution};
use crate::model::{self, Coefficients};
use crate::units::{self, LENGTH_DISPLAY, Pretty};

/// Where the TUI stores its runs, under the folder it was started in
/// (`dustcake runs list --data dem-runs` lists them).
pub const RUNS_FOLDER: &str = "dem-runs";

/// The DEM scene that measures the point (d, E): the thesis's scene
/// (Tables 3.2 and 6.1, N = 3500, box 15 d), the calibration runs' scene,
/// with the TUI's diameter and field. The reduced models depend on d and E
/// alone, so the rest of the TUI's scene (conductivities, rate, gap) does
/// not enter.
pub fn scene_for(diameter_m: f64, field_v_per_m: f64) -> DemScene {
    let mut scene = DemScene {
        name: "tui".to_string(),
        sizes: SizeDistribution::Monodisperse { diameter_m },
        ..DemScene::default()
    };
    scene.field.field_v_per_m = field_v_per_m;
    scene
}

/// How far a settled DEM point may lie from Eqs. 6.8 and 6.9 before the
/// panel says the models are off there: the aim for the DEM, 15 %.
pub const MODEL_AIM: f64 = 0.15;

/// A run under way.
#[derive(Debug, Clone, PartialEq)]
pub struct DemRunning {
    /// The diameter measured [m].
    pub diameter_m: f64,
    /// The field measured [V/m].
    pub field_v_per_m: f64,
    /// Particles in the run.
    pub particles: usize,
    /// The latest report, and the wall time when it came [s].
    pub progress: Option<(Progress, f64)>,
    /// Whether the run has been settling (it stays so if a particle
    /// bounces free again; see [`run_phase`]).
    pub settling: bool,
    /// Cancel asked for.
    pub cancelling: bool,
}

/// How a run ended, as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct DemOutcome {
    /// The diameter measured [m].
    pub diameter_m: f64,
    /// The field measured [V/m].
    pub field_v_per_m: f64,
    /// Particles in the run.
    pub particles: usize,
    /// settled, not-settled, cancelled or failed.
    pub status: String,
    /// Why it failed or did not settle, in a sentence.
    pub reason: Option<String>,
    /// Steps run.
    pub steps: u64,
    /// Wall time of the stepping [s].
    pub wall_s: f64,
    /// Particle-steps per second of wall time: the run's cost.
    pub particle_steps_per_second: f64,
    /// Worker threads.
    pub threads: usize,
    /// Core packing fraction and mean coordination, when measured.
    pub measured: Option<(f64, f64)>,
    /// Why there are no measurements.
    pub measurement_error: Option<String>,
    /// The run's folder.
    pub folder: PathBuf,
}

/// The TUI's DEM job.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum DemJob {
    /// None started.
    #[default]
    Idle,
    /// Under way.
    Running(DemRunning),
    /// Ended and stored (whatever its status).
    Ended(DemOutcome),
    /// Could not start, run or be stored.
    Failed(String),
}

impl DemJob {
    /// Whether a run is under way.
    pub fn is_running(&self) -> bool {
        matches!(self, DemJob::Running(_))
    }
}

/// Whether a run is settling after report `p`, given whether it was.
pub fn is_settling(p: &Progress, was_settling: bool) -> bool {
    run_phase(p, was_settling) == RunPhase::Settling
}

/// `value` against `model` in per cent, signed.
fn deviation(value: f64, model: f64) -> String {
    format!("{:+.1} %", 100.0 * (value / model - 1.0))
}

/// The point's header: "DEM 10 µm, 10 kV/cm".
fn header(diameter_m: f64, field_v_per_m: f64) -> String {
    format!(
        "DEM {}, {}",
        Pretty(diameter_m, LENGTH_DISPLAY),
        Pretty(field_v_per_m, units::FIELD_DISPLAY)
    )
}

/// A speed in two figures: plain from 0.01 m/s up to 100 m/s
/// ("2.21 m/s"), else in powers of ten ("3.2e-5 m/s").
fn speed(v_m_per_s: f64) -> String {
    if (0.01..100.0).contains(&v_m_per_s) {
        format!("{v_m_per_s:.2} m/s")
    } else {
        format!("{v_m_per_s:.1e} m/s")
    }
}

/// Minutes and seconds of wall time: "1:05".
fn clock(seconds: f64) -> String {
    let whole = seconds.max(0.0) as u64;
    format!("{}:{:02}", whole / 60, whole % 60)
}

/// The jobs panel's lines, short enough for its 32 columns at the
/// smallest screen (longer ones wrap). A run shows its phase and what it waits for; an
/// ended run shows what it measured beside the reduced models (Eq. 6.8 at
/// its d and E, Eq. 6.9 at the measured packing fraction, the pairing of
/// data/validation), its cost, and where it is stored.
pub fn lines(job: &DemJob, coefficients: &Coefficients) -> Vec<String> {
    match job {
        DemJob::Idle => vec![
            "no DEM run yet".to_string(),
            "d measures this d and E with the DEM (N 3500; seconds to minutes)".to_string(),
        ],
        DemJob::Failed(message) => vec![format!("DEM run failed: {message}")],
        DemJob::Running(run) => running_lines(run),
        DemJob::Ended(outcome) => ended_lines(outcome, coefficients),
    }
}

fn running_lines(run: &DemRunning) -> Vec<String> {
    let mut lines = vec![format!(
        "{}, N {}",
        header(run.diameter_m, run.field_v_per_m),
        run.particles
    )];
    match &run.progress {
        None => lines.push("starting".to_string()),
        Some((p, elapsed_s)) => {
            let phase = run_phase(p, run.settling);
            if phase == RunPhase::Falling {
                // The ETA of the fall at the pace so far, as the CLI's bar
                // has it: the expected time says when the cloud should be
                // down, not when the packing will be still.
                let fraction = run_fraction(p, phase);
                let eta = if fraction > 0.0 {
                    format!(", ~{} left", clock(elapsed_s * (1.0 - fraction) / fraction))
                } else {
                    String::new()
                };
                lines.push(format!("falling {:.0} %, {}{eta}", 100.0 * fraction, clock(*elapsed_s)));
                lines.push(format!(
                    "{}/{} down, v_max {}",
                    p.deposited,
                    p.particles,
                    speed(p.max_speed_m_per_s)
                ));
            } else {
                let left_s = wall_left_to_cap_s(p, *elapsed_s);
                let label = if p.deposited < p.particles {
                    format!("coming down ({}/{})", p.deposited, p.particles)
                } else {
                    "settling".to_string()
                };
                lines.push(format!("{label}, {}, ≤ {} left", clock(*elapsed_s), rounded_up(left_s)));
                lines.push(format!(
                    "v_max {} (calm < {:.1e})",
                    speed(p.max_speed_m_per_s),
                    p.settle_speed_m_per_s
                ));
                lines.push(format!("calm {}/{} steps", p.calm_steps, p.settle_steps));
            }
        }
    }
    lines.push(if run.cancelling {
        "cancelling: the packing is stored as it stands".to_string()
    } else {
        "x cancels (packing is kept)".to_string()
    });
    lines
}

fn ended_lines(outcome: &DemOutcome, coefficients: &Coefficients) -> Vec<String> {
    let mut lines = vec![format!(
        "{}: {}",
        header(outcome.diameter_m, outcome.field_v_per_m),
        outcome.status
    )];
    if let Some(reason) = &outcome.reason {
        lines.push(reason.clone());
    }
    match outcome.measured {
        Some((packing_fraction, coordination)) => {
            // Only a settled packing is the packing the scene forms.
            if outcome.status != "settled" {
                lines.push("as it stood, not settled:".to_string());
            }
            let packing_model = model::packing_fraction(outcome.diameter_m, outcome.field_v_per_m, coefficients);
            let coordination_model = model::coordination_number(packing_fraction, coefficients);
            lines.push(match &packing_model {
                Ok(model) => format!(
                    "ρ {packing_fraction:.4} (Eq 6.8 {model:.4} {})",
                    deviation(packing_fraction, *model)
                ),
                Err(e) => format!("ρ {packing_fraction:.4}; Eq 6.8: {e}"),
            });
            lines.push(match &coordination_model {
                Ok(model) => format!(
                    "z {coordination:.3} (Eq 6.9 {model:.3} {})",
                    deviation(coordination, *model)
                ),
                Err(e) => format!("z {coordination:.3}; Eq 6.9: {e}"),
            });
            // The DEM's own aim against Eq. 6.8 is +-15 % (the thesis's DEM
            // lies within 10 %): beyond it, the reduced models' answers at
            // this point deserve less trust (data/validation/README.md).
            let beyond = |measured: f64, model: &Result<f64, model::ModelError>| {
                model.as_ref().is_ok_and(|m| (measured / m - 1.0).abs() > MODEL_AIM)
            };
            if outcome.status == "settled"
                && (beyond(packing_fraction, &packing_model) || beyond(coordination, &coordination_model))
            {
                lines.push(format!("models off > {:.0} % at this point", 100.0 * MODEL_AIM));
            }
        }
        None => lines.push(format!(
            "no measurements: {}",
            outcome.measurement_error.as_deref().unwrap_or("none were made")
        )),
    }
    // The cost: the run's size and wall time (run.toml has the rest).
    lines.push(format!(
        "N {}, {} steps in {}",
        outcome.particles,
        outcome.steps,
        clock(outcome.wall_s)
    ));
    lines.push(format!("in {}", outcome.folder.display()));
    lines
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::cli::dem::tests::report;

    /// A settled run at (10 um, 1e6 V/m) with the numbers of
    /// data/validation/dem-validation.md (the TUI's other tests use it).
    pub(in crate::tui) fn settled_outcome() -> DemOutcome {
        DemOutcome {
            diameter_m: 1e-5,
            field_v_per_m: 1e6,
            particles: 3500,
            status: "settled".to_string(),
            reason: None,
            steps: 17005,
            wall_s: 65.0,
            particle_steps_per_second: 1.2e7,
            threads: 2,
            measured: Some((0.5974, 5.548)),
            measurement_error: None,
            folder: PathBuf::from("dem-runs/tui-d10um-E1e6-s1"),
        }
    }

    fn running(progress: Option<(Progress, f64)>, settling: bool) -> DemJob {
        DemJob::Running(DemRunning {
            diameter_m: 1e-5,
            field_v_per_m: 1e6,
            particles: 3500,
            progress,
            settling,
            cancelling: false,
        })
    }

    #[test]
    fn the_scene_is_the_thesis_scene_at_the_point_asked_for() {
        let scene = scene_for(2e-6, 3e5);
        assert_eq!(scene.sizes.median_m().to_bits(), 2e-6f64.to_bits());
        assert_eq!(scene.field.field_v_per_m.to_bits(), 3e5f64.to_bits());
        // Everything else as the calibration runs had it.
        let default = DemScene::default();
        assert_eq!(scene.particles, default.particles);
        assert_eq!(scene.material, default.material);
        assert_eq!(scene.run, default.run);
        assert!(scene.validate().is_ok());
    }

    #[test]
    fn a_falling_run_shows_its_share_of_the_expected_time_and_a_settling_one_what_it_waits_for() {
        let falling = lines(
            &running(Some((report(1200, 0.4), 10.0)), false),
            &Coefficients::thesis(),
        );
        assert_eq!(
            falling,
            [
                "DEM 10 µm, 10 kV/cm, N 3500",
                "falling 40 %, 0:10, ~0:15 left",
                "1200/3500 down, v_max 3.2e-5 m/s",
                "x cancels (packing is kept)",
            ]
        );
        // All down: 0.01 s simulated in 10 s, so the 0.30 s left to the cap
        // take at most 300 s.
        let settling = lines(
            &running(Some((report(3500, 0.4), 10.0)), false),
            &Coefficients::thesis(),
        );
        assert_eq!(
            settling[1..],
            [
                "settling, 0:10, ≤ 5.0 min left",
                "v_max 3.2e-5 m/s (calm < 8.0e-6)",
                "calm 120/2000 steps",
                "x cancels (packing is kept)",
            ]
        );
        let fast = Progress {
            max_speed_m_per_s: 2.213,
            ..report(1200, 0.4)
        };
        assert_eq!(
            lines(&running(Some((fast, 10.0)), false), &Coefficients::thesis())[2],
            "1200/3500 down, v_max 2.21 m/s"
        );
        // Once settling, a particle that bounces free does not send it back.
        let loose = lines(&running(Some((report(3499, 0.4), 10.0)), true), &Coefficients::thesis());
        assert!(loose[1].starts_with("coming down (3499/3500), "), "{}", loose[1]);
    }

    #[test]
    fn an_ended_run_sets_its_measurement_beside_the_reduced_models() {
        // Eq. 6.8 at (10 um, 1e6 V/m) is 0.5830 and Eq. 6.9 at 0.5974 is
        // 5.575 with the thesis coefficients (data/validation/dem-validation.md).
        let outcome = settled_outcome();
        let text = lines(&DemJob::Ended(outcome.clone()), &Coefficients::thesis());
        assert_eq!(
            text,
            [
                "DEM 10 µm, 10 kV/cm: settled",
                "ρ 0.5974 (Eq 6.8 0.5830 +2.5 %)",
                "z 5.548 (Eq 6.9 5.575 -0.5 %)",
                "N 3500, 17005 steps in 1:05",
                "in dem-runs/tui-d10um-E1e6-s1",
            ]
        );
        // (1 um, 1e5 V/m), the default scene's worst but one (-30.2 % against
        // Eq. 6.8, data/validation/dem-validation.md), says the models are off.
        let off = DemOutcome {
            diameter_m: 1e-6,
            field_v_per_m: 1e5,
            measured: Some((0.2415, 2.315)),
            ..outcome.clone()
        };
        let text = lines(&DemJob::Ended(off), &Coefficients::thesis());
        assert_eq!(text[1], "ρ 0.2415 (Eq 6.8 0.3458 -30.2 %)");
        assert_eq!(text[3], "models off > 15 % at this point");
        // A cancelled run says so, and why it has no numbers.
        let cancelled = DemOutcome {
            status: "cancelled".to_string(),
            measured: None,
            measurement_error: Some("the run is cancelled".to_string()),
            ..outcome
        };
        let text = lines(&DemJob::Ended(cancelled), &Coefficients::thesis());
        assert_eq!(text[0], "DEM 10 µm, 10 kV/cm: cancelled");
        assert_eq!(text[1], "no measurements: the run is cancelled");
    }
}
