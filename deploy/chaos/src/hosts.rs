//! `resmon chaos --hosts LAYOUT`: link and host faults over simulated hosts (issue "Chaos across
//! hosts"). Each run is `resmon run --hosts LAYOUT --faults SCRIPT` in lockstep, the script drawn
//! from the seed inside a reconfiguration window of the reference run (a single-host lockstep
//! run: across hosts lockstep gives the same decisions and time series). After each run it
//! checks:
//! - the run succeeded, and left no process mentioning its prefix, no shared-memory file, no
//!   namespace (with it its veth pairs) and no per-host directory;
//! - every fault of the reference accepted and decided exactly once (a robot that was lost may
//!   miss its own), and every published decision equal to the planner's for the same state (the
//!   journal replayed offline, as the single-host suite does);
//! - every robot back and OHO, and the team connected, at the end;
//! - `partition`, `flap`, `tunnel-crash`: nobody declared lost and the decisions of the reference
//!   (a cut shorter than the lost-robot grace period changes none); `partition-long`: robots of
//!   the cut host, and only of it, declared lost, then back; `base-partition`: every agent kept
//!   estimating on its last desired graph through the cut.
//!
//! The figures (from `RUN_DIR/data/faults.jsonl`, polled every 10 ms): link loss to "lost",
//! link return (host start, tunnel kill) to back in the loop, deadline misses, and the agent
//! statuses that never reached the recorder's host (gaps in their tick-numbered streams).

use crate::{faults_once, finish_run, read_summary, replay_decisions, ChaosError, Reference, Window};
use base_station::journal::read_journal;
use hosts::faults::{FaultAction, FaultEvent, FaultScript, FaultStep, FAULT_EVENTS_FILE};
use hosts::layout::HostLayout;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use runner::files::RunChild;
use runtime::records::{data_path, read_jsonl};
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use team_model::Scenario;

/// Deadline misses of all processes a run may have: the worst fault seen (a long partition)
/// cost 12.
const MAX_DEADLINE_MISSES: u64 = 60;

/// Ticks a `partition-long` run goes on past the scenario's end, so that its cut robots are back
/// before the world finishes: their link returns up to 4 s after they were declared lost, and
/// rejoining takes up to one more tick deadline (~6 s), while the team without them can run a tick
/// in 8 ms (in one CI run 217 ticks in 1.8 s, the world finishing 0.26 s after the link came
/// back): 10 s at 8 ms a tick.
const PARTITION_LONG_EXTRA_TICKS: i64 = 1250;

/// What a run does to the hosts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum)]
pub enum HostFaultKind {
    /// A robot host's link down for less than the lost-robot grace period.
    Partition,
    /// A robot host's link down past a tick deadline: its robots are lost, then rejoin.
    PartitionLong,
    /// The base station's host cut off for 1-6 s.
    BasePartition,
    /// SIGKILL one host's tunnel; its supervisor restarts it.
    TunnelCrash,
    /// SIGKILL every process of a robot host, start the host again 0.5-2 s later.
    HostLoss,
    /// A robot host's link toggled 3-5 times within the grace period.
    Flap,
}

impl HostFaultKind {
    pub const ALL: [HostFaultKind; 6] = [HostFaultKind::Partition, HostFaultKind::PartitionLong, HostFaultKind::BasePartition, HostFaultKind::TunnelCrash, HostFaultKind::HostLoss, HostFaultKind::Flap];

    pub fn name(self) -> &'static str {
        match self {
            HostFaultKind::Partition => "partition",
            HostFaultKind::PartitionLong => "partition-long",
            HostFaultKind::BasePartition => "base-partition",
            HostFaultKind::TunnelCrash => "tunnel-crash",
            HostFaultKind::HostLoss => "host-loss",
            HostFaultKind::Flap => "flap",
        }
    }

    /// Nobody may be declared lost, and the decisions must be the reference's.
    fn changes_nothing(self) -> bool {
        matches!(self, HostFaultKind::Partition | HostFaultKind::Flap | HostFaultKind::TunnelCrash)
    }
}

/// The hosts of a layout as the faults need them.
#[derive(Debug, Clone, PartialEq)]
pub struct LayoutRoles {
    pub hosts: Vec<String>,
    /// Hosts running agents, with their robots (1-based), and no world.
    pub robot_hosts: Vec<(String, Vec<usize>)>,
    /// The base station's host, if it does not also run the world.
    pub base_host: Option<String>,
}

