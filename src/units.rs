//! Parsing and printing physical quantities at the edges of dustcake.
//!
//! Everything inside the library is SI (metres, V/m, S/m, seconds). Users type
//! values with units (`10um`, `10µm`, `10kV/cm`, `1e-7S/m`, `5min`) and read
//! them back with units; this module is the only place that converts. A bare
//! number is taken as SI.
//!
//! Sweeps are a comma list (`1um,10um,100um`) or a logarithmic range with a
//! point count (`1e4..1e6:5`, both ends included).

use std::fmt;

/// The factor from a unit to SI, kept as a multiplier or a divisor so that
/// decimal prefixes convert with a single correctly rounded operation
/// (`10um` is exactly the double nearest 1e-5, which `10 * 1e-6` is not).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// SI value = value * factor.
    Times(f64),
    /// SI value = value / divisor.
    Per(f64),
}

impl Scale {
    fn apply(self, value: f64) -> f64 {
        match self {
            Scale::Times(factor) => value * factor,
            Scale::Per(divisor) => value / divisor,
        }
    }
}

/// What physical quantity a text is expected to hold, with the units it may
/// carry and their factor to SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kind {
    /// The quantity's name in an error sentence ("length", "electric field").
    pub name: &'static str,
    /// The SI unit the library uses.
    pub si_unit: &'static str,
    /// Accepted unit spellings and their scale to the SI unit.
    pub units: &'static [(&'static str, Scale)],
    /// An example a user could type, shown in errors.
    pub example: &'static str,
}

/// Lengths: diameters, depths, gaps.
pub const LENGTH: Kind = Kind {
    name: "length",
    si_unit: "m",
    units: &[
        ("m", Scale::Times(1.0)),
        ("cm", Scale::Per(1e2)),
        ("mm", Scale::Per(1e3)),
        ("um", Scale::Per(1e6)),
        ("µm", Scale::Per(1e6)), // U+00B5 MICRO SIGN
        ("μm", Scale::Per(1e6)), // U+03BC GREEK SMALL LETTER MU
        ("micron", Scale::Per(1e6)),
        ("nm", Scale::Per(1e9)),
    ],
    example: "10um",
};

/// Electric field strength.
pub const FIELD: Kind = Kind {
    name: "electric field",
    si_unit: "V/m",
    units: &[
        ("V/m", Scale::Times(1.0)),
        ("kV/m", Scale::Times(1e3)),
        ("MV/m", Scale::Times(1e6)),
        ("V/cm", Scale::Times(1e2)),
        ("kV/cm", Scale::Times(1e5)),
        ("V/mm", Scale::Times(1e3)),
        ("kV/mm", Scale::Times(1e6)),
    ],
    example: "1e6V/m",
};

/// Electrical conductivity.
pub const CONDUCTIVITY: Kind = Kind {
    name: "conductivity",
    si_unit: "S/m",
    units: &[
        ("S/m", Scale::Times(1.0)),
        ("mS/m", Scale::Per(1e3)),
        ("uS/m", Scale::Per(1e6)),
        ("µS/m", Scale::Per(1e6)),
        ("μS/m", Scale::Per(1e6)),
        ("nS/m", Scale::Per(1e9)),
        ("pS/m", Scale::Per(1e12)),
        ("S/cm", Scale::Times(1e2)),
    ],
    example: "1e-7S/m",
};

/// Durations.
pub const TIME: Kind = Kind {
    name: "time",
    si_unit: "s",
    units: &[
        ("s", Scale::Times(1.0)),
        ("ms", Scale::Per(1e3)),
        ("min", Scale::Times(60.0)),
        ("h", Scale::Times(3600.0)),
    ],
    example: "60min",
};

/// Mass density.
pub const DENSITY: Kind = Kind {
    name: "density",
    si_unit: "kg/m3",
    units: &[
        ("kg/m3", Scale::Times(1.0)),
        ("kg/m^3", Scale::Times(1.0)),
        ("g/cm3", Scale::Times(1e3)),
        ("g/cm^3", Scale::Times(1e3)),
    ],
    example: "2500kg/m3",
};

/// Deposition rate as a particle flux onto the plate, SI per m^2 per s.
/// Table 6.3 quotes 1.56e7 particles/cm^2/min.
pub const PARTICLE_RATE: Kind = Kind {
    name: "particle deposition rate",
    si_unit: "1/(m2 s)",
    units: &[
        ("/m2/s", Scale::Times(1.0)),
        ("/cm2/min", Scale::Times(1e4 / 60.0)),
        ("/cm2/s", Scale::Times(1e4)),
        ("/m2/min", Scale::Per(60.0)),
        ("particles/cm2/min", Scale::Times(1e4 / 60.0)),
        ("particles/m2/s", Scale::Times(1.0)),
    ],
    example: "1.56e7/cm2/min",
};

