//! `resmon bench`: measured, not quoted, figures of the runtime on this machine.
//!
//! - [`ipc`]: two processes (this one and `resmon_bench_peer`) exchange the project's message
//!   types over iceoryx2 (busy-polling and blocking on event + WaitSet) and over a Unix domain
//!   socket, from 24 B to ~68 KiB, beside the machine's floors ([`floor`]: raw shared memory,
//!   spinning or woken by a futex): one-way and round-trip percentiles, and iceoryx2's median
//!   as a multiple of the floor.
//! - [`control_loop`]: the whole process set in lockstep for N robots (ticks/s, tick latency, CPU
//!   per agent and tick, peak memory, shared memory), realtime at 30 Hz (CPU share of an agent),
//!   and in-process timings of the pieces of one tick.
//! - [`viewer`]: the lockstep paper run with a live Foxglove viewer connected (decoding, stalled,
//!   at idle priority) beside the same run without one.
//!
//! Targets are printed beside the figures, never asserted. Every run isolates itself under a
//! unique iceoryx2 prefix, kills its peer processes on drop and removes its shared-memory files.

pub mod control_loop;
pub mod floor;
pub mod ipc;
mod plot;
pub mod stats;
pub mod sys;
pub mod viewer;

pub use control_loop::LoopBenchArgs;
pub use ipc::IpcBenchArgs;
pub use viewer::ViewerBenchArgs;

use std::path::{Path, PathBuf};

/// Default output directory of the benchmarks.
pub const DEFAULT_OUT_DIR: &str = "bench-results";

/// `resmon bench …`.
#[derive(Debug, clap::Subcommand)]
pub enum BenchCommand {
    /// Latency between two processes: iceoryx2 (poll and event + WaitSet), a Unix socket and the machine's shared-memory and wake-up floors, per payload size.
    Ipc(IpcBenchArgs),
    /// The full control loop for N = 9, 16, 32, 64 robots: ticks/s, tick latency, CPU, memory, and the pieces of a tick.
    Loop(LoopBenchArgs),
    /// The lockstep paper run with a live Foxglove viewer connected, beside the same run without one.
    Viewer(ViewerBenchArgs),
}

