//! `resmon chaos`: kill processes of the paper experiment while it reconfigures, and check that
//! the runtime keeps its promises (issue "Crash recovery and chaos tests").
//!
//! One undisturbed lockstep run of the scenario is the reference; it gives the reconfiguration
//! windows (from a fault to the assembly of its new graph) and the outcome every disturbed run
//! must reach. Each chaos run starts `resmon run` in lockstep under its own service prefix, follows
//! it as a passive iceoryx2 subscriber (ticks, desired graphs, agent status, fault reports), and
//! injects one [`KillKind`]. After the run it checks:
//! - `resmon run` succeeded;
//! - the same final Γ and graph as the reference, or, where a robot was declared lost, every
//!   published decision equal to the planner's for the same state (the journal replayed offline
//!   through `base_station::station::StationCore`), and Γ of the robots never lost as in the
//!   reference;
//! - every fault of the reference in the journal accepted and decided exactly once (a lost robot
//!   may miss the faults it could not report), and no other fault;
//! - every alive robot OHO and the alive team connected at the end;
//! - a killed agent back in the loop — publishing a status of a tick with the current epoch —
//!   before the base station's lost-robot grace period ran out after the supervisor restarted it
//!   (measured from the moment the new process is first seen, polled every [`POLL`]). The time
//!   it took is a figure, reported against [`BACK_IN_LOOP_TARGET`] (a wall-clock bound is a
//!   property of the machine and the build, not a pass/fail rule);
//! - no process and no shared-memory file of the run left afterwards.
//!
//! `base-planning` runs set `RESMON_CHAOS_PLAN_DELAY_MS` so the base station pauses between
//! accepting a fault and deciding it; the kill lands in that pause, and the run also checks that
//! the restarted base station found the decision in flight.

use reports::Summary;
use runner::files::{run_files, RunChild};
use supervisor::procs::{pid_alive, pids_with_args, send_signal};
use base_station::journal::{read_journal, JournalEntry};
use planner::Policy;
use base_station::station::{Fault, StationCore};
use runtime::records::{agent_process, data_path, read_jsonl, WorldRecord, BASE_STATION_PROCESS};
use ipc_types::{AgentStatus, DesiredGraph, FaultReport, ServiceNames, ValidationContext, WorldTick, WORLD_TICK_FINAL};
use runtime::Inbox;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use team_model::Scenario;

pub mod hosts;
pub use hosts::{HostFaultKind, HostOutcome};

/// Lockstep deadlines a base-station kill may cost the run: the world's wait for the graph while
/// a slow restart is under way, and one more for the restarted station. (A station that stayed a
/// tick behind the world, as one did that dropped statuses of the next tick, missed one every
/// tick to the end.)
const BASE_RESTART_DEADLINE_MISSES: u64 = 2;

/// The target for a restarted agent's first status of the current epoch (release build).
pub const BACK_IN_LOOP_TARGET: Duration = Duration::from_secs(1);
/// The monitor stops waiting for a restarted agent after this long.
const BACK_IN_LOOP_GIVE_UP: Duration = Duration::from_secs(10);
/// How often the chaos monitor polls processes and subscriptions.
pub const POLL: Duration = Duration::from_millis(2);
/// The pause `base-planning` runs put between accepting and deciding a fault.
pub const PLAN_DELAY: Duration = Duration::from_millis(600);
/// The environment variable the base station reads for that pause (chaos testing only).
pub use base_station::protocol::PLAN_DELAY_ENV;
/// A status with this tick is an agent's hello, not an answer to a tick.
const HELLO_TICK: u64 = u64::MAX;

/// What a chaos run does to the process set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum)]
pub enum KillKind {
    /// SIGKILL one random agent at a random tick inside a reconfiguration window.
    Agent,
    /// SIGKILL two random agents at the same tick inside a window.
    AgentPair,
    /// SIGKILL one agent again each time it is back, until its restart budget is exhausted:
    /// the base station must then treat its robot as lost.
    AgentUntilLost,
    /// SIGSTOP one agent past the lost-robot grace period, then SIGCONT: lost, then rejoined.
    AgentStop,
    /// SIGKILL the base station while it plans a fault (between accepting and deciding it).
    BasePlanning,
    /// SIGKILL the base station the moment a fault report is on the wire.
    BaseReports,
}

impl KillKind {
    pub const ALL: [KillKind; 6] = [KillKind::Agent, KillKind::AgentPair, KillKind::AgentUntilLost, KillKind::AgentStop, KillKind::BasePlanning, KillKind::BaseReports];

    pub fn name(self) -> &'static str {
        match self {
            KillKind::Agent => "agent",
            KillKind::AgentPair => "agent-pair",
            KillKind::AgentUntilLost => "agent-until-lost",
            KillKind::AgentStop => "agent-stop",
            KillKind::BasePlanning => "base-planning",
            KillKind::BaseReports => "base-reports",
        }
    }

    fn loses_a_robot(self) -> bool {
        matches!(self, KillKind::AgentUntilLost | KillKind::AgentStop)
    }
}