/// Deposition rate as a mass flux onto the plate, kg per m^2 per s.
pub const MASS_RATE: Kind = Kind {
    name: "mass deposition rate",
    si_unit: "kg/(m2 s)",
    units: &[
        ("kg/m2/s", Scale::Times(1.0)),
        ("g/m2/s", Scale::Per(1e3)),
        ("g/m2/min", Scale::Per(6e4)),
        ("kg/m2/h", Scale::Per(3600.0)),
        ("mg/cm2/min", Scale::Per(6e3)),
    ],
    example: "1g/m2/s",
};

/// Dimensionless numbers (fractions, ratios).
pub const RATIO: Kind = Kind {
    name: "dimensionless number",
    si_unit: "",
    units: &[("", Scale::Times(1.0)), ("%", Scale::Per(1e2))],
    example: "0.8",
};

/// Why a text is not a quantity of the expected kind.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UnitError {
    /// Nothing was given.
    #[error("an empty value was given; expected a number with a unit, such as {example} ({kind})")]
    Empty {
        /// Expected quantity.
        kind: &'static str,
        /// Example of a valid value.
        example: &'static str,
    },
    /// The leading number does not parse.
    #[error("'{input}' does not start with a number; expected a number with a unit, such as {example} ({kind})")]
    MalformedNumber {
        /// The text as typed.
        input: String,
        /// Expected quantity.
        kind: &'static str,
        /// Example of a valid value.
        example: &'static str,
    },
    /// The unit is not one this kind accepts.
    #[error("unknown unit '{unit}' in '{input}' ({kind}); expected one of {expected}")]
    UnknownUnit {
        /// The text as typed.
        input: String,
        /// The unit part.
        unit: String,
        /// Expected quantity.
        kind: &'static str,
        /// The accepted units, comma separated.
        expected: String,
    },
    /// Zero, negative, infinite or NaN where a positive value is needed.
    #[error("'{input}' is {value} {si_unit}, but this {kind} must be positive and finite")]
    NotPositive {
        /// The text as typed.
        input: String,
        /// The value in SI.
        value: f64,
        /// The SI unit.
        si_unit: &'static str,
        /// Expected quantity.
        kind: &'static str,
    },
    /// A sweep that does not have the list or range form.
    #[error("'{input}' is not a sweep: {reason}")]
    MalformedSweep {
        /// The text as typed.
        input: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// Splits `text` into its leading floating-point number and the rest.
///
/// The number is an optional sign, digits with at most one point, and an
/// optional exponent (`e` or `E` followed by digits): `1e6V/m` splits into
/// `1e6` and `V/m`, while `5min` keeps `min` whole because `m` is no exponent.
fn split_number(text: &str) -> (&str, &str) {
    let bytes = text.as_bytes();
    let mut end = 0;
    if end < bytes.len() && (bytes[end] == b'+' || bytes[end] == b'-') {
        end += 1;
    }
    while end < bytes.len() && (bytes[end].is_ascii_digit() || bytes[end] == b'.') {
        end += 1;
    }
    if end < bytes.len() && (bytes[end] == b'e' || bytes[end] == b'E') {
        let mut exp = end + 1;
        if exp < bytes.len() && (bytes[exp] == b'+' || bytes[exp] == b'-') {
            exp += 1;
        }
        if exp < bytes.len() && bytes[exp].is_ascii_digit() {
            while exp < bytes.len() && bytes[exp].is_ascii_digit() {
                exp += 1;
            }
            end = exp;
        }
    }
    (&text[..end], &text[end..])
}

/// Parses a number with an optional unit of `kind` into SI. Any sign is
/// accepted; see [`parse_positive`] for the usual case.
///
/// ```
/// use dustcake::units::{parse, FIELD};
/// assert_eq!(parse("10kV/cm", FIELD).unwrap(), 1e6);
/// ```
pub fn parse(input: &str, kind: Kind) -> Result<f64, UnitError> {
    let text = input.trim();
    if text.is_empty() {
        return Err(UnitError::Empty {
            kind: kind.name,
            example: kind.example,
        });
    }
    let (number, unit) = split_number(text);
    let value: f64 = number.parse().map_err(|_| UnitError::MalformedNumber {
        input: input.to_string(),
        kind: kind.name,
        example: kind.example,
    })?;
    let unit = unit.trim();
    if unit.is_empty() {
        return Ok(value);
    }
    kind.units
        .iter()
        .find(|(name, _)| *name == unit)
        .map(|(_, scale)| scale.apply(value))
        .ok_or_else(|| UnitError::UnknownUnit {
            input: input.to_string(),
            unit: unit.to_string(),
            kind: kind.name,
            expected: expected_units(kind),
        })
}

fn expected_units(kind: Kind) -> String {
    kind.units
        .iter()
        .map(|(name, _)| if name.is_empty() { "none" } else { name })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Parses a strictly positive, finite quantity into SI.
pub fn parse_positive(input: &str, kind: Kind) -> Result<f64, UnitError> {
    let value = parse(input, kind)?;
    check_positive(input, value, kind)
}

fn check_positive(input: &str, value: f64, kind: Kind) -> Result<f64, UnitError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(UnitError::NotPositive {
            input: input.trim().to_string(),
            value,
            si_unit: kind.si_unit,
            kind: kind.name,
        })
    }
}

