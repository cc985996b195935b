//! The command-line shell: parses arguments with clap, loads files, calls the
//! pure library and prints. Errors reach the user as one sentence on
//! standard error with exit status 2; a closed pipe is success.

pub mod analyze;
pub mod calibrate;
pub mod conductivity;
pub mod decay;
pub mod dem;
pub mod predict;
pub mod runs;
pub mod sweep;

use anyhow::Context;
use clap::{Parser, Subcommand};
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;

use crate::model::Coefficients;

/// dustcake: what the dust cake on an ESP's plates does to its field.
#[derive(Debug, Parser)]
#[command(name = "dustcake", version, about, long_about = None)]
pub struct Cli {
    /// What to do; without one, the terminal UI opens (when standard output is a terminal).
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Reduced-model predictions (Chapter 6) for a diameter, field and depth, or a grid of them.
    Predict(predict::PredictArgs),
    /// Field deterioration as the deposit grows: E*/E over time, when to rap, back-corona risk.
    Decay(decay::DecayArgs),
    /// The interactive terminal UI (also plain `dustcake` on a terminal).
    Tui(TuiArgs),
    /// The structure of a packing: core packing fraction, coordination, contact diameters.
    Analyze(analyze::AnalyzeArgs),
    /// Effective conductivity of a packing by nodal analysis (Chapter 5).
    Conductivity(conductivity::ConductivityArgs),
    /// Discrete element simulation of dust-cake formation (Chapters 3-4).
    #[command(subcommand)]
    Dem(dem::DemCommand),
    /// The run store: list, show, verify, rerun, rm, import.
    #[command(subcommand)]
    Runs(runs::RunsCommand),
    /// Refit every reduced-model coefficient to the stored runs (argmin), with parity plots.
    Calibrate(calibrate::CalibrateArgs),
    /// Run a sweep preset's grid of DEM scenes into the run store (resumable).
    Sweep(sweep::SweepArgs),
}

/// Arguments of `dustcake tui`.
#[derive(Debug, Clone, clap::Args)]
pub struct TuiArgs {
    /// The scene to open: a built-in preset or a TOML file.
    #[arg(long, default_value = crate::deposit::scene::DEFAULT_PRESET)]
    pub preset: String,
    /// Coefficient set (TOML), overriding the preset's (e.g. one written by `dustcake calibrate`).
    #[arg(long, value_name = "FILE")]
    pub coefficients: Option<std::path::PathBuf>,
}

fn run_tui(args: &TuiArgs) -> anyhow::Result<Outcome> {
    use std::io::IsTerminal;
    let (scene, base) = decay::load_scene(&args.preset)?;
    let coefficients = match &args.coefficients {
        Some(path) => load_coefficients(Some(path))?,
        None => decay::scene_coefficients(&scene, base.as_deref())?,
    };
    if !std::io::stdout().is_terminal() {
        anyhow::bail!(
            "the terminal UI needs a terminal on standard output; use 'dustcake predict' or 'dustcake decay' in scripts"
        );
    }
    crate::tui::run(scene, coefficients)?;
    Ok(Outcome::Complete)
}

/// How a command ended, beyond success and error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Everything asked for was computed.
    Complete,
    /// Some points gave no number (non-physical); the rest were printed.
    Partial,
}

/// Exit status for bad input and failures.
pub const EXIT_ERROR: u8 = 2;
/// Exit status when a sweep printed some points and refused others.
pub const EXIT_PARTIAL: u8 = 1;

/// Parses the command line, runs it and turns the result into an exit code.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let result = run(cli, &mut out).and_then(|outcome| {
        out.flush().context("cannot write to standard output")?;
        Ok(outcome)
    });
    match result {
        Ok(Outcome::Complete) => ExitCode::SUCCESS,
        Ok(Outcome::Partial) => ExitCode::from(EXIT_PARTIAL),
        Err(error) if is_broken_pipe(&error) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("dustcake: error: {error:#}");
            ExitCode::from(EXIT_ERROR)
        }
    }
}

fn is_broken_pipe(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| {
        cause
            .downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// Runs one parsed command, writing its output to `out`.
pub fn run(cli: Cli, out: &mut impl Write) -> anyhow::Result<Outcome> {
    match cli.command {
        Some(Command::Predict(args)) => predict::run(&args, out),
        Some(Command::Decay(args)) => decay::run(&args, out),
        Some(Command::Tui(args)) => run_tui(&args),
        Some(Command::Dem(command)) => dem::run(&command, out),
        Some(Command::Sweep(args)) => sweep::run(&args, out),
        Some(Command::Runs(command)) => runs::run(&command, out),
        Some(Command::Calibrate(args)) => calibrate::run(&args, out),
        Some(Command::Analyze(args)) => analyze::run(&args, out),
        Some(Command::Conductivity(args)) => conductivity::run(&args, out),
        None => {
            use std::io::IsTerminal;
            if std::io::stdout().is_terminal() {
                run_tui(&TuiArgs {
                    preset: crate::deposit::scene::DEFAULT_PRESET.to_string(),
                    coefficients: None,
                })
            } else {
                use clap::CommandFactory;
                anyhow::bail!(
                    "no command given and standard output is not a terminal; try one of these:\n{}",
                    Cli::command().render_help()
                )
            }
        }
    }
}

/// Loads a coefficient set from a file, or the compiled-in thesis set.
pub fn load_coefficients(path: Option<&Path>) -> anyhow::Result<Coefficients> {
    match path {
        None => Ok(Coefficients::thesis()),
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read coefficient file '{}'", path.display()))?;
            Coefficients::from_toml_str(&text)
                .with_context(|| format!("cannot use coefficient file '{}'", path.display()))
        }
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder and a
/// rename, so a failure never leaves a half-written file behind.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let folder = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .with_context(|| format!("'{}' is not a file name", path.display()))?;
    let temporary = folder.join(format!(".{}.dustcake-partial", name.to_string_lossy()));
    std::fs::write(&temporary, bytes).with_context(|| format!("cannot write '{}'", path.display()))?;
    std::fs::rename(&temporary, path).with_context(|| {
        let _ = std::fs::remove_file(&temporary);
        format!("cannot write '{}'", path.display())
    })
}