#[derive(Debug, Clone, clap::Args)]
pub struct ChaosArgs {
    /// Scenario file (TOML); the embedded paper scenario when omitted.
    pub scenario: Option<PathBuf>,
    /// Runs of the `agent` kind (a random agent killed at a random tick of a reconfiguration;
    /// default 50); with --hosts, runs of each host fault kind (default 5).
    #[arg(long)]
    pub runs: Option<usize>,
    /// Runs of each other selected kind.
    #[arg(long, default_value_t = 2)]
    pub per_kind: usize,
    /// Kinds of process kills to run, comma-separated (default: all; --host-kinds with --hosts).
    #[arg(long, value_enum, value_delimiter = ',', conflicts_with = "hosts")]
    pub kinds: Option<Vec<KillKind>>,
    /// Seed of the kill points.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory: chaos.csv, the reference run, and the directories of failed runs.
    #[arg(long, default_value = "chaos")]
    pub out: PathBuf,
    /// Runs at a time (each is 11 processes for the paper scenario).
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// A run still going after this many seconds is killed and fails.
    #[arg(long, default_value_t = 240.0)]
    pub run_timeout_s: f64,
    /// Keep the directories of passing runs too.
    #[arg(long)]
    pub keep: bool,
    /// Directory of the workspace binaries (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// No progress lines on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Link and host faults instead of process kills: every run spread over the simulated hosts
    /// of this layout (see deploy/runner/launch/hosts-chaos.toml); writes OUT/chaos_hosts.csv.
    #[arg(long, value_name = "LAYOUT")]
    pub hosts: Option<PathBuf>,
    /// With --hosts: the fault kinds to run, comma-separated (default: all).
    #[arg(long, value_enum, value_delimiter = ',', requires = "hosts")]
    pub host_kinds: Option<Vec<HostFaultKind>>,
    /// Keep this many cores busy (spinning threads at normal priority) for the whole campaign:
    /// recovery on a machine whose other work does not stop.
    #[arg(long, default_value_t = 0)]
    pub load: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum ChaosError {
    #[error("{0}")]
    Scenario(#[from] team_model::ScenarioError),
    #[error("{0}")]
    Argument(String),
    #[error("{what}: {source}")]
    Io { what: String, source: std::io::Error },
    #[error("the reference run failed: {0}")]
    Reference(String),
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> ChaosError {
    let what = what.into();
    move |source| ChaosError::Io { what, source }
}

/// A reconfiguration of the reference run: from the fault's tick to the assembly of its graph.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// 1-based, as in summary.json.
    pub robot: usize,
    pub sensor: usize,
    pub start: u64,
    pub end: u64,
}

/// What the undisturbed run did.
#[derive(Debug, Clone)]
pub struct Reference {
    pub summary: Summary,
    pub windows: Vec<Window>,
    /// Faults accepted, 0-based (robot, sensor).
    pub faults: BTreeSet<(u32, u32)>,
}

/// When the kill happens.
#[derive(Debug, Clone, PartialEq)]
pub enum Trigger {
    /// When the world has published this tick.
    AtTick(u64),
    /// This long after the report of this fault (0-based robot, sensor) is first seen.
    AfterReport { robot: u32, sensor: u32, delay: Duration },
}

/// One chaos run.
#[derive(Debug, Clone, PartialEq)]
pub struct KillPlan {
    pub id: usize,
    pub kind: KillKind,
    /// Robots (1-based) to kill or stop; empty for the base station.
    pub targets: Vec<usize>,
    pub trigger: Trigger,
    /// How many times the target is killed (each time after it is back).
    pub kills: u32,
    /// Longest SIGSTOP (`agent-stop`): the agent is continued as soon as it is declared lost.
    pub stop_for: Duration,
    pub window: Window,
}

impl KillPlan {
    fn describe_targets(&self) -> String {
        if self.targets.is_empty() { BASE_STATION_PROCESS.into() } else { self.targets.iter().map(agent_process).collect::<Vec<_>>().join("+") }
    }

    fn describe_trigger(&self) -> String {
        match &self.trigger {
            Trigger::AtTick(t) => format!("tick {t}"),
            Trigger::AfterReport { robot, sensor, delay } => format!("report r{} s{} +{} ms", robot + 1, sensor + 1, delay.as_millis()),
        }
    }
}

/// The runs of a chaos campaign: `runs` agent kills, `per_kind` runs of every other kind;
/// kill points drawn from `seed`. Pure, so the same arguments give the same campaign.
pub fn plan_runs(reference: &Reference, robots: usize, kinds: &[KillKind], runs: usize, per_kind: usize, seed: u64, budget: u32, lost_grace: Duration) -> Result<Vec<KillPlan>, ChaosError> {
    if reference.windows.is_empty() {
        return Err(ChaosError::Argument("the reference run has no reconfiguration: nothing to disturb".into()));
    }
    if robots < 2 {
        return Err(ChaosError::Argument("a chaos run needs at least two robots".into()));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut plans = Vec::new();
    let mut kinds: Vec<KillKind> = kinds.to_vec();
    kinds.sort();
    kinds.dedup();
    for kind in kinds {
        let count = if kind == KillKind::Agent { runs } else { per_kind };
        for k in 0..count {
            // Agent kills draw their window; the others walk through the windows in turn.
            let window = if kind == KillKind::Agent { reference.windows[rng.gen_range(0..reference.windows.len())].clone() } else { reference.windows[k % reference.windows.len()].clone() };
            let tick = rng.gen_range(window.start..=window.end);
            let mut robot = || rng.gen_range(1..=robots);
            let (targets, trigger) = match kind {
                KillKind::Agent | KillKind::AgentUntilLost | KillKind::AgentStop => (vec![robot()], Trigger::AtTick(tick)),
                KillKind::AgentPair => {
                    let a = robot();
                    let mut b = robot();
                    while b == a {
                        b = robot();
                    }
                    (vec![a.min(b), a.max(b)], Trigger::AtTick(tick))
                }
                KillKind::BasePlanning | KillKind::BaseReports => {
                    let delay = if kind == KillKind::BasePlanning { PLAN_DELAY / 2 } else { Duration::ZERO };
                    (vec![], Trigger::AfterReport { robot: window.robot as u32 - 1, sensor: window.sensor as u32 - 1, delay })
                }
            };
            let kills = if kind == KillKind::AgentUntilLost { budget + 1 } else if kind == KillKind::AgentStop { 0 } else { 1 };
            plans.push(KillPlan { id: plans.len() + 1, kind, targets, trigger, kills, stop_for: lost_grace + Duration::from_secs(2), window });
        }
    }
    Ok(plans)
}

/// The outcome of one chaos run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub plan: KillPlan,
    /// Ticks at which the kills (or the stop) happened.
    pub kill_ticks: Vec<u64>,
    /// Restarts of killed processes seen.
    pub restarts: usize,
    /// Wall time from each restart of a killed agent to its first status of the current epoch.
    pub back_in_loop_ms: Vec<f64>,
    pub wall_s: f64,
    /// Empty when every check held.
    pub failures: Vec<String>,
    pub dir: PathBuf,
}

impl RunOutcome {
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

/// Where the runs find their binaries and scenario.
struct Setup {
    resmon: PathBuf,
    scenario: Scenario,
    scenario_path: PathBuf,
    timeout: Duration,
    /// The base station's lost-robot grace period: a restarted agent must be back before it.
    lost_grace: Duration,
    /// An agent's restart budget.
    budget: u32,
}

/// What a campaign gave: the table to print and whether every run passed.
pub struct Campaign {
    pub table: String,
    pub passed: bool,
}

/// Runs a campaign: the process kills ([`run`]) or, with `--hosts`, the link and host faults
/// ([`hosts`]); `--load` keeps cores busy meanwhile.
pub fn run_campaign(args: &ChaosArgs) -> Result<Campaign, ChaosError> {
    let _load = Load::start(args.load);
    match &args.hosts {
        None => run(args).map(|(outcomes, table)| Campaign { passed: outcomes.iter().all(RunOutcome::passed), table }),
        Some(layout) => {
            let (setup, out) = prepare(args)?;
            if !args.quiet {
                eprintln!("chaos: reference run (undisturbed, one host)");
            }
            let reference = reference_run(&setup, &out.join("reference"))?;
            let (outcomes, table) = hosts::run_hosts(args, layout, &out, &setup, &reference)?;
            Ok(Campaign { passed: outcomes.iter().all(HostOutcome::passed), table })
        }
    }
}

/// Spinning threads that keep `n` cores busy until dropped.
struct Load {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Load {
    fn start(n: usize) -> Self {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let threads = (0..n)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        std::hint::spin_loop();
                    }
                })
            })
            .collect();
        Self { stop, threads }
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// The checked arguments, the scenario written to OUT/scenario.toml, the binaries.
fn prepare(args: &ChaosArgs) -> Result<(Setup, PathBuf), ChaosError> {
    if args.jobs == 0 {
        return Err(ChaosError::Argument("--jobs must be at least 1".into()));
    }
    if !(args.run_timeout_s.is_finite() && args.run_timeout_s > 0.0) {
        return Err(ChaosError::Argument(format!("--run-timeout-s must be positive, got {}", args.run_timeout_s)));
    }
    let scenario = team_model::embedded::load_scenario(args.scenario.as_deref())?;
    std::fs::create_dir_all(&args.out).map_err(io(format!("cannot create {}", args.out.display())))?;
    let out = args.out.canonicalize().map_err(io(format!("cannot resolve {}", args.out.display())))?;
    let scenario_path = out.join("scenario.toml");
    std::fs::write(&scenario_path, scenario.to_toml()).map_err(io("cannot write scenario.toml"))?;
    let bin_dir = bench::binary_dir(args.bin_dir.as_deref(), "resmon").map_err(|e| ChaosError::Argument(e.to_string()))?;
    let launch = supervisor::launch::LaunchFile::from_toml_str(runner::DEFAULT_LAUNCH_TOML).map_err(|e| ChaosError::Argument(e.to_string()))?;
    let budget = launch.processes.iter().find(|p| p.name.starts_with("agent")).map(|p| p.max_restarts).unwrap_or(3);
    let lost_grace = launch.supervisor.robot_lost_grace().ok().flatten().unwrap_or(Duration::from_secs(3));
    Ok((Setup { resmon: bin_dir.join("resmon"), scenario, scenario_path, timeout: Duration::from_secs_f64(args.run_timeout_s), lost_grace, budget }, out))
}

/// Runs `work` on every plan, `jobs` at a time; `done(k, total, outcome)` as each finishes.
fn run_parallel<P: Send, O: Send>(plans: Vec<P>, jobs: usize, work: impl Fn(P) -> O + Sync, mut done: impl FnMut(usize, usize, &O)) -> Vec<O> {
    let total = plans.len();
    let (work_tx, work_rx) = crossbeam::channel::unbounded::<P>();
    for p in plans {
        let _ = work_tx.send(p);
    }
    drop(work_tx);
    let (done_tx, done_rx) = crossbeam::channel::unbounded::<O>();
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(total.max(1)) {
            let (work_rx, done_tx, work) = (work_rx.clone(), done_tx.clone(), &work);
            scope.spawn(move || {
                for plan in work_rx {
                    let _ = done_tx.send(work(plan));
                }
            });
        }
        drop(done_tx);
        let mut outcomes = Vec::with_capacity(total);
        for o in done_rx.iter() {
            done(outcomes.len() + 1, total, &o);
            outcomes.push(o);
        }
        outcomes
    })
}