/// The largest number of points one sweep may hold: larger grids are almost
/// always a typo and would exhaust memory before printing anything.
pub const MAX_SWEEP_POINTS: usize = 10_000_000;

/// Parses a sweep of positive quantities: a single value, a comma list
/// (`1um,10um,100um`), or a logarithmic range `START..END:COUNT` with both
/// ends included. If only the end of a range carries a unit, the start takes
/// the same unit (`1..100um:3` is 1, 10 and 100 µm).
///
/// ```
/// use dustcake::units::{parse_sweep, FIELD};
/// let fields = parse_sweep("1e4..1e6:3", FIELD).unwrap();
/// assert_eq!(fields.len(), 3);
/// assert!((fields[1] - 1e5).abs() < 1e-6);
/// ```
pub fn parse_sweep(input: &str, kind: Kind) -> Result<Vec<f64>, UnitError> {
    let text = input.trim();
    if let Some((range, count)) = text.split_once("..") {
        let (end, count) = count.rsplit_once(':').ok_or_else(|| UnitError::MalformedSweep {
            input: input.to_string(),
            reason: "a range needs a point count, as in 1e4..1e6:5".to_string(),
        })?;
        let count: usize = count.trim().parse().map_err(|_| UnitError::MalformedSweep {
            input: input.to_string(),
            reason: format!("the point count '{count}' is not a whole number"),
        })?;
        if !(2..=MAX_SWEEP_POINTS).contains(&count) {
            return Err(UnitError::MalformedSweep {
                input: input.to_string(),
                reason: format!("the point count must be between 2 and {MAX_SWEEP_POINTS}, got {count}"),
            });
        }
        let end_value = parse_positive(end, kind)?;
        let (start_number, start_unit) = split_number(range.trim());
        let start_value = if start_unit.trim().is_empty() {
            // Borrow the end's unit for a bare start: `1..100um:3`.
            let (_, end_unit) = split_number(end.trim());
            parse_positive(&format!("{start_number}{end_unit}"), kind)?
        } else {
            parse_positive(range, kind)?
        };
        return Ok(log_space(start_value, end_value, count));
    }
    let values = text
        .split(',')
        .map(|item| parse_positive(item, kind))
        .collect::<Result<Vec<_>, _>>()?;
    if values.len() > MAX_SWEEP_POINTS {
        return Err(UnitError::MalformedSweep {
            input: format!("{} items", values.len()),
            reason: format!("a list may hold at most {MAX_SWEEP_POINTS} values"),
        });
    }
    Ok(values)
}

/// `count` logarithmically spaced values from `start` to `end`, both included
/// exactly.
pub fn log_space(start: f64, end: f64, count: usize) -> Vec<f64> {
    if count == 1 {
        return vec![start];
    }
    let (log_start, log_end) = (start.ln(), end.ln());
    let last = (count - 1) as f64;
    (0..count)
        .map(|index| match index {
            0 => start,
            _ if index == count - 1 => end,
            _ => (log_start + (log_end - log_start) * index as f64 / last).exp(),
        })
        .collect()
}

/// A depth into the deposit: absolute, or a multiple of the particle
/// diameter (`10d`, the thesis's convention for the conductivity models).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Depth {
    /// Metres.
    Metres(f64),
    /// Multiples of the particle diameter.
    Diameters(f64),
}

