//! The TUI in a real terminal: tmux runs `dustcake tui`, keys edit the
//! diameter, the pane shows the new predictions, and q exits with status 0.
//! tmux is Debian's package; .ci/run installs it when missing.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

struct Tmux {
    socket: String,
    session: String,
}

impl Tmux {
    fn command(&self, args: &[&str]) -> String {
        let output = Command::new("tmux")
            .args(["-L", &self.socket])
            .args(args)
            .output()
            .expect("tmux runs (apt-get install tmux)");
        String::from_utf8_lossy(&output.stdout).to_string()
    }

    fn keys(&self, keys: &[&str]) {
        let mut args = vec!["send-keys", "-t", &self.session];
        args.extend_from_slice(keys);
        self.command(&args);
    }

    fn pane(&self) -> String {
        self.command(&["capture-pane", "-p", "-t", &self.session])
    }

    /// Waits until the pane shows `needle`, up to 15 s.
    fn wait_for(&self, needle: &str) -> String {
        let start = Instant::now();
        loop {
            let pane = self.pane();
            if pane.contains(needle) {
                return pane;
            }
            assert!(
                start.elapsed() < Duration::from_secs(15),
                "'{needle}' never appeared:\n{pane}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

/// `dustcake tui` in a 120x40 tmux pane, run in `dir`; its exit status
/// goes to the file returned.
fn start_tui(dir: &Path, socket: &str) -> (Tmux, std::path::PathBuf) {
    let exit_file = dir.join("exit");
    let tmux = Tmux {
        socket: format!("{socket}-{}", std::process::id()),
        session: "dustcake".to_string(),
    };
    let script = format!(
        "cd '{}' && '{}' tui; echo $? > '{}'",
        dir.display(),
        env!("CARGO_BIN_EXE_dustcake"),
        exit_file.display()
    );
    tmux.command(&[
        "new-session",
        "-d",
        "-s",
        &tmux.session,
        "-x",
        "120",
        "-y",
        "40",
        &script,
    ]);
    (tmux, exit_file)
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = Command::new("tmux").args(["-L", &self.socket, "kill-server"]).output();
    }
}

fn wait_for_file(path: &Path) -> String {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(15) {
        if let Ok(text) = std::fs::read_to_string(path)
            && !text.trim().is_empty()
        {
            return text;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("the TUI never exited ({} not written)", path.display());
}

#[test]
fn tui_in_a_real_terminal_edits_the_diameter_and_exits_cleanly() {
    assert!(
        Command::new("tmux")
            .arg("-V")
            .output()
            .is_ok_and(|o| o.status.success()),
        "tmux is needed for this test: apt-get install tmux"
    );
    let dir = tempfile::tempdir().unwrap();
    let (tmux, exit_file) = start_tui(dir.path(), "dustcake-test");
    // Table 6.3 opens: rho 0.5830 at d = 10 um (physics.md).
    tmux.wait_for("packing fraction 0.5830");
    // Edit the diameter (the first field): Enter, clear the old text, type 20um.
    tmux.keys(&["Enter"]);
    tmux.keys(&["BSpace", "BSpace", "BSpace", "BSpace", "BSpace", "BSpace"]);
    tmux.keys(&["-l", "20um"]);
    tmux.keys(&["Enter"]);
    // By hand, Eq. 6.8 at d = 20 um, E = 1e6 V/m: (E d)^0.306 = 2.5013,
    // exp(-0.919 * 2.5013) = 0.10040, phi = 1 - 0.37283 * 0.10040 = 0.96257,
    // rho = 0.5958; Eq. 6.9 gives z = 5.570.
    let pane = tmux.wait_for("packing fraction 0.5958");
    assert!(pane.contains("coordination 5.570"), "{pane}");
    assert!(pane.contains("20 µm"), "{pane}");
    tmux.keys(&["q"]);
    assert_eq!(wait_for_file(&exit_file).trim(), "0", "dustcake tui exit status");
}

/// `d` starts a DEM run of the scene's point in the background; the jobs
/// panel shows it coming down while the keys still work; q during the run
/// cancels it, and the run is stored (marked cancelled) before the program
/// exits with status 0: nothing of it is lost.
#[test]
fn tui_runs_the_dem_in_the_background_and_quitting_stores_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let (tmux, exit_file) = start_tui(dir.path(), "dustcake-test-dem");
    tmux.wait_for("no DEM run yet");
    tmux.keys(&["d"]);
    tmux.wait_for("DEM 10 µm, 10 kV/cm, N 3500");
    tmux.wait_for("down, v_max");
    // The rest of the screen still answers while the run goes on.
    tmux.keys(&["c"]);
    tmux.wait_for("decay · constant-current");
    tmux.keys(&["q"]);
    assert_eq!(wait_for_file(&exit_file).trim(), "0", "dustcake tui exit status");
    let record = std::fs::read_to_string(dir.path().join("dem-runs/tui-d10um-E1e6-s1/run.toml"))
        .expect("the cancelled run is stored");
    let record: toml::Value = toml::from_str(&record).unwrap();
    assert_eq!(record["status"].as_str(), Some("cancelled"));
    assert!(record["steps"].as_integer().is_some_and(|s| s > 0));
    // No half-written folder is left beside it.
    let names: Vec<String> = std::fs::read_dir(dir.path().join("dem-runs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert_eq!(names, ["tui-d10um-E1e6-s1"]);
}

#[test]
fn without_a_terminal_the_tui_says_so_and_the_bare_command_lists_commands() {
    // A coefficient set is read before the terminal is asked for: a bad one is named.
    crate::common::dustcake(&["tui", "--coefficients", "no-such-set.toml"])
        .bad_input("cannot read coefficient file 'no-such-set.toml'");
    crate::common::dustcake(&["tui", "--coefficients", "presets/coefficients/dem-refit.toml"])
        .bad_input("needs a terminal");
    let stderr = crate::common::dustcake(&["tui"]).bad_input("needs a terminal");
    assert!(stderr.contains("dustcake predict"), "{stderr}");
    let stderr = crate::common::dustcake(&[]).bad_input("no command given");
    assert!(
        stderr.contains("predict") && stderr.contains("decay") && stderr.contains("tui"),
        "{stderr}"
    );
}