/// Runs a campaign of process kills: the reference, then every plan (`jobs` at a time). Returns
/// the outcomes in plan order and the table to print; writes `OUT/chaos.csv`.
pub fn run(args: &ChaosArgs) -> Result<(Vec<RunOutcome>, String), ChaosError> {
    let (setup, out) = prepare(args)?;
    let progress = |line: String| {
        if !args.quiet {
            eprintln!("{line}");
        }
    };
    progress("chaos: reference run (undisturbed)".into());
    let reference = reference_run(&setup, &out.join("reference"))?;
    let kinds = args.kinds.clone().unwrap_or_else(|| KillKind::ALL.to_vec());
    let plans = plan_runs(&reference, setup.scenario.robot_count(), &kinds, args.runs.unwrap_or(50), args.per_kind, args.seed, setup.budget, setup.lost_grace)?;
    let mut outcomes = run_parallel(
        plans,
        args.jobs,
        |plan| {
            let dir = out.join(format!("run-{:03}", plan.id));
            execute(&setup, &reference, plan, &dir)
        },
        |done, total, o: &RunOutcome| {
            progress(format!(
                "chaos: {done}/{total} run {} {} {} at {}: {}",
                o.plan.id,
                o.plan.kind.name(),
                o.plan.describe_targets(),
                o.plan.describe_trigger(),
                if o.passed() { "ok".to_string() } else { format!("FAILED: {}", o.failures.join("; ")) }
            ));
            if o.passed() && !args.keep {
                let _ = std::fs::remove_dir_all(&o.dir);
            }
        },
    );
    outcomes.sort_by_key(|o| o.plan.id);
    std::fs::write(out.join("chaos.csv"), outcomes_csv(&outcomes)).map_err(io("cannot write chaos.csv"))?;
    let table = outcomes_table(&outcomes, &out);
    Ok((outcomes, table))
}

/// Runs `resmon run` to its end; returns its failures (empty when it succeeded). A failure says
/// what the run got to ([`run_progress`]): once CI is over, the run's directory is gone.
fn finish_run(child: &mut RunChild, timeout: Duration) -> Vec<String> {
    match child.wait(timeout) {
        Ok((status, _, stderr)) if !status.success() => {
            let tail: Vec<&str> = stderr.lines().rev().take(3).collect();
            let tail = tail.into_iter().rev().collect::<Vec<_>>().join(" | ");
            let killed = if child.killed_on_timeout() { format!(" (killed on its {} s timeout)", timeout.as_secs_f64()) } else { String::new() };
            let said = if tail.is_empty() { String::new() } else { format!(" {tail};") };
            vec![format!("resmon run exited with {status}{killed}:{said} {}", run_progress(&child.out, PROGRESS_LOGS))]
        }
        Ok(_) => Vec::new(),
        Err(e) => vec![format!("resmon run: {e}")],
    }
}

/// How many logs' last lines a failed run's message carries.
const PROGRESS_LOGS: usize = 4;