impl Depth {
    /// The depth in metres for particles of diameter `diameter_m`.
    pub fn metres(self, diameter_m: f64) -> f64 {
        match self {
            Depth::Metres(metres) => metres,
            Depth::Diameters(count) => count * diameter_m,
        }
    }

    /// Parses `10d` (diameters) or a length (`100um`, `1e-4`).
    pub fn parse(input: &str) -> Result<Depth, UnitError> {
        let text = input.trim();
        if let Some(count) = text.strip_suffix('d') {
            let value = parse(count, RATIO).map_err(|_| UnitError::MalformedNumber {
                input: input.to_string(),
                kind: "depth",
                example: "10d or 100um",
            })?;
            let value = check_positive(input, value, RATIO).map_err(|_| UnitError::NotPositive {
                input: input.trim().to_string(),
                value,
                si_unit: "d",
                kind: "depth",
            })?;
            Ok(Depth::Diameters(value))
        } else {
            parse_positive(text, LENGTH).map(Depth::Metres)
        }
    }

    /// Parses a depth sweep: a list of depths, or a log range whose ends are
    /// both in diameters (`1d..100d:3`) or both lengths.
    pub fn parse_sweep(input: &str) -> Result<Vec<Depth>, UnitError> {
        let text = input.trim();
        if let Some((start, rest)) = text.split_once("..") {
            let (end, _) = rest.rsplit_once(':').unwrap_or((rest, ""));
            let in_diameters = |t: &str| t.trim().ends_with('d');
            return match (in_diameters(start), in_diameters(end)) {
                (true, true) => {
                    let plain = text.replace('d', "");
                    Ok(parse_sweep(&plain, RATIO)?.into_iter().map(Depth::Diameters).collect())
                }
                (false, false) => Ok(parse_sweep(text, LENGTH)?.into_iter().map(Depth::Metres).collect()),
                _ => Err(UnitError::MalformedSweep {
                    input: input.to_string(),
                    reason: "both ends of a depth range must be in diameters (1d..100d:3) or both lengths".to_string(),
                }),
            };
        }
        text.split(',').map(Depth::parse).collect()
    }
}

impl fmt::Display for Depth {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Depth::Metres(metres) => write!(f, "{}", Si(*metres, "m")),
            Depth::Diameters(count) => write!(f, "{count} d"),
        }
    }
}

/// A value in SI with its unit, printed to four significant figures:
/// `1.000e-5 m` for very small or large values, `0.5830` or `1000 V/m` between.
#[derive(Debug, Clone, Copy)]
pub struct Si(pub f64, pub &'static str);

impl fmt::Display for Si {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Si(value, unit) = *self;
        let magnitude = value.abs();
        let separator = if unit.is_empty() { "" } else { " " };
        if magnitude != 0.0 && !(1e-2..1e4).contains(&magnitude) || !value.is_finite() {
            write!(f, "{value:.3e}{separator}{unit}")
        } else if magnitude == 0.0 {
            // log10(0) is -inf: no figures to count.
            write!(f, "0{separator}{unit}")
        } else {
            // Four significant figures without an exponent.
            let decimals = (3 - magnitude.log10().floor() as i32).max(0) as usize;
            write!(f, "{value:.decimals$}{separator}{unit}")
        }
    }
}

/// Display units for lengths, largest first.
pub const LENGTH_DISPLAY: &[(&str, f64)] = &[("m", 1.0), ("mm", 1e-3), ("µm", 1e-6), ("nm", 1e-9)];
/// Display units for fields: kV/cm, as operators quote them.
pub const FIELD_DISPLAY: &[(&str, f64)] = &[("kV/cm", 1e5), ("V/cm", 1e2)];
/// Display units for times.
pub const TIME_DISPLAY: &[(&str, f64)] = &[("h", 3600.0), ("min", 60.0), ("s", 1.0), ("ms", 1e-3)];

/// A value shown in the largest display unit that keeps its number at or
/// above 1, to four significant figures without trailing zeros: `10 µm`,
/// `4.5 kV/cm`. Values below every unit use the smallest.
#[derive(Debug, Clone, Copy)]
pub struct Pretty(pub f64, pub &'static [(&'static str, f64)]);

