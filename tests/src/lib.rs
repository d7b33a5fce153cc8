//! Helpers for the multi-process integration and chaos tests of the resmon process set: each
//! test isolates itself under a unique service prefix and cleans up every process it starts
//! (and the run's shared-memory files), also when it fails.

use runner::files::RunChild;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// The directory holding the workspace's binaries (`resmon`, `process_sim`, …): the test
/// executable lives in `<target>/<profile>/deps/`.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent().and_then(Path::parent).expect("target/<profile>").to_path_buf()
}

/// Path of a workspace binary, with a clear message when it was not built.
pub fn binary(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(p.exists(), "{} is missing: build the workspace's binaries first (`cargo build --profile ci --workspace --bins`, which scripts/test.sh does)", p.display());
    p
}

/// A service prefix no other test or test run uses.
pub fn unique_prefix(tag: &str) -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.subsec_nanos()).unwrap_or(0);
    format!("t{tag}{}x{}x{}", std::process::id(), COUNTER.fetch_add(1, Ordering::SeqCst), nanos)
}

pub use {supervisor::procs::pid_alive, runner::files::run_files};

/// A `resmon run` child (see [`runner::files::RunChild`]): dropping it kills its process group
/// and removes the run's shared-memory files, so a failing test leaves nothing behind.
pub struct ResmonRun(RunChild);

impl ResmonRun {
    /// Starts `resmon run <args> --out OUT --prefix PREFIX --quiet` under a unique prefix.
    pub fn start(out: &Path, args: &[&str]) -> Self {
        Self(RunChild::start(&binary("resmon"), out, &unique_prefix("r"), args, &[]).expect("resmon starts"))
    }

    /// Waits for the run to end (killing it after `timeout`); returns status, stdout, stderr.
    pub fn wait(&mut self, timeout: Duration) -> (ExitStatus, String, String) {
        self.0.wait(timeout).expect("resmon output")
    }
}

impl std::ops::Deref for ResmonRun {
    type Target = RunChild;
    fn deref(&self) -> &RunChild {
        &self.0
    }
}

/// Pids of the processes whose command line contains `needle` (e.g. a run's prefix).
pub fn pids_with_arg(needle: &str) -> Vec<i32> {
    supervisor::procs::pids_with_args(&[needle])
}

/// Sends `signal` to a process.
pub fn signal(pid: u32, signal: i32) {
    // SAFETY: plain syscall.
    unsafe {
        libc::kill(pid as i32, signal);
    }
}

/// Waits until the run's world has recorded at least `ticks` ticks.
pub fn wait_for_ticks(out: &Path, ticks: usize, timeout: Duration) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if world_ticks_so_far(out) >= ticks {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

/// Ticks the world of the run writing to `out` has recorded so far (0 before its first).
pub fn world_ticks_so_far(out: &Path) -> usize {
    std::fs::read_to_string(out.join("data/world.jsonl")).map_or(0, |t| t.lines().count())
}

/// Ticks of the CI-sized chaos suites' runs: failures 1 and 2 (ticks 150 and 300) and the
/// recovery after them.
pub const CHAOS_CI_TICKS: i64 = 400;

/// The embedded paper scenario ended after `ticks` ticks, with only the failures before then,
/// written to `dir`: the CI-sized chaos suites' scenario. Their kills and faults are drawn in
/// the reconfiguration windows of the reference run, so with failure 1 (tick 150, reconfigured)
/// still in, every kind keeps a window; the full run's later failures exercise the same recovery
/// again and only made the suites longer.
pub fn paper_scenario_until(dir: &Path, ticks: i64) -> PathBuf {
    let mut doc: toml::Table = team_model::embedded::PAPER.toml.parse().expect("the embedded paper scenario is TOML");
    let team = doc.get_mut("team").and_then(toml::Value::as_table_mut).expect("[team]");
    team.insert("ticks".into(), ticks.into());
    let failures = doc.get_mut("failure").and_then(toml::Value::as_array_mut).expect("[[failure]]");
    failures.retain(|f| f.get("tick").and_then(toml::Value::as_integer).is_some_and(|t| t < ticks));
    assert!(!failures.is_empty(), "no failure before tick {ticks}");
    let path = dir.join(format!("paper-until-{ticks}.toml"));
    std::fs::write(&path, toml::to_string(&doc).expect("serialisable")).expect("write the scenario");
    path
}

/// `resmon chaos` arguments as its command line would give them (its defaults, then `args`),
/// writing to `out` and starting the binaries of this build.
pub fn chaos_args(out: &Path, args: &[&str]) -> chaos::ChaosArgs {
    use clap::{Args, FromArgMatches};
    let (out, bin) = (out.display().to_string(), bin_dir().display().to_string());
    let argv = ["chaos", "--out", &out, "--bin-dir", &bin].into_iter().chain(args.iter().copied());
    let matches = chaos::ChaosArgs::augment_args(clap::Command::new("chaos")).try_get_matches_from(argv).expect("valid chaos arguments");
    chaos::ChaosArgs::from_arg_matches(&matches).expect("chaos arguments")
}

/// Sweeps the simulated hosts' namespaces of runs that died (their Drop could not run) when a
/// test ends, passing or not.
pub struct SweepNamespacesOnDrop;

impl Drop for SweepNamespacesOnDrop {
    fn drop(&mut self) {
        let _ = hosts::netns::sweep_stale();
    }
}