/// What the run in `dir` got to: the world's ticks, and the last line of the `logs` logs that
/// were written last (a run killed on its timeout prints nothing of its own).
fn run_progress(dir: &Path, logs: usize) -> String {
    let world = std::fs::read_to_string(data_path(dir, "world.jsonl")).map_or(0, |t| t.lines().count());
    let mut written: Vec<(std::time::SystemTime, String, String)> = std::fs::read_dir(dir.join(supervisor::supervisor::LOG_DIR))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let modified = e.metadata().and_then(|m| m.modified()).ok()?;
            let text = std::fs::read_to_string(e.path()).ok()?;
            let last = text.lines().rev().find(|l| !l.trim().is_empty())?.trim().to_string();
            Some((modified, e.file_name().to_string_lossy().into_owned(), last))
        })
        .collect();
    written.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| a.1.cmp(&b.1)));
    let lines: Vec<String> = written.into_iter().take(logs).map(|(_, name, last)| format!("{name}: {last}")).collect();
    format!("the world had published {world} ticks; last written logs: {}", if lines.is_empty() { "none".to_string() } else { lines.join(" | ") })
}

fn read_summary(dir: &Path) -> Result<Summary, String> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// The undisturbed run.
fn reference_run(setup: &Setup, dir: &Path) -> Result<Reference, ChaosError> {
    let prefix = format!("c{}", runner::run::unique_prefix());
    let scenario = setup.scenario_path.display().to_string();
    let mut child = RunChild::start(&setup.resmon, dir, &prefix, &[&scenario, "--mode", "lockstep"], &[]).map_err(io(format!("cannot start {}", setup.resmon.display())))?;
    let failures = finish_run(&mut child, setup.timeout);
    if !failures.is_empty() {
        return Err(ChaosError::Reference(failures.join("; ")));
    }
    let summary = read_summary(dir).map_err(ChaosError::Reference)?;
    let entries = read_journal(&data_path(dir, "base.journal")).map_err(|e| ChaosError::Reference(e.to_string()))?;
    let faults = accepted_faults(&entries).into_keys().collect();
    let windows = summary
        .faults
        .iter()
        .filter(|f| f.verdict == ipc_types::Verdict::Reconfigured)
        .map(|f| Window { robot: f.robot, sensor: f.sensor, start: f.tick, end: f.assembled_tick.unwrap_or(f.tick).max(f.tick) })
        .collect();
    Ok(Reference { summary, windows, faults })
}

/// How many times each fault (0-based robot, sensor) was accepted.
fn accepted_faults(entries: &[JournalEntry]) -> BTreeMap<(u32, u32), usize> {
    let mut counts = BTreeMap::new();
    for e in entries {
        if let JournalEntry::FaultAccepted { robot, sensor, .. } = e {
            *counts.entry((*robot, *sensor)).or_insert(0) += 1;
        }
    }
    counts
}

fn decided_faults(entries: &[JournalEntry]) -> BTreeMap<(u32, u32), usize> {
    let mut counts = BTreeMap::new();
    for e in entries {
        if let JournalEntry::Decision { robot, sensor, .. } = e {
            *counts.entry((*robot, *sensor)).or_insert(0) += 1;
        }
    }
    counts
}

/// The run's iceoryx2 traffic as the chaos monitor sees it (a passive subscriber).
struct Monitor {
    ctx: ValidationContext,
    ticks: Inbox<WorldTick>,
    statuses: Inbox<AgentStatus>,
    graphs: Inbox<DesiredGraph>,
    reports: Inbox<FaultReport>,
    // Dropped last: the ports above belong to it.
    _node: iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>,
}

/// What the monitor saw in one poll.
#[derive(Default)]
struct Seen {
    /// (robot 0-based, tick, epoch) of each status.
    statuses: Vec<(u32, u64, u64)>,
    reports: Vec<(u32, u32)>,
}

impl Monitor {
    fn open(prefix: &str, s: &Scenario) -> Result<Self, String> {
        let ctx = runtime::shell::validation_context(s).map_err(|e| e.to_string())?;
        let config = ipc_types::iceoryx2_config(prefix, s.robot_count() as u32).map_err(|e| e.to_string())?;
        let node = runtime::create_node(&config, "chaos_monitor").map_err(|e| e.to_string())?;
        let names = ServiceNames::new(prefix).map_err(|e| e.to_string())?;
        let e = |e: runtime::IpcError| e.to_string();
        Ok(Self {
            ticks: Inbox::create(&node, &names, &ctx).map_err(e)?,
            statuses: Inbox::create(&node, &names, &ctx).map_err(e)?,
            graphs: Inbox::create(&node, &names, &ctx).map_err(e)?,
            reports: Inbox::create(&node, &names, &ctx).map_err(e)?,
            ctx,
            _node: node,
        })
    }

    fn poll(&self, state: &mut RunState) -> Seen {
        let mut seen = Seen::default();
        self.ticks.drain(&self.ctx, |t| {
            state.tick = Some(state.tick.map_or(t.tick, |old| old.max(t.tick)));
            state.finished |= t.flags & WORLD_TICK_FINAL != 0;
        });
        self.graphs.drain(&self.ctx, |g| {
            if g.epoch >= state.epoch {
                state.alive = Some(g.alive);
            }
            state.epoch = state.epoch.max(g.epoch);
        });
        self.statuses.drain(&self.ctx, |m| seen.statuses.push((m.robot, m.tick, m.epoch)));
        self.reports.drain(&self.ctx, |r| seen.reports.push((r.robot, r.sensor)));
        seen
    }
}

/// The monitor's view of the run.
#[derive(Default)]
struct RunState {
    tick: Option<u64>,
    epoch: u64,
    /// The alive robots of the newest desired graph.
    alive: Option<u128>,
    finished: bool,
}

/// A killed process the monitor waits to see restarted and back in the loop.
struct Awaiting {
    /// 1-based robot; `None` for the base station.
    robot: Option<usize>,
    old_pids: Vec<i32>,
    restarted_at: Option<Instant>,
}

fn agent_pids(prefix: &str, robot: usize) -> Vec<i32> {
    pids_with_args(&[&format!("--robot {robot}"), &format!("--prefix {prefix}")])
}

fn base_pids(prefix: &str) -> Vec<i32> {
    pids_with_args(&["--robot-lost-grace-s", &format!("--prefix {prefix}")])
}

fn target_pids(prefix: &str, robot: Option<usize>) -> Vec<i32> {
    match robot {
        Some(r) => agent_pids(prefix, r),
        None => base_pids(prefix),
    }
}