impl fmt::Display for Pretty {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Pretty(value, choices) = *self;
        let Some(&(unit, factor)) = choices
            .iter()
            .find(|(_, factor)| value.abs() >= *factor * (1.0 - 1e-12))
            .or(choices.last())
        else {
            return write!(f, "{value}");
        };
        let scaled = value / factor;
        if !scaled.is_finite() || scaled.abs() >= 1e4 || (scaled != 0.0 && scaled.abs() < 1e-3) {
            return write!(f, "{scaled:.3e} {unit}");
        }
        let decimals = (3 - scaled.abs().max(1e-300).log10().floor() as i32).max(0) as usize;
        let text = format!("{scaled:.decimals$}");
        let text = if text.contains('.') {
            text.trim_end_matches('0').trim_end_matches('.')
        } else {
            &text
        };
        write!(f, "{text} {unit}")
    }
}

/// A number in scientific notation with four significant figures (`1.56e7`),
/// plain between 0.01 and 10^4.
#[derive(Debug, Clone, Copy)]
pub struct Sci(pub f64);

impl fmt::Display for Sci {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let text = Si(self.0, "").to_string();
        match text.split_once('e') {
            Some((mantissa, exponent)) => {
                let mantissa = mantissa.trim_end_matches('0').trim_end_matches('.');
                write!(f, "{mantissa}e{exponent}")
            }
            None if text.contains('.') => f.write_str(text.trim_end_matches('0').trim_end_matches('.')),
            None => f.write_str(&text),
        }
    }
}

