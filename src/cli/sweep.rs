//! `dustcake sweep FILE`: runs a sweep preset's grid of DEM scenes into the
//! run store, with a progress bar per run and one overall. Resumable: runs
//! already stored whole are skipped, so a cancelled sweep picks up where it
//! stopped; a stored run of the same id but another scene is an error.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::{Context, bail};
use clap::Args;

use super::Outcome;
use super::dem::{all_cores, cancel_on_ctrl_c, execute, show_progress, to_stored};
use crate::store::{self, sweep::PlannedRun};

/// Arguments of `dustcake sweep`.
#[derive(Debug, Clone, Args)]
pub struct SweepArgs {
    /// The sweep preset (TOML), e.g. presets/sweeps/calibration.toml.
    pub file: PathBuf,
    /// The run store.
    #[arg(long, default_value = "data/runs", value_name = "DIR")]
    pub data: PathBuf,
    /// Runs at once (default: one per core).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Worker threads per run (results are identical on any count).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// List what would run and what is stored, and stop.
    #[arg(long)]
    pub dry_run: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// What to do with a planned run, given the store.
enum Plan {
    /// Stored whole from the same scene.
    Done(String),
    /// Not stored, or stored cancelled, partial or damaged: run it.
    Run { replace: bool, why: &'static str },
}

fn plan(root: &Path, run: &PlannedRun) -> anyhow::Result<Plan> {
    let folder = root.join(&run.id);
    if !folder.exists() {
        return Ok(Plan::Run {
            replace: false,
            why: "new",
        });
    }
    match store::open(&folder) {
        Ok(manifest) => {
            if manifest.scene.as_ref() != Some(&run.scene) {
                bail!(
                    "run '{}' is stored from a different scene than the sweep's; remove it ('dustcake runs rm {}') or rename the sweep",
                    run.id,
                    run.id
                );
            }
            match manifest.status.as_str() {
                "cancelled" => Ok(Plan::Run {
                    replace: true,
                    why: "stored cancelled",
                }),
                status => Ok(Plan::Done(status.to_string())),
            }
        }
        Err(_) => Ok(Plan::Run {
            replace: true,
            why: "stored damaged",
        }),
    }
}

/// A lock on the store, so two sweeps never write the same runs.
struct Lock(PathBuf);

impl Lock {
    fn take(root: &Path) -> anyhow::Result<Lock> {
        std::fs::create_dir_all(root).with_context(|| format!("cannot create the run store '{}'", root.display()))?;
        let path = root.join(".sweep.lock");
        if let Ok(text) = std::fs::read_to_string(&path) {
            let pid = text.trim();
            if Path::new("/proc").join(pid).exists() && pid != std::process::id().to_string() {
                bail!(
                    "another sweep (process {pid}) is writing to '{}'; wait for it or stop it",
                    root.display()
                );
            }
        }
        std::fs::write(&path, std::process::id().to_string())
            .with_context(|| format!("cannot lock '{}'", root.display()))?;
        Ok(Lock(path))
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Runs `sweep`.
pub fn run(args: &SweepArgs, out: &mut impl Write) -> anyhow::Result<Outcome> {
    let text =
        std::fs::read_to_string(&args.file).with_context(|| format!("cannot read sweep '{}'", args.file.display()))?;
    let sweep = store::sweep::parse(&text).with_context(|| format!("cannot use sweep '{}'", args.file.display()))?;
    if args.threads == 0 {
        bail!("--threads is 0; a run needs at least one worker");
    }
    let jobs = args.jobs.unwrap_or_else(|| (all_cores() / args.threads).max(1));
    if jobs == 0 {
        bail!("--jobs is 0; at least one run must go at a time");
    }
    let root = &args.data;
    let mut todo = Vec::new();
    let mut skipped = 0;
    for run in &sweep.runs {
        match plan(root, run)? {
            Plan::Done(status) => {
                skipped += 1;
                if args.dry_run {
                    writeln!(out, "stored  {} ({status})", run.id)?;
                }
            }
            Plan::Run { replace, why } => {
                if args.dry_run {
                    writeln!(out, "to run  {} ({why})", run.id)?;
                }
                todo.push((run, replace));
            }
        }
    }
    writeln!(
        out,
        "sweep '{}': {} runs, {} stored already, {} to run ({} at a time on {} thread{} each) into {}",
        sweep.name,
        sweep.runs.len(),
        skipped,
        todo.len(),
        jobs,
        args.threads,
        if args.threads == 1 { "" } else { "s" },
        root.display()
    )?;
    out.flush()?;
    if args.dry_run || todo.is_empty() {
        return Ok(Outcome::Complete);
    }
    let _lock = Lock::take(root)?;
    let cancel = cancel_on_ctrl_c();
    let bars = if args.quiet {
        indicatif::MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::hidden())
    } else {
        indicatif::MultiProgress::new()
    };
    let overall = bars.add(indicatif::ProgressBar::new(todo.len() as u64));
    overall.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} sweep [{bar:30}] {pos}/{len} runs {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<(String, anyhow::Result<store::Manifest>)>> = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(todo.len()) {
            scope.spawn(|| {
                loop {
                    if cancel.load(Ordering::SeqCst) {
                        break;
                    }
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(&(planned, replace)) = todo.get(k) else { break };
                    let bar = bars.insert_before(&overall, super::dem::named_run_bar(&planned.id));
                    let result = one(root, planned, replace, args.threads, &cancel, &bar);
                    bar.finish_and_clear();
                    bars.remove(&bar);
                    overall.inc(1);
                    if let Ok(m) = &result {
                        overall.set_message(format!("last: {} {}", m.id, m.status));
                    }
                    results
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                        .push((planned.id.clone(), result));
                }
            });
        }
    });
    overall.finish_and_clear();
    let results = results.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
    let mut failures = 0;
    let mut cpu = 0.0;
    for (id, result) in &results {
        match result {
            Ok(m) => {
                cpu += m.cpu_time_s;
                let rho = m
                    .measurements
                    .as_ref()
                    .map_or("-".to_string(), |x| format!("{:.4}", x.packing_fraction));
                writeln!(
                    out,
                    "{id:<32} {:<12} {:>9} steps {:>8.1} s  packing fraction {rho}",
                    m.status, m.steps, m.wall_time_s
                )?;
                if m.status != "settled" {
                    failures += 1;
                }
            }
            Err(e) => {
                failures += 1;
                writeln!(out, "{id:<32} error: {e:#}")?;
            }
        }
    }
    let remaining = todo.len() - results.len();
    writeln!(
        out,
        "{} runs done in {:.0} s of CPU time{}",
        results.len(),
        cpu,
        if remaining > 0 {
            format!("; {remaining} not started (cancelled): run the same command again to resume")
        } else {
            String::new()
        }
    )?;
    Ok(if failures > 0 || remaining > 0 || cancel.load(Ordering::SeqCst) {
        Outcome::Partial
    } else {
        Outcome::Complete
    })
}

fn one(
    root: &Path,
    planned: &PlannedRun,
    replace: bool,
    threads: usize,
    cancel: &AtomicBool,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<store::Manifest> {
    let run = execute(&planned.scene, None, None, threads, cancel, &mut |p| {
        show_progress(bar, p)
    })?;
    let (manifest, files) = to_stored(&planned.id, &run);
    store::write_run(root, &manifest, &files, replace)?;
    Ok(manifest)
}