/// Runs one plan and checks its outcome.
fn execute(setup: &Setup, reference: &Reference, plan: KillPlan, dir: &Path) -> RunOutcome {
    let started = Instant::now();
    let mut outcome = RunOutcome { plan, kill_ticks: Vec::new(), restarts: 0, back_in_loop_ms: Vec::new(), wall_s: 0.0, failures: Vec::new(), dir: dir.to_path_buf() };
    let prefix = format!("c{}", runner::run::unique_prefix());
    let scenario = setup.scenario_path.display().to_string();
    let delay = PLAN_DELAY.as_millis().to_string();
    let env: Vec<(&str, &str)> = if outcome.plan.kind == KillKind::BasePlanning { vec![(PLAN_DELAY_ENV, delay.as_str())] } else { vec![] };
    let mut child = match RunChild::start(&setup.resmon, dir, &prefix, &[&scenario, "--mode", "lockstep"], &env) {
        Ok(c) => c,
        Err(e) => {
            outcome.failures.push(format!("cannot start resmon run: {e}"));
            return outcome;
        }
    };
    if let Err(e) = disturb(setup, &mut child, &prefix, &mut outcome) {
        outcome.failures.push(e);
    }
    outcome.failures.extend(finish_run(&mut child, setup.timeout.saturating_sub(started.elapsed())));
    outcome.failures.extend(leftovers(&prefix, || pids_with_args(&[&format!("--prefix {prefix}")])));
    drop(child);
    if outcome.failures.is_empty() {
        outcome.failures.extend(check_outcome(&setup.scenario, reference, &outcome, setup.lost_grace));
    }
    outcome.wall_s = started.elapsed().as_secs_f64();
    outcome
}

/// Follows the run and applies the plan until the world's last tick.
fn disturb(setup: &Setup, child: &mut RunChild, prefix: &str, outcome: &mut RunOutcome) -> Result<(), String> {
    let plan = outcome.plan.clone();
    let deadline = Instant::now() + setup.timeout;
    // The services exist once the run is up; until then opening may fail.
    let monitor = loop {
        match Monitor::open(prefix, &setup.scenario) {
            Ok(m) => break m,
            Err(e) if Instant::now() > deadline || child.has_exited() => return Err(format!("cannot follow the run: {e}")),
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    };
    let mut state = RunState::default();
    let mut report_seen: Option<Instant> = None;
    let mut kills_done = 0u32;
    let mut stopped: Option<(Instant, Vec<i32>)> = None;
    let mut awaiting: Vec<Awaiting> = Vec::new();
    while !state.finished && !child.has_exited() && Instant::now() < deadline {
        let seen = monitor.poll(&mut state);
        if let Trigger::AfterReport { robot, sensor, .. } = plan.trigger {
            if report_seen.is_none() && seen.reports.contains(&(robot, sensor)) {
                report_seen = Some(Instant::now());
            }
        }
        // Restarts, and restarted agents back in the loop.
        for a in awaiting.iter_mut() {
            if a.restarted_at.is_none() && target_pids(prefix, a.robot).iter().any(|p| !a.old_pids.contains(p)) {
                a.restarted_at = Some(Instant::now());
                outcome.restarts += 1;
            }
        }
        let epoch = state.epoch;
        awaiting.retain(|a| match (a.robot, a.restarted_at) {
            (Some(r), Some(at)) => {
                let back = seen.statuses.iter().any(|&(robot, tick, e)| robot as usize + 1 == r && tick != HELLO_TICK && e == epoch);
                if back {
                    outcome.back_in_loop_ms.push(at.elapsed().as_secs_f64() * 1e3);
                } else if at.elapsed() > BACK_IN_LOOP_GIVE_UP {
                    outcome.back_in_loop_ms.push(f64::INFINITY);
                    return false;
                }
                !back
            }
            (None, Some(_)) => false,
            _ => true,
        });
        let fire = match plan.trigger {
            Trigger::AtTick(t) => state.tick.is_some_and(|now| now >= t),
            Trigger::AfterReport { delay, .. } => report_seen.is_some_and(|at| at.elapsed() >= delay),
        };
        // Kill (again) once the previous kill's process is back, until the plan's count.
        if fire && kills_done < plan.kills && awaiting.is_empty() {
            let robots: Vec<Option<usize>> = if plan.targets.is_empty() { vec![None] } else { plan.targets.iter().map(|&r| Some(r)).collect() };
            let mut victims = Vec::new();
            for robot in robots {
                let pids = target_pids(prefix, robot);
                if pids.is_empty() {
                    return Err(format!("no process of {} to kill at tick {:?}", robot.map(agent_process).unwrap_or(BASE_STATION_PROCESS.into()), state.tick));
                }
                victims.push((robot, pids));
            }
            for (_, pids) in &victims {
                for &p in pids {
                    send_signal(p, libc::SIGKILL);
                }
            }
            kills_done += 1;
            outcome.kill_ticks.push(state.tick.unwrap_or(0));
            // The last kill of `agent-until-lost` exhausts the budget: no restart follows.
            if !(plan.kind == KillKind::AgentUntilLost && kills_done == plan.kills) {
                awaiting.extend(victims.into_iter().map(|(robot, old_pids)| Awaiting { robot, old_pids, restarted_at: None }));
            }
        }
        if fire && plan.kind == KillKind::AgentStop && outcome.kill_ticks.is_empty() {
            let pids = agent_pids(prefix, plan.targets[0]);
            if pids.is_empty() {
                return Err(format!("no process of agent-{} to stop", plan.targets[0]));
            }
            for &p in &pids {
                send_signal(p, libc::SIGSTOP);
            }
            outcome.kill_ticks.push(state.tick.unwrap_or(0));
            stopped = Some((Instant::now(), pids));
        }
        if let Some((at, pids)) = &stopped {
            // Continued once declared lost: in lockstep the rest of the run may take less than
            // a second once the world no longer waits for the stopped agent.
            let declared_lost = state.alive.is_some_and(|alive| alive & (1u128 << (plan.targets[0] - 1)) == 0);
            if declared_lost || at.elapsed() >= plan.stop_for {
                for &p in pids {
                    send_signal(p, libc::SIGCONT);
                }
                stopped = None;
            }
        }
        std::thread::sleep(POLL);
    }
    if let Some((_, pids)) = stopped {
        for p in pids {
            send_signal(p, libc::SIGCONT);
        }
    }
    let expected = if plan.kind == KillKind::AgentStop { 1 } else { plan.kills as usize };
    if outcome.kill_ticks.len() < expected {
        return Err(format!("the run ended before the plan was carried out ({} of {expected} kills)", outcome.kill_ticks.len()));
    }
    if !awaiting.is_empty() {
        return Err(format!("{} killed process(es) not back in the loop by the end of the run", awaiting.len()));
    }
    Ok(())
}

/// Processes (as `find` lists them) or shared-memory files of the run still there shortly after
/// it ended.
fn leftovers(prefix: &str, find: impl Fn() -> Vec<i32>) -> Vec<String> {
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut pids = find();
    while !pids.is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
        pids = find();
    }
    let mut out = Vec::new();
    let alive: Vec<i32> = pids.into_iter().filter(|&p| pid_alive(p)).collect();
    if !alive.is_empty() {
        out.push(format!("processes left after the run: {alive:?}"));
    }
    let files = run_files(prefix);
    if !files.is_empty() {
        out.push(format!("{} shared-memory file(s) left after the run, e.g. {}", files.len(), files[0].display()));
    }
    out
}