impl LayoutRoles {
    pub fn of(layout: &HostLayout) -> Self {
        let runs = |h: &hosts::layout::HostSpec, p: &str| h.processes.iter().any(|q| q == p);
        Self {
            hosts: layout.host_names(),
            robot_hosts: layout.hosts.iter().filter(|h| !h.robots.is_empty() && !runs(h, "world")).map(|h| (h.name.clone(), h.robots.iter().map(|&r| r as usize).collect())).collect(),
            base_host: layout.hosts.iter().find(|h| runs(h, runtime::records::BASE_STATION_PROCESS) && !runs(h, "world")).map(|h| h.name.clone()),
        }
    }
}

/// One run: its kind, the fault script, the reconfiguration it lands in.
#[derive(Debug, Clone, PartialEq)]
pub struct HostPlan {
    pub id: usize,
    pub kind: HostFaultKind,
    pub script: FaultScript,
    pub window: Window,
}

impl HostPlan {
    fn describe(&self) -> String {
        let steps: Vec<String> = self.script.steps.iter().map(|s| format!("+{}ms {}", s.after_ms, s.action.name())).collect();
        format!("{} at tick {}: {}", self.script.host, self.script.at_tick, steps.join(" "))
    }
}

/// `runs` runs of each kind, drawn from `seed`: pure, so the same arguments give the same
/// campaign. `grace` is the lost-robot grace period, `deadline` the layout's tick deadline.
pub fn plan_host_runs(reference: &Reference, roles: &LayoutRoles, kinds: &[HostFaultKind], runs: usize, seed: u64, grace: Duration, deadline: Duration) -> Result<Vec<HostPlan>, ChaosError> {
    if reference.windows.is_empty() {
        return Err(ChaosError::Argument("the reference run has no reconfiguration: nothing to disturb".into()));
    }
    if roles.robot_hosts.is_empty() {
        return Err(ChaosError::Argument("the layout has no host with robots and without the world: no robot host to cut off".into()));
    }
    let (grace_ms, deadline_ms) = (grace.as_millis() as u64, deadline.as_millis() as u64);
    if grace_ms < 1500 {
        return Err(ChaosError::Argument(format!("a lost-robot grace period of {grace_ms} ms leaves no room for a partition shorter than it (at least 1500 ms)")));
    }
    let mut kinds = kinds.to_vec();
    kinds.sort();
    kinds.dedup();
    if kinds.contains(&HostFaultKind::BasePartition) && roles.base_host.is_none() {
        return Err(ChaosError::Argument("base-partition needs the base station on a host without the world (cutting the world off stalls everyone): see deploy/runner/launch/hosts-chaos.toml".into()));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut plans = Vec::new();
    for kind in kinds {
        for k in 0..runs {
            let window = reference.windows[k % reference.windows.len()].clone();
            let at_tick = rng.gen_range(window.start..=window.end);
            let robot_host = roles.robot_hosts[rng.gen_range(0..roles.robot_hosts.len())].0.clone();
            let step = |after_ms: u64, action: FaultAction| FaultStep { after_ms, action };
            let (host, steps) = match kind {
                HostFaultKind::Partition => (robot_host, vec![step(0, FaultAction::LinkDown), step(rng.gen_range(500..=grace_ms - 1000), FaultAction::LinkUp)]),
                HostFaultKind::PartitionLong => (robot_host, vec![step(0, FaultAction::LinkDown), step(rng.gen_range(deadline_ms + 1000..=deadline_ms + 4000), FaultAction::LinkUp)]),
                HostFaultKind::BasePartition => (roles.base_host.clone().unwrap_or_default(), vec![step(0, FaultAction::LinkDown), step(rng.gen_range(1000..=6000), FaultAction::LinkUp)]),
                HostFaultKind::TunnelCrash => (roles.hosts[rng.gen_range(0..roles.hosts.len())].clone(), vec![step(0, FaultAction::KillTunnel)]),
                HostFaultKind::HostLoss => (robot_host, vec![step(0, FaultAction::KillHost), step(rng.gen_range(500..=2000), FaultAction::StartHost)]),
                HostFaultKind::Flap => {
                    // Down 150-400 ms, up 150-400 ms, 3-5 times: all of it inside the grace period.
                    let mut steps = Vec::new();
                    for i in 0..rng.gen_range(3..=5) {
                        steps.push(step(if i == 0 { 0 } else { rng.gen_range(150..=400) }, FaultAction::LinkDown));
                        steps.push(step(rng.gen_range(150..=400), FaultAction::LinkUp));
                    }
                    (robot_host, steps)
                }
            };
            plans.push(HostPlan { id: plans.len() + 1, kind, script: FaultScript { host, at_tick, steps }, window });
        }
    }
    Ok(plans)
}

/// The outcome of one run.
#[derive(Debug, Clone)]
pub struct HostOutcome {
    pub plan: HostPlan,
    /// From the first link-down or kill-host to the first team change declaring a robot lost.
    pub loss_to_lost_ms: Option<f64>,
    /// From the last link-up, start-host or kill-tunnel to back in the loop: the team change
    /// that rejoins the last lost robot, or, with nobody lost, the world's next tick.
    pub return_to_loop_ms: Option<f64>,
    pub deadline_misses: u64,
    /// Agent statuses that never reached the recorder's host ([`statuses_missing`]).
    pub statuses_missing: u64,
    pub wall_s: f64,
    pub failures: Vec<String>,
    pub dir: PathBuf,
}

impl HostOutcome {
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

/// What the runs need.
pub(crate) struct HostSetup<'a> {
    pub resmon: &'a Path,
    pub scenario: &'a Scenario,
    pub scenario_path: &'a Path,
    pub layout: &'a Path,
    pub roles: &'a LayoutRoles,
    pub timeout: Duration,
}

/// Runs one plan and checks it.
pub(crate) fn execute_host_run(setup: &HostSetup, reference: &Reference, plan: HostPlan, dir: &Path) -> HostOutcome {
    let started = Instant::now();
    let mut o = HostOutcome { plan, loss_to_lost_ms: None, return_to_loop_ms: None, deadline_misses: 0, statuses_missing: 0, wall_s: 0.0, failures: Vec::new(), dir: dir.to_path_buf() };
    let prefix = format!("c{}", runner::run::unique_prefix());
    if let Err(e) = std::fs::create_dir_all(dir).and_then(|_| std::fs::write(dir.join("faults.json"), serde_json::to_string_pretty(&o.plan.script).unwrap_or_default())) {
        o.failures.push(format!("cannot write the fault script: {e}"));
        return o;
    }
    let script = dir.join("faults.json").display().to_string();
    let scenario = if o.plan.kind == HostFaultKind::PartitionLong {
        match extended_scenario(setup.scenario_path, PARTITION_LONG_EXTRA_TICKS, &dir.join("scenario.toml")) {
            Ok(path) => path,
            Err(e) => {
                o.failures.push(e);
                return o;
            }
        }
    } else {
        setup.scenario_path.to_path_buf()
    };
    let (scenario, layout) = (scenario.display().to_string(), setup.layout.display().to_string());
    let mut child = match RunChild::start(setup.resmon, &dir.join("run"), &prefix, &[&scenario, "--mode", "lockstep", "--hosts", &layout, "--faults", &script], &[]) {
        Ok(c) => c,
        Err(e) => {
            o.failures.push(format!("cannot start resmon run: {e}"));
            return o;
        }
    };
    let pid = child.pid();
    o.failures.extend(finish_run(&mut child, setup.timeout));
    drop(child);
    o.failures.extend(host_leftovers(&prefix, pid));
    // A run killed on its timeout could not remove its namespaces and files: the harness does.
    let _ = hosts::netns::sweep_stale();
    runner::files::remove_run_files(&prefix);
    if o.failures.is_empty() {
        let failures = check_host_outcome(setup, reference, &mut o);
        o.failures.extend(failures);
    }
    o.wall_s = started.elapsed().as_secs_f64();
    o
}

/// Writes to `to` the scenario at `from` with `extra` more ticks (and no more failures).
fn extended_scenario(from: &Path, extra: i64, to: &Path) -> Result<PathBuf, String> {
    let text = std::fs::read_to_string(from).map_err(|e| format!("cannot read {}: {e}", from.display()))?;
    let mut doc: toml::Table = text.parse().map_err(|e| format!("{}: {e}", from.display()))?;
    let ticks = doc.get_mut("team").and_then(|t| t.get_mut("ticks")).ok_or_else(|| format!("{}: no [team] ticks", from.display()))?;
    let n = ticks.as_integer().ok_or_else(|| format!("{}: [team] ticks is not an integer", from.display()))?;
    *ticks = toml::Value::Integer(n + extra);
    let out = toml::to_string(&doc).map_err(|e| format!("cannot write the scenario: {e}"))?;
    std::fs::write(to, out).map_err(|e| format!("cannot write {}: {e}", to.display()))?;
    Ok(to.to_path_buf())
}

/// Processes (any mentioning the prefix: the tunnels carry it only inside their arguments),
/// shared-memory files, namespaces and host directories of the run still there.
fn host_leftovers(prefix: &str, run_pid: u32) -> Vec<String> {
    let mut out = crate::leftovers(prefix, || supervisor::procs::pids_mentioning(prefix));
    let netns = hosts::netns::leftovers_of(run_pid);
    if !netns.is_empty() {
        out.push(format!("namespaces or host directories left after the run: {netns:?}"));
    }
    out
}

fn check_host_outcome(setup: &HostSetup, reference: &Reference, o: &mut HostOutcome) -> Vec<String> {
    let run = o.dir.join("run");
    let summary = match read_summary(&run) {
        Ok(x) => x,
        Err(e) => return vec![e],
    };
    let entries = match read_journal(&data_path(&run, "base.journal")) {
        Ok(e) => e,
        Err(e) => return vec![format!("journal: {e}")],
    };
    let events: Vec<FaultEvent> = match read_jsonl(&data_path(&run, FAULT_EVENTS_FILE)) {
        Ok(e) => e,
        Err(e) => return vec![format!("{FAULT_EVENTS_FILE}: {e}")],
    };
    o.deadline_misses = summary.deadline_misses;
    o.statuses_missing = statuses_missing(&run);
    (o.loss_to_lost_ms, o.return_to_loop_ms) = figures(&events);

    let mut failures = Vec::new();
    let ever_lost: BTreeSet<usize> = summary.team_changes.iter().flat_map(|c| c.lost.iter().copied()).collect();
    failures.extend(faults_once(reference, &entries, &ever_lost));
    failures.extend(replay_decisions(setup.scenario, &run, &entries));
    if !summary.final_team_oho {
        failures.push("not every alive robot is OHO (or the alive team is not connected) at the end".into());
    }
    if !summary.lost_robots.is_empty() {
        failures.push(format!("robots {:?} are still lost at the end", summary.lost_robots));
    }
    // A fault costs a few ticks their deadline; a process left behind the world misses one every
    // tick to the end.
    if summary.deadline_misses > MAX_DEADLINE_MISSES {
        failures.push(format!("{} lockstep deadlines missed (at most {MAX_DEADLINE_MISSES}): the loop did not recover", summary.deadline_misses));
    }
    let injected = events.iter().filter(|e| matches!(e, FaultEvent::Injected { .. })).count();
    if injected != o.plan.script.steps.len() {
        failures.push(format!("{injected} of the script's {} actions carried out", o.plan.script.steps.len()));
    }
    if o.plan.kind.changes_nothing() {
        if !ever_lost.is_empty() {
            failures.push(format!("robots {ever_lost:?} were declared lost, though no cut lasted the grace period"));
        }
        let decisions = |s: &reports::Summary| s.faults.iter().map(|f| (f.tick, f.robot, f.sensor, f.verdict, f.added.clone(), f.removed.clone())).collect::<Vec<_>>();
        if decisions(&summary) != decisions(&reference.summary) || summary.final_edges != reference.summary.final_edges || summary.final_resources != reference.summary.final_resources {
            failures.push(format!("the decisions differ from the reference's (final graph {:?}, the reference's {:?})", summary.final_edges, reference.summary.final_edges));
        }
    }
    if o.plan.kind == HostFaultKind::BasePartition {
        failures.extend(agents_held_their_graph(&run, setup.scenario.robot_count(), &events));
    }
    if o.plan.kind == HostFaultKind::PartitionLong {
        // Robots that answered the tick in progress before the cut may answer the next one in
        // time once the link is back; the others are lost. Nobody on another host is.
        let robots = setup.roles.robot_hosts.iter().find(|(h, _)| h == &o.plan.script.host).map(|(_, r)| r.clone()).unwrap_or_default();
        if !robots.iter().any(|r| ever_lost.contains(r)) {
            failures.push(format!("no robot of the cut host {} ({robots:?}) was declared lost", o.plan.script.host));
        }
        let elsewhere: Vec<usize> = ever_lost.iter().copied().filter(|r| !robots.contains(r)).collect();
        if !elsewhere.is_empty() {
            failures.push(format!("robots {elsewhere:?} on other hosts than the cut {} were declared lost", o.plan.script.host));
        }
    }
    failures
}

/// While the base station is cut off, every agent keeps estimating (a record for every tick the
/// world published in the cut) and keeps its last desired graph (one epoch through the cut; the
/// first tick of the cut may still adopt a graph that arrived just before it).
fn agents_held_their_graph(run: &Path, robots: usize, events: &[FaultEvent]) -> Vec<String> {
    let at = |wanted: FaultAction| events.iter().find_map(|e| if let FaultEvent::Injected { ms, action, .. } = e { (*action == wanted).then_some(*ms) } else { None });
    let (Some(down), Some(up)) = (at(FaultAction::LinkDown), at(FaultAction::LinkUp)) else { return vec!["the cut and the return are not both in the fault events".into()] };
    let ticks: Vec<u64> = events.iter().filter_map(|e| if let FaultEvent::Tick { ms, tick } = e { (*ms > down && *ms < up).then_some(*tick) } else { None }).skip(1).collect();
    let mut failures = Vec::new();
    for robot in 1..=robots {
        let records: Vec<runtime::records::AgentRecord> = match read_jsonl(&data_path(run, &format!("{}.jsonl", runtime::records::agent_process(robot)))) {
            Ok(r) => r,
            Err(e) => return vec![format!("agent records: {e}")],
        };
        let during: Vec<&runtime::records::AgentRecord> = records.iter().filter(|r| ticks.contains(&r.tick)).collect();
        let heard: BTreeSet<u64> = during.iter().map(|r| r.tick).collect();
        let unanswered: Vec<u64> = ticks.iter().copied().filter(|t| !heard.contains(t)).collect();
        if !unanswered.is_empty() {
            failures.push(format!("robot {robot} stopped estimating while the base station was cut off: no record of ticks {unanswered:?}"));
        }
        let epochs: BTreeSet<u64> = during.iter().map(|r| r.epoch).collect();
        if epochs.len() > 1 {
            failures.push(format!("robot {robot} changed its graph while the base station was cut off: epochs {epochs:?}"));
        }
    }
    failures
}

/// Gaps in the agents' status streams as the recorder saw them (its closing metadata): an agent
/// answers every tick it gets with a status, so a gap is a tick it never got (its host cut off)
/// or an answer lost on the way. (Measurements are not counted: a robot with no neighbour to
/// share with sends none.)
fn statuses_missing(run: &Path) -> u64 {
    let Ok(recording) = reports::replay::read_recording(&run.join(recorder::RECORDING_FILE)) else { return 0 };
    let gaps: std::collections::BTreeMap<String, u64> = recording.recorder_facts.get("agent_stream_gaps").and_then(|g| serde_json::from_str(g).ok()).unwrap_or_default();
    gaps.iter().filter(|(stream, _)| stream.starts_with("agent/status/")).map(|(_, n)| n).sum()
}

/// Loss to "lost", and return to back in the loop, from the run's fault events.
pub fn figures(events: &[FaultEvent]) -> (Option<f64>, Option<f64>) {
    let injected: Vec<(f64, FaultAction)> = events.iter().filter_map(|e| if let FaultEvent::Injected { ms, action, .. } = e { Some((*ms, *action)) } else { None }).collect();
    let cut = injected.iter().find(|(_, a)| matches!(a, FaultAction::LinkDown | FaultAction::KillHost)).map(|(ms, _)| *ms);
    let back = injected.iter().rev().find(|(_, a)| matches!(a, FaultAction::LinkUp | FaultAction::StartHost | FaultAction::KillTunnel)).map(|(ms, _)| *ms);
    let changes: Vec<(f64, &[usize], &[usize])> = events.iter().filter_map(|e| if let FaultEvent::TeamChanged { ms, lost, rejoined, .. } = e { Some((*ms, lost.as_slice(), rejoined.as_slice())) } else { None }).collect();
    let first_lost = cut.and_then(|c| changes.iter().find(|(ms, lost, _)| *ms >= c && !lost.is_empty()).map(|(ms, _, _)| ms - c));
    let back_in_loop = back.and_then(|b| {
        let mut lost: BTreeSet<usize> = BTreeSet::new();
        let mut last_rejoin = None;
        for (ms, l, r) in &changes {
            lost.extend(l.iter());
            for x in r.iter() {
                lost.remove(x);
            }
            if !r.is_empty() && *ms >= b && lost.is_empty() {
                last_rejoin = Some(ms - b);
            }
        }
        let anyone_lost = changes.iter().any(|(_, l, _)| !l.is_empty());
        if anyone_lost {
            last_rejoin
        } else {
            events.iter().find_map(|e| if let FaultEvent::Tick { ms, .. } = e { (*ms > b).then(|| ms - b) } else { None })
        }
    });
    (first_lost, back_in_loop)
}

/// `OUT/chaos_hosts.csv`: one row per run.
pub fn host_outcomes_csv(outcomes: &[HostOutcome]) -> String {
    let mut out = String::from("run,kind,host,at_tick,script,loss_to_lost_ms,return_to_loop_ms,deadline_misses,statuses_missing,wall_s,result,failures\n");
    let ms = |v: Option<f64>| v.map(|m| format!("{m:.0}")).unwrap_or_default();
    for o in outcomes {
        let steps: Vec<String> = o.plan.script.steps.iter().map(|s| format!("+{}ms {}", s.after_ms, s.action.name())).collect();
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{:.1},{},\"{}\"",
            o.plan.id,
            o.plan.kind.name(),
            o.plan.script.host,
            o.plan.script.at_tick,
            steps.join(" "),
            ms(o.loss_to_lost_ms),
            ms(o.return_to_loop_ms),
            o.deadline_misses,
            o.statuses_missing,
            o.wall_s,
            if o.passed() { "pass" } else { "fail" },
            o.failures.join("; ").replace('"', "'")
        );
    }
    out
}

