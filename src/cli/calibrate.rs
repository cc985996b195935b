//! `dustcake calibrate`: refits every Chapter 6 relation to the stored runs
//! and writes the coefficient set, with parity plots.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use serde_json::{Value, json};

use super::Outcome;
use super::analyze::AnalyzeFormat;
use super::write_atomically;
use crate::calibrate::{self, Calibration, FitOptions, FitReport, Observation, Relation, Space};
use crate::model::{self, Coefficients};
use crate::store;

/// Arguments of `dustcake calibrate`.
#[derive(Debug, Clone, Args)]
pub struct CalibrateArgs {
    /// The run store.
    #[arg(long, default_value = "data/runs", value_name = "DIR")]
    pub data: PathBuf,
    /// Write the refitted coefficient set here (only when every fit converged).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Name of the written set (default: the file's stem).
    #[arg(long)]
    pub name: Option<String>,
    /// Draw a parity plot per relation into this folder.
    #[arg(long, value_name = "DIR")]
    pub svg_dir: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = AnalyzeFormat::Table)]
    pub format: AnalyzeFormat,
}

/// Runs left out of calibration: (id, why).
pub type Skipped = Vec<(String, String)>;

/// The usable runs as observations, and the skipped ones with their reasons.
pub fn observations(root: &std::path::Path) -> anyhow::Result<(Vec<Observation>, Skipped)> {
    let listed = store::list(root)?;
    if listed.is_empty() {
        bail!(
            "there are no runs in '{}'; make some with 'dustcake sweep presets/sweeps/calibration.toml'",
            root.display()
        );
    }
    let mut used = Vec::new();
    let mut skipped = Vec::new();
    // The same particles twice (a copied folder) would count one packing twice.
    let mut seen: BTreeMap<String, String> = BTreeMap::new();
    for l in &listed {
        match l.usable() {
            Err(reason) => skipped.push((l.id.clone(), reason)),
            Ok((manifest, measurements)) => {
                let checksum = manifest.files.get(store::PARTICLES).cloned().unwrap_or_default();
                if let Some(first) = seen.get(&checksum) {
                    skipped.push((l.id.clone(), format!("duplicate of run '{first}' (the same particles)")));
                    continue;
                }
                seen.insert(checksum, l.id.clone());
                used.push(Observation::from_measurements(
                    &manifest.id,
                    manifest.diameter_m,
                    manifest.field_v_per_m,
                    measurements,
                ));
            }
        }
    }
    Ok((used, skipped))
}

fn log_space(report: &FitReport) -> bool {
    report.space == Space::Log
}

fn relation_json(relation: Relation, fit: &Result<FitReport, calibrate::CalibrationError>) -> Value {
    match fit {
        Err(e) => json!({"equation": relation.equation(), "converged": false, "error": e.to_string()}),
        Ok(f) => {
            let parameters: serde_json::Map<String, Value> = f
                .parameters
                .iter()
                .map(|p| {
                    (
                        p.name.to_string(),
                        json!({"value": p.value, "standard_error": p.standard_error, "thesis": p.thesis}),
                    )
                })
                .collect();
            json!({
                "equation": f.equation,
                "space": f.space,
                "points": f.points,
                "converged": f.converged,
                "termination": f.termination,
                "starts": f.starts,
                "starts_converged": f.starts_converged,
                "iterations": f.iterations,
                "parameters": parameters,
                "r2": f.metrics.r2,
                "r2_log": f.metrics.r2_log,
                "rmse": f.metrics.rmse,
                "rms_fit_space": f.metrics.rms_fit_space,
                "max_relative_error": f.metrics.max_relative_error,
                "cv_rms_fit_space": f.cv_rms_fit_space,
                "cv_max_relative_error": f.cv_max_relative_error,
                "thesis_r2": f.thesis.r2,
                "thesis_r2_log": f.thesis.r2_log,
                "thesis_rmse": f.thesis.rmse,
                "thesis_max_relative_error": f.thesis.max_relative_error,
                "thesis_reported_r2": f.thesis_reported_r2,
            })
        }
    }
}

