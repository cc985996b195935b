//! A sweep preset: a grid of DEM scenes (diameters times fields, each at
//! some seeds) and extra points at other seeds, all from one base scene.
//! Pure: TOML text in, the planned runs (id and scene) out.

use serde::Deserialize;

use crate::dem::{DemScene, SizeDistribution};
use crate::units;

/// An extra point of a sweep.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExtraPoint {
    diameter: String,
    field: String,
    seed: u64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: String,
    #[serde(default)]
    description: String,
    diameters: Vec<String>,
    fields: Vec<String>,
    #[serde(default = "default_seeds")]
    seeds: Vec<u64>,
    #[serde(default)]
    extra: Vec<ExtraPoint>,
    #[serde(default)]
    scene: toml::Table,
}

fn default_seeds() -> Vec<u64> {
    vec![1]
}

/// One planned run.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedRun {
    /// Its id in the store.
    pub id: String,
    /// Its scene.
    pub scene: DemScene,
}

/// A parsed sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// The sweep's name (the prefix of its run ids).
    pub name: String,
    /// What it is for.
    pub description: String,
    /// The runs, cheapest first (the steps a run needs scale as 1/E).
    pub runs: Vec<PlannedRun>,
}

/// Why a sweep preset is not usable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// TOML that does not parse, or unknown keys.
    #[error("not a valid sweep preset: {0}")]
    Parse(String),
    /// A value with a bad unit or out of range.
    #[error("sweep preset: {0}")]
    Value(String),
    /// The base scene is not a valid DEM scene.
    #[error("the sweep's [scene] is not a valid DEM scene: {0}")]
    Scene(String),
    /// Two points give the same run.
    #[error("the sweep names run '{0}' twice")]
    Duplicate(String),
}

/// The id part of a length: micrometres without trailing zeros ("2.5um").
fn diameter_tag(d: f64) -> String {
    format!("{}um", format_number(d * 1e6))
}

/// The id part of a field: "1e5", "5e4".
fn field_tag(e: f64) -> String {
    format!("{e:e}").replace("e0", "")
}

fn format_number(v: f64) -> String {
    let rounded = (v * 1e6).round() / 1e6;
    let text = format!("{rounded}");
    text.replace('.', "p")
}

/// The run id of a sweep point.
pub fn run_id(sweep: &str, diameter_m: f64, field_v_per_m: f64, seed: u64) -> String {
    format!(
        "{sweep}-d{}-E{}-s{seed}",
        diameter_tag(diameter_m),
        field_tag(field_v_per_m)
    )
}

/// Parses a sweep preset and plans its runs.
pub fn parse(text: &str) -> Result<Sweep, SweepError> {
    let file: SweepFile = toml::from_str(text)
        .map_err(|e| SweepError::Parse(crate::model::coefficients::toml_error_sentence(&e, text)))?;
    if !crate::store::valid_id(&file.name) {
        return Err(SweepError::Value(format!(
            "name '{}' must be letters, digits, '-', '_' and '.'",
            file.name
        )));
    }
    let base_text = toml::to_string(&file.scene).map_err(|e| SweepError::Scene(e.to_string()))?;
    let base = DemScene::from_toml_str(&base_text).map_err(|e| SweepError::Scene(e.to_string()))?;
    let length = |t: &str| units::parse_positive(t, units::LENGTH).map_err(|e| SweepError::Value(e.to_string()));
    let field = |t: &str| units::parse_positive(t, units::FIELD).map_err(|e| SweepError::Value(e.to_string()));
    let mut points = Vec::new();
    for d in &file.diameters {
        for e in &file.fields {
            for &seed in &file.seeds {
                points.push((length(d)?, field(e)?, seed));
            }
        }
    }
    let grid = points.len();
    for x in &file.extra {
        points.push((length(&x.diameter)?, field(&x.field)?, x.seed));
    }
    if points.is_empty() {
        return Err(SweepError::Value(
            "it has no points: give diameters and fields".to_string(),
        ));
    }
    let mut runs = Vec::new();
    for &(d, e, seed) in &points {
        let mut scene = base.clone();
        scene.sizes = match base.sizes {
            SizeDistribution::Monodisperse { .. } => SizeDistribution::Monodisperse { diameter_m: d },
            SizeDistribution::LogNormal { geometric_std, .. } => SizeDistribution::LogNormal {
                median_m: d,
                geometric_std,
            },
        };
        scene.field.field_v_per_m = e;
        scene.seed = seed;
        let id = run_id(&file.name, d, e, seed);
        scene.name = id.clone();
        if runs.iter().any(|r: &PlannedRun| r.id == id) {
            return Err(SweepError::Duplicate(id));
        }
        scene.validate().map_err(|e| SweepError::Scene(e.to_string()))?;
        runs.push(PlannedRun { id, scene });
    }
    // Grid first, strongest field first (fewest steps), then the extra points.
    let (mut main, mut extra): (Vec<_>, Vec<_>) = runs.into_iter().enumerate().partition(|(k, _)| *k < grid);
    let key = |r: &PlannedRun| (-r.scene.field.field_v_per_m, r.scene.sizes.median_m());
    main.sort_by(|a, b| key(&a.1).partial_cmp(&key(&b.1)).unwrap_or(std::cmp::Ordering::Equal));
    extra.sort_by(|a, b| key(&a.1).partial_cmp(&key(&b.1)).unwrap_or(std::cmp::Ordering::Equal));
    Ok(Sweep {
        name: file.name,
        description: file.description,
        runs: main.into_iter().chain(extra).map(|(_, r)| r).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"
name = "t"
diameters = ["1um", "10um"]
fields = ["1e5V/m", "1e6V/m"]
extra = [{ diameter = "10um", field = "1e5V/m", seed = 2 }]
[scene]
particles = 50
[scene.run]
settle_speed_fraction = 1e-2
"#;

    #[test]
    fn a_grid_plans_every_point_strongest_field_first_then_the_extra_seeds() {
        let sweep = parse(SMALL).expect("parses");
        let ids: Vec<&str> = sweep.runs.iter().map(|r| r.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "t-d1um-E1e6-s1",
                "t-d10um-E1e6-s1",
                "t-d1um-E1e5-s1",
                "t-d10um-E1e5-s1",
                "t-d10um-E1e5-s2"
            ]
        );
        let last = &sweep.runs[4].scene;
        assert_eq!(last.seed, 2);
        assert_eq!(last.particles, 50);
        assert!((last.run.settle_speed_fraction - 1e-2).abs() < 1e-15);
        assert!((last.sizes.median_m() - 1e-5).abs() < 1e-18);
    }

    #[test]
    fn ids_read_as_the_point() {
        assert_eq!(run_id("c", 2e-6, 5e4, 1), "c-d2um-E5e4-s1");
        assert_eq!(run_id("c", 2.5e-6, 1e6, 3), "c-d2p5um-E1e6-s3");
    }

    #[test]
    fn bad_presets_are_refused_with_the_reason() {
        let cases = [
            (SMALL.replace("\"1um\"", "\"1kV\""), "length"),
            (SMALL.replace("particles = 50", "particles = 0"), "particles"),
            (SMALL.replace("seed = 2", "seed = 1"), "twice"),
            (SMALL.replace("name = \"t\"", "name = \"a/b\""), "name"),
            (format!("{SMALL}\nbogus = 1"), "bogus"),
        ];
        for (text, needle) in cases {
            let error = parse(&text).expect_err(needle).to_string();
            assert!(error.contains(needle), "{error}");
        }
    }
}