/// The table `resmon chaos --hosts` prints: a line per kind, then the failures.
pub fn host_outcomes_table(outcomes: &[HostOutcome], out: &Path) -> String {
    let mut t = format!("{:<15} {:>6}  {:>17}  {:>22}  {:>15}  {:>12}\n", "kind", "passed", "to lost (ms)", "back in loop (ms)", "deadline misses", "statuses missing");
    let range = |v: Vec<f64>| match (v.iter().cloned().reduce(f64::min), v.iter().cloned().reduce(f64::max)) {
        (Some(a), Some(b)) if (b - a).abs() < 0.5 => format!("{a:.0}"),
        (Some(a), Some(b)) => format!("{a:.0}–{b:.0}"),
        _ => "-".into(),
    };
    let mut kinds: Vec<HostFaultKind> = outcomes.iter().map(|o| o.plan.kind).collect();
    kinds.dedup();
    for kind in kinds {
        let of: Vec<&HostOutcome> = outcomes.iter().filter(|o| o.plan.kind == kind).collect();
        let passed = of.iter().filter(|o| o.passed()).count();
        let misses: Vec<f64> = of.iter().map(|o| o.deadline_misses as f64).collect();
        let lost: Vec<f64> = of.iter().map(|o| o.statuses_missing as f64).collect();
        let _ = writeln!(
            t,
            "{:<15} {:>6}  {:>17}  {:>22}  {:>15}  {:>12}",
            kind.name(),
            format!("{passed}/{}", of.len()),
            range(of.iter().filter_map(|o| o.loss_to_lost_ms).collect()),
            range(of.iter().filter_map(|o| o.return_to_loop_ms).collect()),
            range(misses),
            range(lost)
        );
    }
    for o in outcomes.iter().filter(|o| !o.passed()) {
        let _ = writeln!(t, "run {} ({} {}): FAIL: {}", o.plan.id, o.plan.kind.name(), o.plan.describe(), o.failures.join("; "));
    }
    let passed = outcomes.iter().filter(|o| o.passed()).count();
    let _ = writeln!(t, "{passed}/{} runs passed; table in {}", outcomes.len(), out.join("chaos_hosts.csv").display());
    t
}