fn provenance(
    calibration: &Calibration,
    used: &[Observation],
    root: &std::path::Path,
) -> model::coefficients::Provenance {
    let r2: Vec<String> = calibration
        .fits
        .iter()
        .filter_map(|(r, f)| {
            f.as_ref().ok().map(|f| match f.metrics.r2_log {
                Some(log) => format!("{} ({}) R^2 of logs {log:.4}", r.name(), r.equation()),
                None => format!("{} ({}) R^2 {:.4}", r.name(), r.equation(), f.metrics.r2),
            })
        })
        .collect();
    model::coefficients::Provenance {
        source: format!(
            "dustcake calibrate on {} runs of '{}' (code {})",
            used.len(),
            root.display(),
            store::code_version()
        ),
        date: store::now_rfc3339(),
        fitted_on: format!(
            "runs: {}",
            used.iter().map(|o| o.id.as_str()).collect::<Vec<_>>().join(", ")
        ),
        notes: Some(format!(
            "{}. Eq. 6.14's v is held at the thesis's value (only u^3 v and u^3 w are identifiable).",
            r2.join("; ")
        )),
    }
}

/// Runs `calibrate`.
pub fn run(args: &CalibrateArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let (used, skipped) = observations(&args.data)?;
    if used.is_empty() {
        bail!(
            "none of the {} runs in '{}' can be used: {}",
            skipped.len(),
            args.data.display(),
            skipped
                .iter()
                .map(|(id, why)| format!("{id} ({why})"))
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    let start = Instant::now();
    let thesis = Coefficients::thesis();
    let calibration = calibrate::calibrate(&used, &thesis, &FitOptions::default());
    let seconds = start.elapsed().as_secs_f64();
    let mut set = calibration.coefficients.clone();
    let written = match &args.out {
        None => None,
        Some(path) => {
            if !calibration.all_converged() {
                bail!(
                    "not writing '{}': {}",
                    path.display(),
                    calibration.failures().join("; ")
                );
            }
            set.name = args.name.clone().unwrap_or_else(|| {
                path.file_stem()
                    .map_or("calibrated".to_string(), |s| s.to_string_lossy().to_string())
            });
            set.provenance = provenance(&calibration, &used, &args.data);
            let (d, e): (Vec<f64>, Vec<f64>) = used.iter().map(|o| (o.diameter_m, o.field_v_per_m)).unzip();
            let span = |v: &[f64]| {
                [
                    v.iter().copied().fold(f64::INFINITY, f64::min),
                    v.iter().copied().fold(0.0, f64::max),
                ]
            };
            set.range = model::coefficients::Range {
                diameter_m: span(&d),
                field_v_per_m: span(&e),
            };
            set.validate()
                .context("the refitted coefficients are not a usable set")?;
            let text = format!(
                "# Made by `dustcake calibrate --data {} --out {}`.\n{}",
                args.data.display(),
                path.display(),
                set.to_toml_string()
            );
            write_atomically(path, text.as_bytes())?;
            Some(path.clone())
        }
    };
    let mut plots = Vec::new();
    if let Some(dir) = &args.svg_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create '{}'", dir.display()))?;
        for (relation, fit) in &calibration.fits {
            let Ok(f) = fit else { continue };
            let points: Vec<(f64, f64, f64)> = f.parity.iter().map(|p| (p.1, p.2, p.3)).collect();
            let (r2, r2_thesis, of) = match (f.metrics.r2_log, f.thesis.r2_log) {
                (Some(a), Some(b)) => (a, b, "R^2 of logs"),
                _ => (f.metrics.r2, f.thesis.r2, "R^2"),
            };
            let title = format!(
                "{} {}: {of} {r2:.4} refitted, {r2_thesis:.4} thesis ({} points)",
                f.equation,
                relation.name(),
                f.points
            );
            let svg = crate::plot::parity_svg(&title, relation.quantity(), &points, log_space(f))?;
            let path = dir.join(format!("parity-{}.svg", relation.name()));
            write_atomically(&path, svg.as_bytes())?;
            plots.push(path);
        }
    }
    let grid: Vec<Value> = used
        .iter()
        .map(|o| {
            let eq = model::packing_fraction(o.diameter_m, o.field_v_per_m, &thesis).ok();
            json!({
                "id": o.id,
                "diameter_m": o.diameter_m,
                "field_v_per_m": o.field_v_per_m,
                "packing_fraction": o.packing_fraction,
                "eq_6_8_thesis": eq,
                "relative_error": eq.map(|v| o.packing_fraction / v - 1.0),
            })
        })
        .collect();
    match args.format {
        AnalyzeFormat::Json => {
            let relations: serde_json::Map<String, Value> = calibration
                .fits
                .iter()
                .map(|(r, f)| (r.name().to_string(), relation_json(*r, f)))
                .collect();
            let value = json!({
                "runs_used": used.iter().map(|o| o.id.clone()).collect::<Vec<_>>(),
                "skipped": skipped.iter().map(|(id, why)| json!({"id": id, "reason": why})).collect::<Vec<_>>(),
                "relations": relations,
                "all_converged": calibration.all_converged(),
                "seconds": seconds,
                "coefficients_written": written,
                "plots": plots,
                "packing_fraction_against_eq_6_8": grid,
            });
            serde_json::to_writer_pretty(&mut *out, &value)?;
            writeln!(out)?;
        }
        AnalyzeFormat::Table => {
            writeln!(
                out,
                "{} runs used, {} skipped; every relation refitted in {:.3} s",
                used.len(),
                skipped.len(),
                seconds
            )?;
            for (id, why) in &skipped {
                writeln!(out, "  skipped {id}: {why}")?;
            }
            writeln!(
                out,
                "\n{:<18} {:<9} {:>4} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}  status",
                "relation", "equation", "n", "R2 refit", "R2 thesis", "R2 paper", "rms", "CV rms", "max err"
            )?;
            for (relation, fit) in &calibration.fits {
                match fit {
                    Err(e) => writeln!(
                        out,
                        "{:<18} {:<9} not fitted: {e}",
                        relation.name(),
                        relation.equation()
                    )?,
                    Ok(f) => {
                        let (r2, r2t) = match (f.metrics.r2_log, f.thesis.r2_log) {
                            (Some(a), Some(b)) => (format!("{a:.4}L"), format!("{b:.4}L")),
                            _ => (format!("{:.4}", f.metrics.r2), format!("{:.4}", f.thesis.r2)),
                        };
                        writeln!(
                            out,
                            "{:<18} {:<9} {:>4} {:>9} {:>9} {:>9} {:>9.4} {:>8.4} {:>7.1}%  {}",
                            relation.name(),
                            f.equation,
                            f.points,
                            r2,
                            r2t,
                            f.thesis_reported_r2.map_or("-".to_string(), |v| format!("{v:.4}")),
                            f.metrics.rms_fit_space,
                            f.cv_rms_fit_space,
                            100.0 * f.metrics.max_relative_error,
                            if f.converged {
                                format!("converged ({}/{} starts)", f.starts_converged, f.starts)
                            } else {
                                format!("NOT CONVERGED: {}", f.termination)
                            }
                        )?;
                    }
                }
            }
            writeln!(
                out,
                "(R2 with L: of the logarithms, the fit's space; rms and CV rms: residuals in the fit's space, in-sample and leave-one-run-out)"
            )?;
            writeln!(out, "\nparameters (value +- standard error; thesis value):")?;
            for (relation, fit) in &calibration.fits {
                if let Ok(f) = fit {
                    let text: Vec<String> = f
                        .parameters
                        .iter()
                        .map(|p| {
                            format!(
                                "{} = {:.5e} +- {:.2e} ({:.4e})",
                                p.name, p.value, p.standard_error, p.thesis
                            )
                        })
                        .collect();
                    writeln!(out, "  {:<18} {}", relation.name(), text.join(", "))?;
                }
            }
            writeln!(out, "\npacking fraction against Eq. 6.8 with the thesis coefficients:")?;
            for g in &grid {
                writeln!(
                    out,
                    "  {:<32} {:.4} vs {}",
                    g["id"].as_str().unwrap_or_default(),
                    g["packing_fraction"].as_f64().unwrap_or(f64::NAN),
                    match (g["eq_6_8_thesis"].as_f64(), g["relative_error"].as_f64()) {
                        (Some(v), Some(e)) => format!("{v:.4} ({:+.1} %)", 100.0 * e),
                        _ => "- (Eq. 6.8 is non-physical here)".to_string(),
                    }
                )?;
            }
            if let Some(path) = &written {
                writeln!(out, "\nwrote {}", path.display())?;
            }
            for p in &plots {
                writeln!(out, "wrote {}", p.display())?;
            }
        }
    }
    Ok(if calibration.all_converged() {
        Outcome::Complete
    } else {
        Outcome::Partial
    })
}