/// Every fault of the reference accepted and decided exactly once, and no other; only a robot
/// that was lost (1-based, in `ever_lost`) may miss its own.
fn faults_once(reference: &Reference, entries: &[JournalEntry], ever_lost: &BTreeSet<usize>) -> Vec<String> {
    let mut failures = Vec::new();
    for (what, counts) in [("accepted", accepted_faults(entries)), ("decided", decided_faults(entries))] {
        for (&(r, k), &n) in &counts {
            if n != 1 {
                failures.push(format!("fault of robot {} sensor {} {what} {n} times", r + 1, k + 1));
            }
            if !reference.faults.contains(&(r, k)) {
                failures.push(format!("fault of robot {} sensor {} {what}, but the reference run has no such fault", r + 1, k + 1));
            }
        }
        for &(r, k) in &reference.faults {
            if !counts.contains_key(&(r, k)) && !ever_lost.contains(&(r as usize + 1)) {
                failures.push(format!("fault of robot {} sensor {} never {what}", r + 1, k + 1));
            }
        }
    }
    failures
}

/// Every check of a finished run against the reference.
fn check_outcome(s: &Scenario, reference: &Reference, o: &RunOutcome, lost_grace: Duration) -> Vec<String> {
    let mut failures = Vec::new();
    let summary = match read_summary(&o.dir) {
        Ok(x) => x,
        Err(e) => return vec![e],
    };
    let entries = match read_journal(&data_path(&o.dir, "base.journal")) {
        Ok(e) => e,
        Err(e) => return vec![format!("journal: {e}")],
    };
    let ever_lost: BTreeSet<usize> = summary.team_changes.iter().flat_map(|c| c.lost.iter().copied()).collect();

    failures.extend(faults_once(reference, &entries, &ever_lost));

    // The final state.
    if o.plan.kind.loses_a_robot() {
        let target = o.plan.targets[0];
        if !ever_lost.contains(&target) {
            failures.push(format!("robot {target} was never declared lost"));
        }
        let expect_lost_at_end: Vec<usize> = if o.plan.kind == KillKind::AgentUntilLost { vec![target] } else { vec![] };
        if summary.lost_robots != expect_lost_at_end {
            failures.push(format!("robots lost at the end: {:?}, expected {:?}", summary.lost_robots, expect_lost_at_end));
        }
    } else if !ever_lost.is_empty() {
        failures.push(format!("robots {ever_lost:?} were declared lost, though every killed agent came back"));
    }
    if ever_lost.is_empty() {
        if summary.final_edges != reference.summary.final_edges {
            failures.push(format!("final graph {:?} differs from the reference's {:?}", summary.final_edges, reference.summary.final_edges));
        }
        if summary.final_resources != reference.summary.final_resources {
            failures.push(format!("final Γ {:?} differs from the reference's {:?}", summary.final_resources, reference.summary.final_resources));
        }
    } else {
        for (i, (got, want)) in summary.final_resources.iter().zip(&reference.summary.final_resources).enumerate() {
            if !ever_lost.contains(&(i + 1)) && got != want {
                failures.push(format!("final sensors of robot {} {got:?} differ from the reference's {want:?}", i + 1));
            }
        }
        failures.extend(replay_decisions(s, &o.dir, &entries));
    }
    if !summary.final_team_oho {
        failures.push("not every alive robot is OHO (or the alive team is not connected) at the end".into());
    }

    // Restarted agents back in the loop before the base station would declare them lost.
    for ms in &o.back_in_loop_ms {
        if ms.is_infinite() {
            failures.push(format!("a restarted agent published no status of the current epoch within {} s", BACK_IN_LOOP_GIVE_UP.as_secs()));
        } else if *ms > lost_grace.as_secs_f64() * 1e3 {
            failures.push(format!(
                "a restarted agent took {ms:.0} ms to publish a status of the current epoch, past the lost-robot grace period ({} ms)",
                lost_grace.as_millis()
            ));
        }
    }
    let expected_restarts = match o.plan.kind {
        KillKind::Agent | KillKind::BasePlanning | KillKind::BaseReports => 1,
        KillKind::AgentPair => 2,
        KillKind::AgentUntilLost => o.plan.kills as usize - 1,
        KillKind::AgentStop => 0,
    };
    if o.restarts != expected_restarts {
        failures.push(format!("{} restart(s) seen, expected {expected_restarts}", o.restarts));
    }
    if matches!(o.plan.kind, KillKind::BasePlanning | KillKind::BaseReports) && summary.deadline_misses > BASE_RESTART_DEADLINE_MISSES {
        failures.push(format!(
            "{} lockstep deadlines missed after the base station's restart (at most {BASE_RESTART_DEADLINE_MISSES}): it did not catch up with the world",
            summary.deadline_misses
        ));
    }
    if o.plan.kind == KillKind::BasePlanning {
        let log = std::fs::read_to_string(o.dir.join("logs/base_station.log")).unwrap_or_default();
        if !log.lines().any(|l| l.contains("decision(s) in flight") && !l.contains(", 0 decision(s) in flight")) {
            failures.push("the restarted base station found no decision in flight: the kill missed the planning window".into());
        }
    }
    failures
}

/// Replays the journal through a fresh `StationCore` with the poses the world recorded, and
/// compares every published state with the planner's.
fn replay_decisions(s: &Scenario, dir: &Path, entries: &[JournalEntry]) -> Vec<String> {
    let world: Vec<WorldRecord> = match read_jsonl(&data_path(dir, "world.jsonl")) {
        Ok(w) => w,
        Err(e) => return vec![format!("world records: {e}")],
    };
    let poses_at = |tick: u64| world.iter().find(|w| w.tick == tick).map(|w| w.poses.clone());
    let mut station = StationCore::new(s, Policy::Exact);
    let mut failures = Vec::new();
    for (k, e) in entries.iter().enumerate() {
        let (published, mine) = match e {
            JournalEntry::Decision { robot, sensor, detected_tick, state, .. } => {
                let Some(poses) = poses_at(state.decided_tick) else {
                    failures.push(format!("journal entry {k}: no world record of tick {}", state.decided_tick));
                    continue;
                };
                station.decide(Fault { detected_tick: *detected_tick, robot: *robot as usize, sensor: *sensor as usize }, state.decided_tick, &poses);
                (state, station.team_state(state.decided_tick))
            }
            JournalEntry::TeamChanged { lost, rejoined, state, .. } => {
                let Some(poses) = poses_at(state.decided_tick) else {
                    failures.push(format!("journal entry {k}: no world record of tick {}", state.decided_tick));
                    continue;
                };
                let mask = |v: &[u32]| v.iter().fold(0u128, |m, &i| m | 1u128 << i);
                station.change_team(mask(lost), mask(rejoined), state.decided_tick, &poses);
                (state, station.team_state(state.decided_tick))
            }
            _ => continue,
        };
        if (&mine.edges, &mine.resources, mine.alive) != (&published.edges, &published.resources, published.alive) {
            failures.push(format!("journal entry {k} ({}): the base station published edges {:?}, the planner gives {:?}", base_station::journal::describe(e), published.edges, mine.edges));
        }
    }
    failures
}

