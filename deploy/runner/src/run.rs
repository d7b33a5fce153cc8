//! `resmon run` on one host: launches the process set (world, one agent per robot, base station,
//! recorder) through the supervisor, shows progress, and writes the run's outputs.

use reports::outputs::write_outputs;
use reports::Summary;
use supervisor::launch::LaunchFile;
use supervisor::supervisor::{install_signal_handlers, signal_received, ProcessState, Supervisor, SupervisorOptions, SupervisorReport};
use runtime::records::{data_path, BaseRecord, JsonlTail, WORLD_PROCESS};
use planner::Policy;
use runtime::shell::Mode;
use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The launch file of the paper experiment (any scenario: agents expand per robot).
pub const DEFAULT_LAUNCH_TOML: &str = include_str!("../launch/paper.toml");

#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Scenario file (TOML); the embedded paper scenario when omitted.
    pub scenario: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
    /// The base station's planner: exact (fewest changed edges, then least J), paper
    /// (Algorithm 1), misdp:E, greedy[:oho-lost] or random[:S][:oho-lost]. Fills the launch
    /// file's `{policy}`.
    #[arg(long, default_value_t = Policy::Exact)]
    pub policy: Policy,
    /// Output directory (default: runs/<time>-<pid>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Errors and one final line only.
    #[arg(long)]
    pub quiet: bool,
    /// Launch file (TOML); the embedded one when omitted.
    #[arg(long)]
    pub launch: Option<PathBuf>,
    /// Directory of the process binaries; default: the directory of this executable.
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Service prefix of the run (default: unique per run).
    #[arg(long)]
    pub prefix: Option<String>,
    #[command(flatten)]
    pub cpu_latency: supervisor::cpu_latency::CpuLatencyArg,
    /// Spread the process set over simulated hosts: a host layout (a launch file with `[tunnel]`
    /// and `[[host]]` tables, see deploy/runner/launch/hosts-paper.toml). Each host becomes a network
    /// namespace of this machine with its own shared memory, joined to the others by veth pairs
    /// and iceoryx2's zenoh link tunnel; needs root and iproute2.
    #[arg(long, value_name = "LAYOUT", conflicts_with = "launch")]
    pub hosts: Option<PathBuf>,
    /// With --hosts: a fault script (JSON) to play on one simulated host: its link down and up,
    /// its tunnel or all its processes killed (`resmon chaos --hosts` writes these; see
    /// docs/recovery.md). What was done and seen goes to RUN_DIR/data/faults.jsonl.
    #[arg(long, value_name = "SCRIPT", requires = "hosts")]
    pub faults: Option<PathBuf>,
    /// Serve the team's 3D scene live to Foxglove or Lichtblick (WebSocket protocol, from the
    /// recorder) on this address; open `ws://ADDR:PORT` with RUN_DIR/resmon-layout.json.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = recorder::live::DEFAULT_ADDR, conflicts_with = "hosts")]
    pub foxglove: Option<SocketAddr>,
    /// Run every process but the recorder (in the default launch file: the world, the agents,
    /// the base station) at this SCHED_FIFO priority (1–99), as
    /// robot stacks run their control loops: other work on the machine (a viewer, a build) no
    /// longer delays their wake-ups. The recorder and its live server stay at normal priority.
    /// Needs root (CAP_SYS_NICE) or an RLIMIT_RTPRIO of at least the priority.
    #[arg(long, value_name = "PRIORITY", value_parser = clap::value_parser!(u8).range(1..=supervisor::scheduling::MAX_RT_PRIORITY as i64), conflicts_with = "hosts")]
    pub rt_priority: Option<u8>,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{0}")]
    Scenario(#[from] team_model::ScenarioError),
    #[error("launch file: {0}")]
    Launch(#[from] supervisor::launch::LaunchError),
    #[error("supervisor: {0}")]
    Supervisor(#[from] supervisor::supervisor::SupervisorError),
    #[error("{0}")]
    Prefix(#[from] ipc_types::PrefixError),
    #[error("{what}: {source}")]
    Io { what: String, source: std::io::Error },
    #[error("outputs: {0}")]
    Outputs(String),
    #[error("the run failed: {0}")]
    Failed(String),
    #[error("interrupted")]
    Interrupted,
    #[error("{0}")]
    CpuLatency(#[from] supervisor::cpu_latency::CpuLatencyError),
    #[error("--foxglove {addr}: {message}")]
    Foxglove { addr: SocketAddr, message: String },
    #[error("--rt-priority: {0}")]
    RtPriority(#[from] supervisor::scheduling::RtPriorityError),
}

/// Whether the live scene's address can be served: checked before anything starts.
pub fn check_scene_address(addr: SocketAddr) -> Result<(), RunError> {
    TcpListener::bind(addr).map(drop).map_err(|e| RunError::Foxglove { addr, message: format!("cannot listen there: {e}") })
}

/// Adds the live scene's address to the recorder's arguments (the recorder serves it).
pub fn serve_scene(specs: &mut [supervisor::launch::ProcessSpec], addr: SocketAddr) -> Result<(), RunError> {
    let recorder = specs.iter_mut().find(|p| p.name == runtime::records::RECORDER_PROCESS).ok_or(RunError::Foxglove { addr, message: "the launch file has no recorder process to serve the scene".into() })?;
    recorder.args.extend(["--foxglove".to_string(), addr.to_string()]);
    Ok(())
}

/// Gives every process but the recorder (which writes files and serves viewers) the real-time
/// priority `priority`.
pub fn run_at_rt_priority(specs: &mut [supervisor::launch::ProcessSpec], priority: u8) {
    for p in specs.iter_mut().filter(|p| p.name != runtime::records::RECORDER_PROCESS) {
        p.rt_priority = Some(priority);
    }
}

/// A run prefix unique on this host: pid and clock.
pub fn unique_prefix() -> String {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
    format!("r{}x{}", std::process::id(), nanos % 1_000_000_000_000)
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> RunError {
    let what = what.into();
    move |source| RunError::Io { what, source }
}

/// The run directory (`out`, or runs/<time>-<pid>), created and resolved; with `fresh`, its data
/// directory emptied first (records are appended, so a reused --out must not mix runs).
pub fn prepare_run_dir(out: Option<&Path>, fresh: bool) -> Result<PathBuf, RunError> {
    let run_dir = match out {
        Some(d) => d.to_path_buf(),
        None => {
            let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
            PathBuf::from("runs").join(format!("{secs}-{}", std::process::id()))
        }
    };
    if fresh {
        let _ = std::fs::remove_dir_all(data_path(&run_dir, ""));
    }
    std::fs::create_dir_all(&run_dir).map_err(io(format!("cannot create {}", run_dir.display())))?;
    run_dir.canonicalize().map_err(io(format!("cannot resolve {}", run_dir.display())))
}

/// Writes the scenario the run uses to RUN_DIR/scenario.toml, the file every process loads.
pub fn write_scenario(run_dir: &Path, scenario: &team_model::Scenario) -> Result<PathBuf, RunError> {
    let path = run_dir.join("scenario.toml");
    std::fs::write(&path, scenario.to_toml()).map_err(io("cannot write scenario.toml"))?;
    Ok(path)
}

/// The placeholders `resmon run` fills in a launch file.
pub fn launch_vars(launch: &LaunchFile, scenario_path: &Path, run_dir: &Path, prefix: &str, mode: Mode, policy: &Policy) -> Result<BTreeMap<String, String>, RunError> {
    Ok([
        ("policy", policy.to_string()),
        ("scenario", scenario_path.display().to_string()),
        ("run_dir", run_dir.display().to_string()),
        ("prefix", prefix.to_string()),
        ("mode", mode.to_string()),
        ("robot_lost_grace_s", launch.supervisor.robot_lost_grace()?.unwrap_or(Duration::from_secs(3)).as_secs_f64().to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect())
}

/// The directory of the process binaries: `bin_dir`, or this executable's.
pub fn resolve_bin_dir(bin_dir: Option<&Path>) -> PathBuf {
    match bin_dir {
        Some(d) => d.to_path_buf(),
        None => std::env::current_exe().ok().and_then(|p| p.parent().map(Path::to_path_buf)).unwrap_or_else(|| PathBuf::from(".")),
    }
}

/// The robot ids of a scenario's team, 1-based.
pub fn robot_ids(scenario: &team_model::Scenario) -> Vec<u32> {
    (1..=scenario.robot_count() as u32).collect()
}

/// Runs the experiment on this host; returns the summary and the run directory. `args.hosts`
/// is not looked at: `hosts::run` spreads a run over simulated hosts.
pub fn run_on_this_host(args: &RunArgs) -> Result<(Summary, PathBuf), RunError> {
    let scenario = team_model::embedded::load_scenario(args.scenario.as_deref())?;
    if let Some(addr) = args.foxglove {
        check_scene_address(addr)?;
    }
    if let Some(p) = args.rt_priority {
        supervisor::scheduling::check_rt_priority(p)?;
    }
    let launch = match &args.launch {
        Some(p) => LaunchFile::load(p)?,
        None => LaunchFile::from_toml_str(DEFAULT_LAUNCH_TOML)?,
    };
    let run_dir = prepare_run_dir(args.out.as_deref(), true)?;
    let scenario_path = write_scenario(&run_dir, &scenario)?;
    let prefix = args.prefix.clone().unwrap_or_else(unique_prefix);
    ipc_types::validate_run_prefix(&prefix)?;
    // Stale resources of dead processes under this prefix (a reused --prefix after a crash).
    if let Ok(config) = ipc_types::iceoryx2_config(&prefix, scenario.robot_count() as u32) {
        let _ = runtime::cleanup_stale_resources(&config);
    }

    let vars = launch_vars(&launch, &scenario_path, &run_dir, &prefix, args.mode, &args.policy)?;
    let ids = robot_ids(&scenario);
    let mut specs = launch.expand(&vars, &ids)?;
    if let Some(addr) = args.foxglove {
        serve_scene(&mut specs, addr)?;
    }
    if let Some(p) = args.rt_priority {
        run_at_rt_priority(&mut specs, p);
    }
    let bin_dir = resolve_bin_dir(args.bin_dir.as_deref());
    install_signal_handlers()?;
    // Held until the run returns; the kernel drops it if resmon dies.
    let latency = args.cpu_latency.hold()?;
    if let Some(held) = &latency {
        tracing::info!("{}", supervisor::cpu_latency::describe(Some(held)));
    }
    let options = SupervisorOptions::from_settings(&launch.supervisor, &run_dir)?.with_bin_dir(bin_dir);
    let mut handle = Supervisor::start(specs, options)?;
    if !args.quiet {
        println!("resmon run: {} robots, {} ticks, {} mode, outputs in {}", scenario.robot_count(), scenario.file.team.ticks, args.mode, run_dir.display());
        if let Some(addr) = args.foxglove {
            println!("resmon run: the scene is served on ws://{addr}; open it in Foxglove with {}", run_dir.join(recorder::layout::LAYOUT_FILE).display());
        }
    }

    // Progress until the world finishes (or the supervisor gives up / a signal arrives).
    // A live terminal view when stdout is a terminal (and not --quiet), else the plain progress.
    let mut live = crate::live_view::LiveView::start_if_terminal(!args.quiet, &prefix, &scenario, args.mode, &run_dir);
    let mut progress = Progress::new(&run_dir, scenario.file.team.ticks, !args.quiet && live.is_none());
    handle.wait_until(None, |status| {
        progress.update();
        if let Some(view) = &mut live {
            view.show(status);
        }
        signal_received() || status.failed || status.process(WORLD_PROCESS).is_some_and(|p| p.clean_exits > 0 || p.gave_up || p.state == ProcessState::Exited)
    });
    // Agents and the base station exit on the world's final tick; give them time to flush.
    handle.wait_until(Some(Duration::from_secs(10)), |status| {
        if let Some(view) = &mut live {
            view.show(status);
        }
        status.processes.iter().all(|p| matches!(p.state, ProcessState::Exited | ProcessState::GaveUp | ProcessState::Stopped))
    });
    let report = handle.shutdown()?;
    if let Some(view) = live.take() {
        // Restores the terminal and prints the view's log of faults and decisions.
        if let Err(e) = view.finish(&handle.status()) {
            eprintln!("resmon run: live view: {e}");
        }
    }
    progress.update();
    progress.finish();
    crate::files::remove_run_files(&prefix);
    if signal_received() {
        return Err(RunError::Interrupted);
    }
    check_report(&report)?;
    let summary = write_outputs(&run_dir, &scenario).map_err(RunError::Outputs)?;
    Ok((summary, run_dir))
}

pub fn check_report(report: &SupervisorReport) -> Result<(), RunError> {
    let world_ok = report.process(WORLD_PROCESS).is_some_and(|p| p.last_exit.as_ref().is_some_and(|e| e.success()));
    if report.failed || !world_ok {
        let failed: Vec<String> = report
            .processes
            .iter()
            .filter(|p| p.gave_up || (p.critical && p.last_failure.is_some()))
            .map(|p| format!("{} ({})", p.name, p.last_failure.as_ref().map(|f| format!("{f:?}")).unwrap_or_else(|| "no clean exit".into())))
            .collect();
        return Err(RunError::Failed(if failed.is_empty() { "the world did not finish".into() } else { failed.join(", ") }));
    }
    Ok(())
}

/// The one line `resmon run` ends with.
pub fn final_line(s: &Summary, run_dir: &Path) -> String {
    format!("resmon run: {}, {} deadline misses, {} invalid messages; outputs in {}", reports::summary::outcome(s), s.deadline_misses, s.invalid_messages, run_dir.display())
}

/// What a run came to, in words: ticks, faults and their verdicts, OHO at the end.

/// Follows the world's and the base station's records to show progress.
pub struct Progress {
    ticks: u64,
    show: bool,
    tty: bool,
    world: JsonlTail,
    ticks_seen: u64,
    base: JsonlTail,
    last_print: Instant,
    /// The tick count last printed as a line (not on a terminal).
    ticks_printed: u64,
}

impl Progress {
    pub fn new(run_dir: &Path, ticks: u64, show: bool) -> Self {
        Self { ticks, show, tty: std::io::stdout().is_terminal(), world: JsonlTail::new(data_path(run_dir, "world.jsonl")), ticks_seen: 0, base: JsonlTail::new(data_path(run_dir, "base.jsonl")), last_print: Instant::now(), ticks_printed: 0 }
    }

    pub fn update(&mut self) {
        if !self.show || self.last_print.elapsed() < Duration::from_millis(250) {
            return;
        }
        self.last_print = Instant::now();
        // Counted, not parsed: only the number of world records matters here.
        self.ticks_seen += self.world.read_new::<serde::de::IgnoredAny>().len() as u64;
        for r in self.base.read_new::<BaseRecord>() {
            if let BaseRecord::Fault { tick, robot, sensor, verdict, added, .. } = r {
                self.clear_line();
                println!("  tick {tick}: robot {robot} lost sensor {sensor}: {verdict}{}", if added.is_empty() { String::new() } else { format!(", new edges {added:?}") });
            }
        }
        let line = format!("  tick {}/{}", self.ticks_seen, self.ticks);
        if self.tty {
            print!("\r{line}");
            let _ = std::io::stdout().flush();
        } else if self.ticks_seen > 0 && self.ticks_seen % 150 == 0 && self.ticks_seen != self.ticks_printed {
            self.ticks_printed = self.ticks_seen;
            println!("{line}");
        }
    }

    fn clear_line(&self) {
        if self.tty {
            print!("\r\x1b[2K");
        }
    }

    pub fn finish(&self) {
        if self.show && self.tty {
            println!();
        }
    }
}
