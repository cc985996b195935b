//! Running the binary and checking how it ended.

use std::path::Path;
use std::process::{Command, Output};

/// The result of one run of the binary.
pub struct Run {
    pub status: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

/// Runs `dustcake` with `args` in `dir` (or the crate root).
pub fn dustcake_in(dir: Option<&Path>, args: &[&str]) -> Run {
    let mut command = Command::new(env!("CARGO_BIN_EXE_dustcake"));
    command.args(args);
    if let Some(dir) = dir {
        command.current_dir(dir);
    }
    let Output { status, stdout, stderr } = command.output().expect("the dustcake binary runs");
    Run {
        status: status.code(),
        stdout: String::from_utf8(stdout).expect("stdout is UTF-8"),
        stderr: String::from_utf8(stderr).expect("stderr is UTF-8"),
    }
}

/// Runs `dustcake` with `args` from the crate root.
pub fn dustcake(args: &[&str]) -> Run {
    dustcake_in(None, args)
}

impl Run {
    /// Asserts success and returns stdout.
    pub fn ok(self) -> String {
        assert_eq!(self.status, Some(0), "stderr: {}", self.stderr);
        self.stdout
    }

    /// Asserts a bad-input exit (status 2, no panic, an error sentence on
    /// stderr naming `needle`) and returns stderr.
    pub fn bad_input(self, needle: &str) -> String {
        assert_eq!(self.status, Some(2), "stdout: {} stderr: {}", self.stdout, self.stderr);
        assert!(!self.stderr.contains("panicked"), "panic: {}", self.stderr);
        assert!(self.stderr.contains(needle), "expected '{needle}' in: {}", self.stderr);
        self.stderr
    }
}

/// Asserts `stderr` holds one sentence, apart from clap's list of possible
/// values, its tips and its pointer to --help.
pub fn assert_one_sentence(stderr: &str, what: &str) {
    let lines = stderr
        .lines()
        .filter(|l| {
            !l.trim().is_empty()
                && !l.contains("[possible values")
                && !l.contains("try '--help'")
                && !l.contains("tip:")
        })
        .count();
    assert_eq!(lines, 1, "{what}: {stderr}");
}

pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}