/// `OUT/chaos.csv`: one row per run.
pub fn outcomes_csv(outcomes: &[RunOutcome]) -> String {
    let mut out = String::from("run,kind,targets,trigger,window_start,window_end,kill_ticks,restarts,max_back_in_loop_ms,wall_s,result,failures\n");
    for o in outcomes {
        let max_back = o.back_in_loop_ms.iter().cloned().fold(f64::NAN, f64::max);
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{:.1},{},\"{}\"",
            o.plan.id,
            o.plan.kind.name(),
            o.plan.describe_targets(),
            o.plan.describe_trigger(),
            o.plan.window.start,
            o.plan.window.end,
            o.kill_ticks.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(" "),
            o.restarts,
            if max_back.is_nan() { String::new() } else { format!("{max_back:.1}") },
            o.wall_s,
            if o.passed() { "pass" } else { "FAIL" },
            o.failures.join("; ").replace('"', "'")
        );
    }
    out
}

/// The table `resmon chaos` prints.
pub fn outcomes_table(outcomes: &[RunOutcome], out: &Path) -> String {
    let mut t = format!("{:>4}  {:<17} {:<16} {:<26} {:>11}  {:>8}  {:>9}  result\n", "run", "kind", "target", "trigger", "kill ticks", "restarts", "back (ms)");
    for o in outcomes {
        let max_back = o.back_in_loop_ms.iter().cloned().fold(f64::NAN, f64::max);
        let ticks = o.kill_ticks.iter().map(|t| t.to_string()).collect::<Vec<_>>().join(" ");
        let _ = writeln!(
            t,
            "{:>4}  {:<17} {:<16} {:<26} {:>11}  {:>8}  {:>9}  {}",
            o.plan.id,
            o.plan.kind.name(),
            o.plan.describe_targets(),
            o.plan.describe_trigger(),
            ticks,
            o.restarts,
            if max_back.is_nan() { "-".into() } else { format!("{max_back:.0}") },
            if o.passed() { "pass".to_string() } else { format!("FAIL: {}", o.failures.join("; ")) }
        );
    }
    let passed = outcomes.iter().filter(|o| o.passed()).count();
    let _ = writeln!(t, "{passed}/{} runs passed; table in {}", outcomes.len(), out.join("chaos.csv").display());
    t += &back_in_loop_line(outcomes);
    t
}