/// Runs the campaign of `resmon chaos --hosts`.
pub(crate) fn run_hosts(args: &crate::ChaosArgs, layout_path: &Path, out: &Path, setup: &crate::Setup, reference: &Reference) -> Result<(Vec<HostOutcome>, String), ChaosError> {
    let layout = HostLayout::load(layout_path).map_err(|e| ChaosError::Argument(e.to_string()))?;
    let layout_path = layout_path.canonicalize().map_err(crate::io(format!("cannot resolve {}", layout_path.display())))?;
    let roles = LayoutRoles::of(&layout);
    let kinds = args.host_kinds.clone().unwrap_or_else(|| HostFaultKind::ALL.to_vec());
    let deadline = Duration::from_millis(layout.tunnel.deadline_ms);
    let grace = layout.launch.supervisor.robot_lost_grace().ok().flatten().unwrap_or(setup.lost_grace);
    let plans = plan_host_runs(reference, &roles, &kinds, args.runs.unwrap_or(5), args.seed, grace, deadline)?;
    let host_setup = HostSetup { resmon: &setup.resmon, scenario: &setup.scenario, scenario_path: &setup.scenario_path, layout: &layout_path, roles: &roles, timeout: setup.timeout };
    let progress = |line: String| {
        if !args.quiet {
            eprintln!("{line}");
        }
    };
    let outcomes = crate::run_parallel(plans, args.jobs, |plan| {
        let dir = out.join(format!("hosts-run-{:03}", plan.id));
        execute_host_run(&host_setup, reference, plan, &dir)
    }, |done, total, o: &HostOutcome| {
        progress(format!("chaos: {done}/{total} run {} {} ({}): {}", o.plan.id, o.plan.kind.name(), o.plan.describe(), if o.passed() { "ok".to_string() } else { format!("FAILED: {}", o.failures.join("; ")) }));
        if o.passed() && !args.keep {
            let _ = std::fs::remove_dir_all(&o.dir);
        }
    });
    let mut outcomes = outcomes;
    outcomes.sort_by_key(|o| o.plan.id);
    std::fs::write(out.join("chaos_hosts.csv"), host_outcomes_csv(&outcomes)).map_err(crate::io("cannot write chaos_hosts.csv"))?;
    let table = host_outcomes_table(&outcomes, out);
    Ok((outcomes, table))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roles() -> LayoutRoles {
        let layout = HostLayout::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../runner/launch/hosts-chaos.toml")).unwrap();
        LayoutRoles::of(&layout)
    }

    #[test]
    fn a_long_partition_runs_on_an_extended_scenario_with_the_same_failures() {
        let dir = tempfile::tempdir().unwrap();
        let from = dir.path().join("paper.toml");
        std::fs::write(&from, team_model::embedded::PAPER.toml).unwrap();
        let to = extended_scenario(&from, PARTITION_LONG_EXTRA_TICKS, &dir.path().join("long.toml")).unwrap();
        let (a, b) = (Scenario::load(&from).unwrap(), Scenario::load(&to).unwrap());
        assert_eq!(b.file.team.ticks, a.file.team.ticks + PARTITION_LONG_EXTRA_TICKS as u64);
        assert_eq!(b.file.failures, a.file.failures);
        std::fs::write(&from, "[team]\nrobots = 3\n").unwrap();
        assert!(extended_scenario(&from, 1, &to).unwrap_err().contains("no [team] ticks"));
    }

    #[test]
    fn the_chaos_layout_has_two_robot_hosts_and_a_base_station_without_the_world() {
        let r = roles();
        assert_eq!(r.hosts, ["sim", "base", "team-a", "team-b"]);
        assert_eq!(r.robot_hosts, vec![("team-a".to_string(), vec![1, 2, 3, 4, 5]), ("team-b".to_string(), vec![6, 7, 8, 9])]);
        assert_eq!(r.base_host.as_deref(), Some("base"));
        let paper = LayoutRoles::of(&HostLayout::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("../runner/launch/hosts-paper.toml")).unwrap());
        assert_eq!(paper.base_host, None, "the paper layout's base station shares its host with the world");
    }

    #[test]
    fn host_plans_are_reproducible_valid_scripts_of_the_right_durations() {
        let reference = crate::tests::reference();
        let r = roles();
        let (grace, deadline) = (Duration::from_secs(3), Duration::from_secs(5));
        let plans = plan_host_runs(&reference, &r, &HostFaultKind::ALL, 4, 7, grace, deadline).unwrap();
        assert_eq!(plans, plan_host_runs(&reference, &r, &HostFaultKind::ALL, 4, 7, grace, deadline).unwrap());
        assert_ne!(plans, plan_host_runs(&reference, &r, &HostFaultKind::ALL, 4, 8, grace, deadline).unwrap());
        assert_eq!(plans.len(), 6 * 4);
        for p in &plans {
            p.script.check(&r.hosts, Some("sim")).unwrap_or_else(|e| panic!("{p:?}: {e}"));
            assert!((p.window.start..=p.window.end).contains(&p.script.at_tick), "{p:?}");
            let total: u64 = p.script.steps.iter().skip(1).map(|s| s.after_ms).sum();
            let robot_host = r.robot_hosts.iter().any(|(h, _)| h == &p.script.host);
            match p.kind {
                HostFaultKind::Partition => assert!(robot_host && (500..=2000).contains(&total), "{p:?}"),
                HostFaultKind::PartitionLong => assert!(robot_host && (6000..=9000).contains(&total), "{p:?}"),
                HostFaultKind::BasePartition => assert!(p.script.host == "base" && (1000..=6000).contains(&total), "{p:?}"),
                HostFaultKind::TunnelCrash => assert_eq!(p.script.steps.len(), 1),
                HostFaultKind::HostLoss => assert!(robot_host && p.script.steps[0].action == FaultAction::KillHost, "{p:?}"),
                HostFaultKind::Flap => assert!(robot_host && (6..=10).contains(&p.script.steps.len()) && total < 3000, "{p:?}"),
            }
        }
        let paper = LayoutRoles { base_host: None, ..r.clone() };
        let e = plan_host_runs(&reference, &paper, &[HostFaultKind::BasePartition], 1, 1, grace, deadline).unwrap_err().to_string();
        assert!(e.contains("base-partition needs the base station on a host without the world"), "{e}");
        assert!(plan_host_runs(&reference, &r, &[HostFaultKind::Partition], 1, 1, Duration::from_secs(1), deadline).is_err(), "no room for a short partition");
    }

    #[test]
    fn figures_time_the_loss_and_the_return_from_the_events() {
        use FaultAction::*;
        let inj = |ms: f64, action| FaultEvent::Injected { ms, action, host: "team-b".into() };
        let tick = |ms: f64, tick| FaultEvent::Tick { ms, tick };
        let change = |ms: f64, lost: Vec<usize>, rejoined: Vec<usize>| FaultEvent::TeamChanged { ms, tick: 0, lost, rejoined };
        // Long: lost 5 s after the cut, back 400 ms after the link returned.
        let long = [tick(900.0, 170), inj(1000.0, LinkDown), change(6000.0, vec![6, 7, 8, 9], vec![]), tick(6100.0, 171), inj(9000.0, LinkUp), change(9400.0, vec![], vec![6, 7, 8, 9]), tick(9450.0, 190)];
        assert_eq!(figures(&long), (Some(5000.0), Some(400.0)));
        // Short: nobody lost; back at the first tick after the return.
        let short = [inj(1000.0, LinkDown), tick(1500.0, 171), inj(2000.0, LinkUp), tick(2030.0, 172)];
        assert_eq!(figures(&short), (None, Some(30.0)));
        // Still one robot lost at the end: not back in the loop.
        let partial = [inj(0.0, LinkDown), change(10.0, vec![6, 7], vec![]), inj(20.0, LinkUp), change(30.0, vec![], vec![6])];
        assert_eq!(figures(&partial), (Some(10.0), None));
    }

    #[test]
    fn a_cut_base_station_leaves_the_agents_estimating_on_their_last_graph() {
        let dir = tempfile::tempdir().unwrap();
        let write = |robot: usize, ticks: &[(u64, u64)]| {
            let path = data_path(dir.path(), &format!("agent-{robot}.jsonl"));
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            let lines: Vec<String> = ticks.iter().map(|&(tick, epoch)| serde_json::json!({"tick": tick, "robot": robot, "epoch": epoch, "healthy_sensors": [1], "oho": true, "lambda_min": 0.1, "estimate": [0.0], "neighbours_heard": [], "qp_mode": "nominal"}).to_string()).collect();
            std::fs::write(path, lines.join("\n") + "\n").unwrap();
        };
        let tick = |ms: f64, tick| FaultEvent::Tick { ms, tick };
        let events = [
            tick(10.0, 100),
            FaultEvent::Injected { ms: 20.0, action: FaultAction::LinkDown, host: "base".into() },
            tick(30.0, 101),
            tick(5030.0, 102),
            tick(10030.0, 103),
            FaultEvent::Injected { ms: 12000.0, action: FaultAction::LinkUp, host: "base".into() },
            tick(12100.0, 104),
        ];
        // Robot 1 adopts epoch 3 at the first tick of the cut (it came just before), then keeps it.
        write(1, &[(100, 2), (101, 3), (102, 3), (103, 3), (104, 4)]);
        write(2, &[(100, 3), (101, 3), (102, 3), (103, 3), (104, 4)]);
        assert_eq!(agents_held_their_graph(dir.path(), 2, &events), Vec::<String>::new());
        write(2, &[(100, 3), (101, 3), (102, 3), (103, 4)]);
        assert_eq!(agents_held_their_graph(dir.path(), 2, &events), vec!["robot 2 changed its graph while the base station was cut off: epochs {3, 4}".to_string()]);
        write(2, &[(100, 3), (101, 3), (103, 3)]);
        assert_eq!(agents_held_their_graph(dir.path(), 2, &events), vec!["robot 2 stopped estimating while the base station was cut off: no record of ticks [102]".to_string()]);
    }

    #[test]
    fn the_csv_has_the_columns_the_issue_names_and_a_failure_shows_in_the_table() {
        let reference = crate::tests::reference();
        let plan = plan_host_runs(&reference, &roles(), &[HostFaultKind::Flap], 1, 3, Duration::from_secs(3), Duration::from_secs(5)).unwrap().remove(0);
        let ok = HostOutcome { plan: plan.clone(), loss_to_lost_ms: None, return_to_loop_ms: Some(12.0), deadline_misses: 0, statuses_missing: 0, wall_s: 20.0, failures: vec![], dir: PathBuf::new() };
        let bad = HostOutcome { failures: vec!["robots [6] are still lost at the end".into()], ..ok.clone() };
        let csv = host_outcomes_csv(&[ok.clone(), bad.clone()]);
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        for column in ["run", "kind", "result", "loss_to_lost_ms", "return_to_loop_ms", "deadline_misses", "statuses_missing"] {
            assert!(header.contains(&column), "{column} in {header:?}");
        }
        assert!(csv.lines().nth(1).unwrap().contains(",flap,") && csv.lines().nth(1).unwrap().contains(",pass,"));
        assert!(csv.lines().nth(2).unwrap().contains(",fail,"));
        let table = host_outcomes_table(&[ok, bad], Path::new("out"));
        assert!(table.contains("flap") && table.contains("1/2") && table.contains("FAIL: robots [6] are still lost at the end"), "{table}");
    }
}