/// Converts a resistivity in ohm m to ohm cm, the unit operators quote.
pub fn ohm_m_to_ohm_cm(resistivity_ohm_m: f64) -> f64 {
    resistivity_ohm_m * 100.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
    }

    #[test]
    fn decimal_prefixes_convert_exactly() {
        // 10 um is the double nearest 1e-5, as typed in SI.
        assert_eq!(parse("10um", LENGTH).unwrap().to_bits(), 1e-5f64.to_bits());
        assert_eq!(parse("100nS/m", CONDUCTIVITY).unwrap().to_bits(), 1e-7f64.to_bits());
    }

    #[test]
    fn lengths_in_every_spelling_convert_to_metres() {
        for text in [
            "10um", "10µm", "10μm", "0.01mm", "1e-5", "1e-5m", "10 um", "1e-3cm", "10000nm",
        ] {
            let value = parse_positive(text, LENGTH).expect(text);
            assert!(close(value, 1e-5), "{text} gave {value}");
        }
    }

    #[test]
    fn fields_in_every_spelling_convert_to_volts_per_metre() {
        for text in ["1e6V/m", "10kV/cm", "1MV/m", "1000kV/m", "1kV/mm", "1e6"] {
            let value = parse_positive(text, FIELD).expect(text);
            assert!(close(value, 1e6), "{text} gave {value}");
        }
    }

    #[test]
    fn conductivity_and_time_convert() {
        assert!(close(parse_positive("1e-7S/m", CONDUCTIVITY).unwrap(), 1e-7));
        assert!(close(parse_positive("100nS/m", CONDUCTIVITY).unwrap(), 1e-7));
        assert!(close(parse_positive("60min", TIME).unwrap(), 3600.0));
        assert!(close(parse_positive("1h", TIME).unwrap(), 3600.0));
        assert!(close(parse_positive("2.5g/cm3", DENSITY).unwrap(), 2500.0));
    }

    #[test]
    fn deposition_rates_convert() {
        // Table 6.3: 1.56e7 per cm^2 per min = 1.56e7 * 1e4 / 60 per m^2 per s = 2.6e9.
        assert!((parse_positive("1.56e7/cm2/min", PARTICLE_RATE).unwrap() - 2.6e9).abs() < 1e-3);
        assert!(close(parse_positive("1g/m2/s", MASS_RATE).unwrap(), 1e-3));
        assert!(close(parse_positive("3.6kg/m2/h", MASS_RATE).unwrap(), 1e-3));
    }

    #[test]
    fn minutes_are_not_mistaken_for_an_exponent() {
        assert_eq!(split_number("5min"), ("5", "min"));
        assert_eq!(split_number("1e6V/m"), ("1e6", "V/m"));
        assert_eq!(split_number("1e-7S/m"), ("1e-7", "S/m"));
        assert_eq!(split_number("2e"), ("2", "e"));
    }

    #[test]
    fn bad_values_are_named_in_one_sentence() {
        let unknown = parse_positive("10kV/in", FIELD).unwrap_err().to_string();
        assert!(
            unknown.contains("unknown unit 'kV/in'") && unknown.contains("kV/cm"),
            "{unknown}"
        );
        let malformed = parse_positive("abc", LENGTH).unwrap_err().to_string();
        assert!(malformed.contains("'abc' does not start with a number"), "{malformed}");
        let negative = parse_positive("-5um", LENGTH).unwrap_err().to_string();
        assert!(
            negative.contains("'-5um'") && negative.contains("positive"),
            "{negative}"
        );
        assert!(matches!(parse_positive("0", FIELD), Err(UnitError::NotPositive { .. })));
        assert!(matches!(
            parse_positive("nan", FIELD),
            Err(UnitError::MalformedNumber { .. })
        ));
        assert!(matches!(parse_positive("", FIELD), Err(UnitError::Empty { .. })));
    }

    #[test]
    fn log_range_includes_both_ends_and_is_geometric() {
        let values = parse_sweep("1e4..1e6:5", FIELD).unwrap();
        let expected = [1e4, 10f64.powf(4.5), 1e5, 10f64.powf(5.5), 1e6];
        assert_eq!(values.len(), 5);
        for (value, want) in values.iter().zip(expected) {
            assert!((value - want).abs() < 1e-9 * want, "{value} vs {want}");
        }
        let borrowed_unit = parse_sweep("1..100um:3", LENGTH).unwrap();
        assert!(close(borrowed_unit[0], 1e-6) && close(borrowed_unit[2], 1e-4));
    }

    #[test]
    fn lists_and_bad_sweeps() {
        let values = parse_sweep("1um,10um,100um", LENGTH).unwrap();
        assert_eq!(values.len(), 3);
        assert!(close(values[2], 1e-4));
        assert!(parse_sweep("1e4..1e6", FIELD).is_err());
        assert!(parse_sweep("1e4..1e6:x", FIELD).is_err());
        assert!(parse_sweep("1e4..1e6:1", FIELD).is_err());
        assert!(parse_sweep("1um,-1um", LENGTH).is_err());
    }

    #[test]
    fn depth_in_diameters_or_metres() {
        assert_eq!(Depth::parse("10d").unwrap(), Depth::Diameters(10.0));
        assert!(close(Depth::parse("10d").unwrap().metres(1e-5), 1e-4));
        assert!(close(Depth::parse("100um").unwrap().metres(1e-5), 100e-6));
        assert!(Depth::parse("-3d").is_err());
        assert!(Depth::parse("xd").is_err());
        let Depth::Diameters(middle) = Depth::parse_sweep("1d..100d:3").unwrap()[1] else {
            panic!("a range in diameters stays in diameters")
        };
        assert!((middle - 10.0).abs() < 1e-12);
        assert_eq!(Depth::parse_sweep("5d,10d").unwrap().len(), 2);
        assert!(Depth::parse_sweep("1d..1mm:3").is_err());
    }

    #[test]
    fn pretty_display_picks_the_unit_an_operator_reads() {
        assert_eq!(Pretty(1e-5, LENGTH_DISPLAY).to_string(), "10 µm");
        assert_eq!(Pretty(0.15, LENGTH_DISPLAY).to_string(), "150 mm");
        assert_eq!(Pretty(1e6, FIELD_DISPLAY).to_string(), "10 kV/cm");
        assert_eq!(Pretty(4.5e5, FIELD_DISPLAY).to_string(), "4.5 kV/cm");
        assert_eq!(Pretty(3600.0, TIME_DISPLAY).to_string(), "1 h");
        assert_eq!(Pretty(2.5e-6, LENGTH_DISPLAY).to_string(), "2.5 µm");
        assert_eq!(Sci(1.56e7).to_string(), "1.56e7");
        assert_eq!(Sci(2e-9).to_string(), "2e-9");
        assert_eq!(Sci(0.8).to_string(), "0.8");
        assert_eq!(Sci(1.0).to_string(), "1");
    }

    #[test]
    fn si_display_keeps_four_figures_and_the_unit() {
        assert_eq!(Si(1e-5, "m").to_string(), "1.000e-5 m");
        assert_eq!(Si(0.583, "").to_string(), "0.5830");
        assert_eq!(Si(2.5, "m/s").to_string(), "2.500 m/s");
        assert_eq!(Si(1000.0, "V/m").to_string(), "1000 V/m");
        // Zero has no magnitude to count figures from (log10 is -inf); it
        // panicked on an integer overflow before.
        assert_eq!(Si(0.0, "m").to_string(), "0 m");
        assert_eq!(Si(-0.0, "").to_string(), "0");
        assert_eq!(Sci(0.0).to_string(), "0");
    }
}