/// The distribution of the restarted agents' times back in the loop, against the target.
pub fn back_in_loop_line(outcomes: &[RunOutcome]) -> String {
    let mut ms: Vec<f64> = outcomes.iter().flat_map(|o| o.back_in_loop_ms.iter().copied()).filter(|m| m.is_finite()).collect();
    let target = BACK_IN_LOOP_TARGET.as_secs_f64() * 1e3;
    if ms.is_empty() {
        return format!("no restarted agent timed (target ≤ {target:.0} ms)\n");
    }
    ms.sort_by(f64::total_cmp);
    let within = ms.iter().filter(|&&m| m <= target).count();
    let pct = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    format!(
        "restarted agents back in the loop: {} timed, median {:.0} ms, p90 {:.0} ms, max {:.0} ms; {within}/{} within the target ≤ {target:.0} ms\n",
        ms.len(),
        pct(0.5),
        pct(0.9),
        ms[ms.len() - 1],
        ms.len()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_run_says_how_far_its_world_got_and_what_its_newest_logs_said_last() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(run_progress(dir.path(), 2), "the world had published 0 ticks; last written logs: none");
        std::fs::create_dir_all(dir.path().join("data")).unwrap();
        std::fs::write(data_path(dir.path(), "world.jsonl"), "{}\n{}\n{}\n").unwrap();
        let logs = dir.path().join(supervisor::supervisor::LOG_DIR);
        std::fs::create_dir_all(&logs).unwrap();
        let epoch = std::time::SystemTime::UNIX_EPOCH;
        for (name, text, age_s) in [("old.log", "started\nold news\n", 30), ("agent-3.log", "tick 10\nwaiting for tick 174\n\n", 10), ("world.log", "published tick 173", 20)] {
            let path = logs.join(name);
            std::fs::write(&path, text).unwrap();
            std::fs::File::options().write(true).open(&path).unwrap().set_modified(epoch + Duration::from_secs(1_000 - age_s)).unwrap();
        }
        assert_eq!(
            run_progress(dir.path(), 2),
            "the world had published 3 ticks; last written logs: agent-3.log: waiting for tick 174 | world.log: published tick 173"
        );
    }

    pub(crate) fn reference() -> Reference {
        let s = team_model::embedded::load_scenario(None).unwrap();
        let summary = Summary {
            ticks: s.file.team.ticks,
            faults: vec![],
            final_edges: vec![],
            final_resources: vec![],
            final_team_oho: true,
            lost_robots: vec![],
            team_changes: vec![],
            robots: vec![],
            dropped_messages: 0,
            recorder_dropped: 0,
            invalid_messages: 0,
            qp_fallbacks: 0,
            deadline_misses: 0,
        };
        Reference {
            summary,
            windows: vec![Window { robot: 7, sensor: 4, start: 150, end: 220 }, Window { robot: 2, sensor: 1, start: 450, end: 470 }],
            faults: BTreeSet::new(),
        }
    }

    #[test]
    fn plans_are_reproducible_and_stay_inside_their_windows() {
        let r = reference();
        let plans = plan_runs(&r, 9, &KillKind::ALL, 30, 2, 7, 3, Duration::from_secs(3)).unwrap();
        assert_eq!(plans, plan_runs(&r, 9, &KillKind::ALL, 30, 2, 7, 3, Duration::from_secs(3)).unwrap());
        assert_ne!(plans, plan_runs(&r, 9, &KillKind::ALL, 30, 2, 8, 3, Duration::from_secs(3)).unwrap());
        assert_eq!(plans.len(), 30 + 5 * 2);
        assert_eq!(plans.iter().map(|p| p.id).collect::<Vec<_>>(), (1..=40).collect::<Vec<_>>());
        for p in &plans {
            match &p.trigger {
                Trigger::AtTick(t) => assert!((p.window.start..=p.window.end).contains(t), "{p:?}"),
                Trigger::AfterReport { robot, sensor, .. } => assert_eq!((*robot + 1, *sensor + 1), (p.window.robot as u32, p.window.sensor as u32)),
            }
            assert!(p.targets.iter().all(|r| (1..=9).contains(r)));
            match p.kind {
                KillKind::AgentPair => assert!(p.targets.len() == 2 && p.targets[0] < p.targets[1]),
                KillKind::BasePlanning | KillKind::BaseReports => assert!(p.targets.is_empty()),
                _ => assert_eq!(p.targets.len(), 1),
            }
        }
        let until_lost = plans.iter().find(|p| p.kind == KillKind::AgentUntilLost).unwrap();
        assert_eq!(until_lost.kills, 4, "one more kill than the restart budget");
        // Both windows are used by the random agent kills.
        let agent_windows: BTreeSet<u64> = plans.iter().filter(|p| p.kind == KillKind::Agent).map(|p| p.window.start).collect();
        assert_eq!(agent_windows.len(), 2);
    }

    #[test]
    fn a_campaign_needs_a_reconfiguration_and_two_robots() {
        let mut r = reference();
        assert!(plan_runs(&r, 1, &[KillKind::Agent], 3, 0, 1, 3, Duration::from_secs(3)).unwrap_err().to_string().contains("two robots"));
        r.windows.clear();
        assert!(plan_runs(&r, 9, &[KillKind::Agent], 3, 0, 1, 3, Duration::from_secs(3)).unwrap_err().to_string().contains("no reconfiguration"));
    }

    #[test]
    fn the_checks_catch_a_duplicate_fault_a_wrong_graph_and_a_slow_restart() {
        let s = team_model::embedded::load_scenario(None).unwrap();
        let mut r = reference();
        r.summary.final_edges = vec![[1, 2]];
        r.summary.final_resources = vec![vec![1], vec![2]];
        r.faults = BTreeSet::from([(0, 0)]);
        let dir = tempfile::tempdir().unwrap();
        let mut summary = r.summary.clone();
        summary.final_edges = vec![[1, 3]];
        summary.final_team_oho = false;
        std::fs::write(dir.path().join("summary.json"), serde_json::to_string(&summary).unwrap()).unwrap();
        let (mut journal, _) = base_station::journal::Journal::open(&data_path(dir.path(), "base.journal")).unwrap();
        let accepted = JournalEntry::FaultAccepted { robot: 0, sensor: 0, detected_tick: 5, received_tick: 6 };
        journal.append(&accepted).unwrap();
        journal.append(&accepted).unwrap();
        journal.append(&JournalEntry::FaultAccepted { robot: 4, sensor: 2, detected_tick: 9, received_tick: 9 }).unwrap();
        let plan = plan_runs(&r, 9, &[KillKind::Agent], 1, 0, 1, 3, Duration::from_secs(3)).unwrap().remove(0);
        let grace = Duration::from_secs(3);
        let outcome = RunOutcome { plan, kill_ticks: vec![160], restarts: 1, back_in_loop_ms: vec![3500.0, f64::INFINITY], wall_s: 1.0, failures: vec![], dir: dir.path().into() };
        let failures = check_outcome(&s, &r, &outcome, grace).join("\n");
        for expected in [
            "fault of robot 1 sensor 1 accepted 2 times",
            "fault of robot 5 sensor 3 accepted, but the reference run has no such fault",
            "fault of robot 1 sensor 1 never decided",
            "final graph [[1, 3]] differs",
            "not every alive robot is OHO",
            "took 3500 ms to publish a status of the current epoch, past the lost-robot grace period (3000 ms)",
            "published no status of the current epoch within 10 s",
        ] {
            assert!(failures.contains(expected), "missing {expected:?} in:\n{failures}");
        }
        // The same run with a clean journal and outcome passes.
        std::fs::write(dir.path().join("summary.json"), serde_json::to_string(&r.summary).unwrap()).unwrap();
        std::fs::remove_file(data_path(dir.path(), "base.journal")).unwrap();
        let (mut journal, _) = base_station::journal::Journal::open(&data_path(dir.path(), "base.journal")).unwrap();
        journal.append(&accepted).unwrap();
        let state = base_station::journal::TeamState { epoch: 2, decided_tick: 7, edges: vec![(0, 1)], resources: vec![1, 2], alive: 0b11 };
        journal.append(&JournalEntry::Decision { robot: 0, sensor: 0, detected_tick: 5, state, record: String::new() }).unwrap();
        // Slower than the 1 s target but back before the grace period: a figure, not a failure.
        let ok = RunOutcome { back_in_loop_ms: vec![120.0, 1500.0], ..outcome };
        assert_eq!(check_outcome(&s, &r, &ok, grace), Vec::<String>::new());
        assert_eq!(
            back_in_loop_line(&[ok]),
            "restarted agents back in the loop: 2 timed, median 1500 ms, p90 1500 ms, max 1500 ms; 1/2 within the target ≤ 1000 ms\n"
        );
    }

    #[test]
    fn a_load_keeps_a_core_busy_until_dropped() {
        let cpu_ms = || {
            // SAFETY: getrusage fills the struct it is given.
            let mut u: libc::rusage = unsafe { std::mem::zeroed() };
            unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
            (u.ru_utime.tv_sec * 1000 + u.ru_utime.tv_usec / 1000 + u.ru_stime.tv_sec * 1000 + u.ru_stime.tv_usec / 1000) as f64
        };
        let before = cpu_ms();
        let load = Load::start(1);
        std::thread::sleep(Duration::from_millis(300));
        drop(load);
        let spent = cpu_ms() - before;
        assert!(spent >= 50.0, "the spinning thread used {spent} ms of CPU in 300 ms");
        let idle = cpu_ms();
        std::thread::sleep(Duration::from_millis(100));
        assert!(cpu_ms() - idle < 50.0, "the thread stopped with the load");
        assert!(Load::start(0).threads.is_empty());
    }

    #[test]
    fn faults_are_counted_per_robot_and_sensor() {
        let accepted = |robot, sensor| JournalEntry::FaultAccepted { robot, sensor, detected_tick: 1, received_tick: 2 };
        let counts = accepted_faults(&[accepted(6, 3), JournalEntry::Assembled { epoch: 1, tick: 3 }, accepted(6, 3), accepted(1, 0)]);
        assert_eq!(counts, BTreeMap::from([((6, 3), 2), ((1, 0), 1)]));
    }
}