/// A benchmark that could not produce its figures.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("{what}: {source}")]
    Io { what: String, source: std::io::Error },
    #[error("iceoryx2: {0}")]
    Ipc(#[from] runtime::IpcError),
    #[error("iceoryx2 configuration: {0}")]
    Config(#[from] ipc_types::ConfigError),
    #[error("{0}")]
    Prefix(#[from] ipc_types::PrefixError),
    #[error("benchmark peer: {0}")]
    Peer(String),
    #[error("{0}")]
    Scenario(#[from] team_model::ScenarioError),
    #[error("scenario does not fit the wire format: {0}")]
    Context(#[from] ipc_types::ContextError),
    #[error("resmon run ({robots} robots, {mode}): {source}")]
    Run { robots: usize, mode: String, source: hosts::HostsError },
    #[error("{0}")]
    Agent(#[from] robot_agent::agent::AgentError),
    #[error("{0}")]
    Estimator(#[from] robot_agent::estimator::EstimatorError),
    #[error("{0}")]
    Controller(#[from] robot_agent::controller::ControllerError),
    #[error("{0}")]
    Process(#[from] team_model::exogenous::ExogenousError),
    #[error("{0}")]
    Message(#[from] ipc_types::InvalidMessage),
    #[error("plot {path}: {message}")]
    Plot { path: PathBuf, message: String },
    #[error("{0}")]
    Missing(String),
    #[error("{0}")]
    CpuLatency(#[from] supervisor::cpu_latency::CpuLatencyError),
    #[error("invalid argument: {0}")]
    Argument(String),
}

impl BenchError {
    pub(crate) fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> BenchError {
        let what = what.into();
        move |source| BenchError::Io { what, source }
    }
}

/// Runs one benchmark and returns the table to print (the CSV and PNG files are written to its
/// output directory).
pub fn run(cmd: &BenchCommand) -> Result<String, BenchError> {
    match cmd {
        BenchCommand::Ipc(args) => ipc::run(args).map(|r| r.table),
        BenchCommand::Loop(args) => control_loop::run(args).map(|r| r.table),
        BenchCommand::Viewer(args) => viewer::run(args).map(|r| r.table),
    }
}

/// The output directory (created).
pub(crate) fn output_dir(out: Option<&Path>) -> Result<PathBuf, BenchError> {
    let dir = out.map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from(DEFAULT_OUT_DIR));
    std::fs::create_dir_all(&dir).map_err(BenchError::io(format!("cannot create {}", dir.display())))?;
    Ok(dir)
}

/// Writes `text` to `path`.
pub(crate) fn write_file(path: &Path, text: &str) -> Result<(), BenchError> {
    std::fs::write(path, text).map_err(BenchError::io(format!("cannot write {}", path.display())))
}

/// The directory holding the workspace binaries: `bin_dir` when given, else the directory of
/// this executable, or its parent when this is a test or bench executable in `<profile>/deps/`.
pub fn binary_dir(bin_dir: Option<&Path>, needed: &str) -> Result<PathBuf, BenchError> {
    if let Some(d) = bin_dir {
        return if d.join(needed).exists() { Ok(d.to_path_buf()) } else { Err(BenchError::Missing(format!("{} does not exist", d.join(needed).display()))) };
    }
    let exe = std::env::current_exe().map_err(BenchError::io("cannot find this executable"))?;
    let candidates: Vec<PathBuf> = exe.ancestors().skip(1).take(2).map(Path::to_path_buf).collect();
    candidates.iter().find(|d| d.join(needed).exists()).cloned().ok_or_else(|| {
        BenchError::Missing(format!(
            "{needed} not found next to {} (looked in {}); build the workspace binaries in the same profile first (`cargo build --release --workspace --bins`) or pass --bin-dir",
            exe.display(),
            candidates.iter().map(|d| d.display().to_string()).collect::<Vec<_>>().join(", ")
        ))
    })
}

/// A benchmark run's unique iceoryx2 prefix; dropping it removes every file left under it.
pub(crate) struct PrefixGuard {
    pub prefix: String,
}

impl PrefixGuard {
    pub fn new(tag: &str) -> Self {
        Self { prefix: format!("b{tag}{}", runner::run::unique_prefix()) }
    }
}

impl Drop for PrefixGuard {
    fn drop(&mut self) {
        if let Ok(config) = ipc_types::iceoryx2_config(&self.prefix, 1) {
            let _ = runtime::cleanup_stale_resources(&config);
        }
        runner::files::remove_run_files(&self.prefix);
    }
}

/// What a harness-less `cargo bench` target takes after `--` (cargo adds `--bench` of its own).
#[derive(Debug, Clone, Copy, Default)]
pub struct BenchTargetOptions {
    /// `--quick`.
    pub quick: bool,
    /// `--cpu-latency-us N`.
    pub cpu_latency: supervisor::cpu_latency::CpuLatencyArg,
}

/// The main of a `cargo bench` target `name`: parses its options, runs `bench` and prints the
/// table it returns, or the error.
pub fn run_target(name: &str, bench: impl FnOnce(BenchTargetOptions) -> Result<String, BenchError>) -> std::process::ExitCode {
    let argv: Vec<String> = std::env::args().collect();
    let result = supervisor::cpu_latency::CpuLatencyArg::from_bench_args(&argv)
        .map_err(|e| e.to_string())
        .and_then(|cpu_latency| bench(BenchTargetOptions { quick: argv.iter().any(|a| a == "--quick"), cpu_latency }).map_err(|e| e.to_string()));
    match result {
        Ok(table) => {
            print!("{table}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bench {name}: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The machine line every table starts with: CPU model, cores, kernel, build profile.
pub fn machine_description() -> String {
    let profile = if cfg!(debug_assertions) { "debug build" } else { "release build" };
    format!("machine: {} × {} ({}), Linux {}, {profile}", sys::core_count(), sys::cpu_model(), sys::load_average(), sys::kernel_release())
}
