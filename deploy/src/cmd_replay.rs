//! `resmon replay RUN.mcap [--out DIR]`: the outputs of a run (`summary.json`, `timeseries.csv`,
//! the figures) regenerated from its recording alone, so a run recorded on a robot can be
//! analysed elsewhere. The scenario comes from the recording's `scenario.toml` attachment and
//! the process counters from its `resmon.process_stats` metadata.
//!
//! What a recording holds and what it cannot:
//! - world records: `/world/truth` (state) joined with `/world/tick` (poses) by tick;
//! - agent records: `/agent/status`; `qp_mode` is "nominal" without a QP fallback, else
//!   "stopped" when the robot's command of that tick is zero and "fcbf_slack" otherwise;
//! - base-station records: from the `/base/desired_graph` stream, each decided graph compared
//!   with the one before — robots lost or back, sensors gone from Γ (one fault each, its tick
//!   from `/base/fault_report`), edges added and removed, the phase (an assembly is the end of
//!   `assembling`); `lost_oho` and `objective` are recomputed from the scenario's team model
//!   exactly as the planner defines them. Not recoverable: `decision_ms` (wall-clock planning
//!   time, on no topic) is NaN, i.e. `null` in `summary.json`. When one tick decides several
//!   faults (or a team change and faults) the recording holds only the tick's final graph: the
//!   team change keeps the edges of its own robots; the other edge changes go to the tick's first
//!   fault that leaves a robot without OHO (else its last fault), whose verdict is "reconfigured"
//!   (or the tick's verdict if it is the last); faults before it are "benign", faults after it
//!   are judged on the final graph, and the last one has the tick's verdict. This is exact when
//!   only that one fault changes the graph. A catastrophic verdict lists no removed edges.

use crate::outputs::{write_outputs_from, RunRecords, Summary};
use ipc_types::records::{AgentRecord, BaseRecord, ProcessStats, WorldRecord};
use recorder::json::*;
use recorder::schema::channel_of_topic;
use recorder::{RECORDER_METADATA, RUN_METADATA, SCENARIO_ATTACHMENT, STATS_METADATA};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use team_model::graph::bits;
use team_model::sensors::SensorSet;
use team_model::{Graph, Scenario};

/// The MCAP crate the recordings are read with and the recorder crate that writes them (topics,
/// JSON types, schemas), for tools and tests that inspect recordings directly.
pub use {mcap, recorder};

#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The recording (a run directory's run.mcap).
    pub recording: PathBuf,
    /// Output directory (default: `replay/` beside the recording).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path} is not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap { path: PathBuf },
    #[error("{path}: {message}")]
    Damaged { path: PathBuf, message: String },
    #[error("{path} holds no scenario (no `{SCENARIO_ATTACHMENT}` attachment): it is not a resmon recording")]
    NoScenario { path: PathBuf },
    #[error("{path}: the recorded scenario is invalid: {message}")]
    Scenario { path: PathBuf, message: String },
    #[error("{path}: message {index} on {topic} does not match its schema: {message}")]
    BadMessage { path: PathBuf, topic: String, index: u64, message: String },
    #[error("{path}: the recorded stats of process `{process}` are invalid: {message}")]
    BadStats { path: PathBuf, process: String, message: String },
    #[error("cannot create {path}: {source}")]
    Create { path: PathBuf, source: std::io::Error },
    #[error("outputs: {0}")]
    Outputs(String),
}

/// Everything a recording holds, decoded.
#[derive(Debug, Clone)]
pub struct Recording {
    pub scenario_toml: String,
    pub scenario: Scenario,
    pub world_ticks: Vec<WorldTickJson>,
    pub truths: Vec<WorldTruthJson>,
    pub commands: Vec<VelocityCommandJson>,
    pub measurements: Vec<SharedMeasurementJson>,
    pub statuses: Vec<AgentStatusJson>,
    pub reports: Vec<FaultReportJson>,
    pub acks: Vec<FaultAckJson>,
    pub graphs: Vec<DesiredGraphJson>,
    /// The processes' counters, as the recorder found them at the end of the run.
    pub stats: Vec<ProcessStats>,
    /// The `resmon.run` metadata (robots, ticks, time step, mode, prefix, versions).
    pub run_facts: BTreeMap<String, String>,
    /// The `resmon.recorder` metadata (per-topic counts, gaps, how the recording ended).
    pub recorder_facts: BTreeMap<String, String>,
    /// Why the file ends early (the recorder was killed before finishing it), if it does.
    pub incomplete: Option<String>,
}

impl Recording {
    /// Messages decoded over all topics.
    pub fn message_count(&self) -> usize {
        self.world_ticks.len() + self.truths.len() + self.commands.len() + self.measurements.len() + self.statuses.len() + self.reports.len() + self.acks.len() + self.graphs.len()
    }
}

fn decode<T: serde::de::DeserializeOwned>(path: &Path, topic: &str, index: u64, data: &[u8], out: &mut Vec<T>) -> Result<(), ReplayError> {
    let value = serde_json::from_slice(data).map_err(|e| ReplayError::BadMessage { path: path.into(), topic: topic.into(), index, message: e.to_string() })?;
    out.push(value);
    Ok(())
}

/// Reads and decodes a recording. A file cut short (no summary section) is read up to its last
/// complete record and marked [`Recording::incomplete`]; anything that is not an MCAP file, holds
/// no scenario or holds a message that does not fit its topic's type is an error naming it.
pub fn read_recording(path: &Path) -> Result<Recording, ReplayError> {
    use mcap::records::Record;
    let bytes = std::fs::read(path).map_err(|source| ReplayError::Read { path: path.into(), source })?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(ReplayError::NotMcap { path: path.into() });
    }
    let reader = mcap::read::ChunkFlattener::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
        .map_err(|e| ReplayError::Damaged { path: path.into(), message: e.to_string() })?;
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    let mut scenario_toml = None;
    let mut stats_entries = BTreeMap::new();
    let (mut run_facts, mut recorder_facts) = (BTreeMap::new(), BTreeMap::new());
    let (mut world_ticks, mut truths, mut commands, mut measurements, mut statuses, mut reports, mut acks, mut graphs) = (vec![], vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut incomplete = None;
    let mut saw_footer = false;
    let mut index = 0u64;
    for record in reader {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                incomplete = Some(format!("the recording ends early ({e}): the recorder did not finish it"));
                break;
            }
        };
        match record {
            Record::Channel(c) => {
                topics.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                index += 1;
                let Some(topic) = topics.get(&header.channel_id) else {
                    return Err(ReplayError::Damaged { path: path.into(), message: format!("message {index} is on channel {}, which was never declared", header.channel_id) });
                };
                // Topics this version does not know are skipped (a newer recorder may add some).
                let Some(channel) = channel_of_topic(topic) else { continue };
                use ipc_types::Channel as C;
                match channel {
                    C::WorldTick => decode(path, topic, index, &data, &mut world_ticks)?,
                    C::WorldTruth => decode(path, topic, index, &data, &mut truths)?,
                    C::AgentCommand => decode(path, topic, index, &data, &mut commands)?,
                    C::AgentMeasurement => decode(path, topic, index, &data, &mut measurements)?,
                    C::AgentStatus => decode(path, topic, index, &data, &mut statuses)?,
                    C::FaultReport => decode(path, topic, index, &data, &mut reports)?,
                    C::FaultAck => decode(path, topic, index, &data, &mut acks)?,
                    C::DesiredGraph => decode(path, topic, index, &data, &mut graphs)?,
                    // Never recorded (`channel_of_topic` covers the recorded channels only).
                    C::RecorderProgress => continue,
                }
            }
            Record::Attachment { header, data, .. } if header.name == SCENARIO_ATTACHMENT => {
                let text = String::from_utf8(data.into_owned()).map_err(|_| ReplayError::Scenario { path: path.into(), message: format!("the `{SCENARIO_ATTACHMENT}` attachment is not UTF-8 text") })?;
                scenario_toml = Some(text);
            }
            Record::Metadata(m) if m.name == STATS_METADATA => stats_entries = m.metadata,
            Record::Metadata(m) if m.name == RUN_METADATA => run_facts = m.metadata,
            Record::Metadata(m) if m.name == RECORDER_METADATA => recorder_facts = m.metadata,
            Record::Footer(_) => saw_footer = true,
            _ => {}
        }
    }
    if incomplete.is_none() && !saw_footer {
        incomplete = Some("the recording has no footer: the recorder did not finish it".into());
    }
    let Some(scenario_toml) = scenario_toml else {
        return Err(ReplayError::NoScenario { path: path.into() });
    };
    let scenario = Scenario::from_toml_str(&scenario_toml, &format!("{} ({SCENARIO_ATTACHMENT})", path.display())).map_err(|e| ReplayError::Scenario { path: path.into(), message: e.to_string() })?;
    let mut stats = Vec::new();
    for (process, text) in stats_entries {
        let st: ProcessStats = serde_json::from_str(&text).map_err(|e| ReplayError::BadStats { path: path.into(), process: process.clone(), message: e.to_string() })?;
        stats.push(st);
    }
    Ok(Recording { scenario_toml, scenario, world_ticks, truths, commands, measurements, statuses, reports, acks, graphs, stats, run_facts, recorder_facts, incomplete })
}

/// The run's records rebuilt from a recording (see the module documentation for what each
/// field comes from).
pub fn records_from(rec: &Recording) -> RunRecords {
    let s = &rec.scenario;
    let n = s.robot_count();
    let poses: BTreeMap<u64, Vec<[f64; 3]>> = rec.world_ticks.iter().filter(|w| !w.is_final).map(|w| (w.tick, w.poses.iter().map(|p| [p.x, p.y, p.heading]).collect())).collect();
    // One record per tick (a repeat, e.g. after a restart, replaces the earlier one).
    let world: BTreeMap<u64, WorldRecord> = rec.truths.iter().filter_map(|t| Some((t.tick, WorldRecord { tick: t.tick, time_s: t.time_s, state: t.state.clone(), poses: poses.get(&t.tick)?.clone() }))).collect();
    let stopped: BTreeMap<(usize, u64), bool> = rec.commands.iter().map(|c| ((c.robot, c.tick), c.v == 0.0 && c.omega == 0.0)).collect();
    let mut agents: Vec<BTreeMap<u64, AgentRecord>> = vec![BTreeMap::new(); n];
    for st in &rec.statuses {
        let (Some(tick), Some(records)) = (st.tick, st.robot.checked_sub(1).and_then(|i| agents.get_mut(i))) else { continue };
        let qp_mode = match (st.qp_fallback, stopped.get(&(st.robot, tick))) {
            (false, _) => "nominal",
            (true, Some(true)) => "stopped",
            (true, _) => "fcbf_slack",
        };
        records.insert(
            tick,
            AgentRecord {
                tick,
                robot: st.robot,
                epoch: st.epoch,
                healthy_sensors: st.healthy_sensors.clone(),
                oho: st.oho,
                lambda_min: st.lambda_min,
                estimate: st.estimate.clone(),
                neighbours_heard: st.neighbours_heard.clone(),
                qp_mode: qp_mode.into(),
            },
        );
    }
    RunRecords {
        world: world.into_values().collect(),
        agents: agents.into_iter().map(|m| m.into_values().collect()).collect(),
        base: base_records(s, &rec.graphs, &rec.reports),
        stats: rec.stats.clone(),
    }
}

/// The desired team one `DesiredGraph` describes (0-based).
struct Team {
    graph: Graph,
    resources: Vec<SensorSet>,
    alive: u128,
    epoch: u64,
    phase: String,
    verdict: String,
}

fn team_of(g: &DesiredGraphJson, n: usize) -> Team {
    let mut graph = Graph::empty(n).unwrap_or_else(|_| Graph::empty(0).expect("an empty graph"));
    for [i, j] in &g.edges {
        if (1..=n).contains(i) && (1..=n).contains(j) && i != j {
            graph.add_edge(i - 1, j - 1);
        }
    }
    let mut resources = vec![0; n];
    for (r, sensors) in resources.iter_mut().zip(&g.resources) {
        *r = sensors.iter().filter(|k| (1..=32).contains(*k)).fold(0, |m, k| m | 1 << (k - 1));
    }
    let alive = g.alive.iter().filter(|i| (1..=n).contains(*i)).fold(0u128, |m, i| m | 1u128 << (i - 1));
    Team { graph, resources, alive, epoch: g.epoch, phase: g.phase.clone(), verdict: g.last_verdict.clone() }
}

fn ids(mask: u128) -> Vec<usize> {
    bits(mask).map(|i| i + 1).collect()
}

fn one_based(edges: &[(usize, usize)]) -> Vec<[usize; 2]> {
    edges.iter().map(|&(i, j)| [i + 1, j + 1]).collect()
}

/// `graph` without the edges of robots outside `alive` (the planner's starting graph).
fn without_dead(graph: &Graph, alive: u128) -> Graph {
    let mut g = graph.clone();
    for (i, j) in graph.edges() {
        if alive >> i & 1 == 0 || alive >> j & 1 == 0 {
            g.remove_edge(i, j);
        }
    }
    g
}

/// The base station's records derived from its desired-graph stream and the fault reports.
pub fn base_records(s: &Scenario, graphs: &[DesiredGraphJson], reports: &[FaultReportJson]) -> Vec<BaseRecord> {
    let n = s.robot_count();
    let model = &s.team;
    let mut detected: BTreeMap<(usize, usize), u64> = BTreeMap::new();
    for r in reports {
        if let (Some(robot), Some(sensor)) = (r.robot.checked_sub(1), r.sensor.checked_sub(1)) {
            detected.entry((robot, sensor)).or_insert(r.detected_tick);
        }
    }
    let everyone = team_model::graph::all_robots(n);
    let mut prev = Team { graph: s.initial_graph.clone(), resources: s.initial_resources.clone(), alive: everyone, epoch: 1, phase: PHASES[0].into(), verdict: VERDICTS[0].into() };
    let mut assembling: Option<u64> = None;
    let mut last_tick: Option<u64> = None;
    let mut out = Vec::new();
    for g in graphs {
        let next = team_of(g, n);
        // The graph in force before tick 0 (and a restarted station's first graph) is a starting
        // point; a change it shows belongs to the last decided tick.
        let Some(t) = g.decided_tick.or(last_tick) else {
            prev = next;
            continue;
        };
        last_tick = Some(t);
        let (lost, rejoined) = (prev.alive & !next.alive, next.alive & !prev.alive);
        let mut faults: Vec<(u64, usize, usize)> = Vec::new();
        for (robot, (before, after)) in prev.resources.iter().zip(&next.resources).enumerate() {
            for sensor in team_model::sensors::set_members(before & !after) {
                faults.push((detected.get(&(robot, sensor)).copied().unwrap_or(t), robot, sensor));
            }
        }
        faults.sort();
        let (mut added, mut removed) = prev.graph.difference(&next.graph);
        let mut epoch = prev.epoch;
        if lost | rejoined != 0 {
            let changed = lost | rejoined;
            let own = |e: &(usize, usize)| faults.is_empty() || changed >> e.0 & 1 == 1 || changed >> e.1 & 1 == 1;
            let (team_added, rest_added): (Vec<_>, Vec<_>) = added.into_iter().partition(own);
            let (team_removed, rest_removed): (Vec<_>, Vec<_>) = removed.into_iter().partition(own);
            (added, removed) = (rest_added, rest_removed);
            epoch += 1;
            if !team_added.is_empty() {
                assembling = Some(epoch);
            }
            out.push(BaseRecord::TeamChanged { tick: t, lost: ids(lost), rejoined: ids(rejoined), added: one_based(&team_added), removed: one_based(&team_removed), epoch, alive: ids(next.alive) });
        }
        // The graph each fault is decided on: the previous one until a fault of the tick changes
        // it (the first that leaves a robot without OHO, else the last), the tick's final one after.
        let final_graph = without_dead(&next.graph, next.alive);
        let mut graph_now = without_dead(&prev.graph, next.alive);
        let mut changed = false;
        let mut resources = prev.resources.clone();
        for (k, &(tick, robot, sensor)) in faults.iter().enumerate() {
            resources[robot] &= !(1 << sensor);
            let last = k + 1 == faults.len();
            let lost_oho: Vec<usize> = bits(next.alive).filter(|&i| i < n && !model.robot_oho(&graph_now, &resources, i)).map(|i| i + 1).collect();
            let changer = !changed && (last || !lost_oho.is_empty());
            let verdict = match (last, lost_oho.is_empty(), changer) {
                (true, _, _) => next.verdict.clone(),
                (false, true, _) => VERDICTS[1].to_string(),
                (false, false, true) if !added.is_empty() => VERDICTS[2].to_string(),
                (false, false, _) => VERDICTS[3].to_string(),
            };
            let (fault_added, fault_removed) = if changer && verdict != VERDICTS[3] { (one_based(&added), one_based(&removed)) } else { (vec![], vec![]) };
            if changer {
                changed = true;
                graph_now = final_graph.clone();
            }
            epoch += 1;
            if verdict == VERDICTS[2] {
                assembling = Some(epoch);
            }
            out.push(BaseRecord::Fault {
                tick,
                robot: robot + 1,
                sensor: sensor + 1,
                verdict,
                lost_oho,
                added: fault_added,
                removed: fault_removed,
                // Wall-clock planning time is on no topic.
                decision_ms: f64::NAN,
                epoch,
                decided_tick: t,
                objective: base_station::planner::alive_objective(model, &graph_now, &resources, next.alive),
            });
        }
        if next.phase == PHASES[2] && assembling.is_none() {
            // Recorded from within an assembly (the recorder came late).
            assembling = Some(next.epoch);
        }
        if next.phase == PHASES[0]
            && let Some(epoch) = assembling.take()
        {
            out.push(BaseRecord::Assembled { epoch, tick: t });
        }
        prev = next;
    }
    out
}

/// Default output directory: `replay/` beside the recording.
pub fn default_out_dir(recording: &Path) -> PathBuf {
    recording.parent().unwrap_or(Path::new(".")).join("replay")
}

/// Replays `recording` into `out`: writes `scenario.toml` and the run's outputs; returns the
/// recording and the summary.
pub fn replay(recording: &Path, out: &Path) -> Result<(Recording, Summary), ReplayError> {
    let rec = read_recording(recording)?;
    std::fs::create_dir_all(out).map_err(|source| ReplayError::Create { path: out.into(), source })?;
    let scenario_path = out.join("scenario.toml");
    std::fs::write(&scenario_path, &rec.scenario_toml).map_err(|source| ReplayError::Create { path: scenario_path, source })?;
    let records = records_from(&rec);
    let summary = write_outputs_from(out, &rec.scenario, &records).map_err(ReplayError::Outputs)?;
    Ok((rec, summary))
}

/// `resmon replay`: returns the line it ends with.
pub fn run(args: &ReplayArgs) -> Result<String, ReplayError> {
    let out = args.out.clone().unwrap_or_else(|| default_out_dir(&args.recording));
    let (rec, s) = replay(&args.recording, &out)?;
    let mut line = format!(
        "resmon replay: {} messages, {}, {} dropped messages; outputs in {}",
        rec.message_count(),
        crate::cmd_run::outcome(&s),
        s.dropped_messages,
        out.display()
    );
    if let Some(why) = &rec.incomplete {
        line = format!("warning: {why}; replayed what it holds\n{line}");
    }
    Ok(line)
}

#[cfg(test)]
mod tests {
    use super::*;
    use base_station::planner::Policy;
    use base_station::station::{Fault, StationCore};

    fn paper() -> Scenario {
        crate::scenarios::load_scenario(None).unwrap()
    }

    /// The base station's logic driven tick by tick, with the messages it publishes: the
    /// reference the derivation must reproduce.
    struct Station {
        core: StationCore,
        graphs: Vec<DesiredGraphJson>,
        reports: Vec<FaultReportJson>,
        records: Vec<BaseRecord>,
    }

    impl Station {
        fn new(s: &Scenario) -> Self {
            let core = StationCore::new(s, Policy::Exact);
            let graphs = vec![DesiredGraphJson::from(&core.message(u64::MAX))];
            Self { core, graphs, reports: vec![], records: vec![] }
        }

        /// One tick as the base station's loop runs it: team change, faults in order, assembly.
        fn tick(&mut self, t: u64, team: Option<(u128, u128)>, faults: &[(u64, usize, usize)], poses: &[[f64; 3]]) {
            if let Some((lost, rejoined)) = team {
                self.records.extend(self.core.change_team(lost, rejoined, t, poses));
            }
            let mut faults = faults.to_vec();
            faults.sort();
            for &(detected_tick, robot, sensor) in &faults {
                self.reports.push(FaultReportJson { robot: robot + 1, sensor: sensor + 1, detected_tick, report_id: 1 });
                self.records.extend(self.core.decide(Fault { detected_tick, robot, sensor }, t, poses));
            }
            self.records.extend(self.core.check_assembly(t, poses));
            self.graphs.push(DesiredGraphJson::from(&self.core.message(t)));
        }

        fn derived(&self, s: &Scenario) -> Vec<BaseRecord> {
            let derived = base_records(s, &self.graphs, &self.reports);
            for r in &derived {
                if let BaseRecord::Fault { decision_ms, .. } = r {
                    assert!(decision_ms.is_nan(), "decision_ms is not recoverable");
                }
            }
            without_timing(derived)
        }
    }

    fn without_timing(mut records: Vec<BaseRecord>) -> Vec<BaseRecord> {
        for r in &mut records {
            if let BaseRecord::Fault { decision_ms, .. } = r {
                *decision_ms = 0.0;
            }
        }
        records
    }

    /// Every robot within a few centimetres: every desired edge is realised.
    fn clustered(n: usize) -> Vec<[f64; 3]> {
        (0..n).map(|i| [0.02 * i as f64, 0.0, 0.0]).collect()
    }

    #[test]
    fn the_papers_decisions_and_assemblies_are_derived_from_the_graph_stream() {
        let s = paper();
        let (start, together) = (s.initial_poses(), clustered(s.robot_count()));
        let mut st = Station::new(&s);
        for (tick, robot, sensor) in s.failures() {
            st.tick(tick + 1, None, &[], &start);
            st.tick(tick + 2, None, &[(tick, robot, sensor)], &start);
            st.tick(tick + 3, None, &[], &start);
            st.tick(tick + 40, None, &[], &together);
        }
        let expected = without_timing(st.records.clone());
        assert_eq!(expected.iter().filter(|r| matches!(r, BaseRecord::Fault { .. })).count(), 6);
        assert_eq!(expected.iter().filter(|r| matches!(r, BaseRecord::Assembled { .. })).count(), 3, "the three reconfigurations assemble");
        assert_eq!(st.derived(&s), expected);
    }

    #[test]
    fn a_reconfiguration_and_a_benign_fault_in_one_tick_are_told_apart() {
        let s = paper();
        let f = s.failures();
        let mut st = Station::new(&s);
        st.tick(10, None, &[(f[0].0, f[0].1, f[0].2), (f[1].0, f[1].1, f[1].2)], &s.initial_poses());
        let expected = without_timing(st.records.clone());
        let verdicts: Vec<&str> = expected.iter().filter_map(|r| if let BaseRecord::Fault { verdict, .. } = r { Some(verdict.as_str()) } else { None }).collect();
        assert_eq!(verdicts, ["reconfigured", "benign"]);
        assert_eq!(st.derived(&s), expected);
    }

    #[test]
    fn robots_lost_and_back_are_team_changes() {
        let s = paper();
        let poses = s.initial_poses();
        let mut st = Station::new(&s);
        st.tick(40, Some((1 << 1, 0)), &[], &poses);
        st.tick(41, None, &[], &poses);
        st.tick(90, Some((0, 1 << 1)), &[], &poses);
        st.tick(130, None, &[], &clustered(s.robot_count()));
        let expected = without_timing(st.records.clone());
        assert_eq!(expected.iter().filter(|r| matches!(r, BaseRecord::TeamChanged { .. })).count(), 2);
        assert!(matches!(expected.last(), Some(BaseRecord::Assembled { tick: 130, .. })), "the rejoined robot's new edges assemble: {expected:?}");
        assert_eq!(st.derived(&s), expected);
    }

    #[test]
    fn agent_records_come_from_statuses_with_the_qp_mode_from_the_command() {
        let s = paper();
        let status = |robot: usize, tick: Option<u64>, qp_fallback: bool| AgentStatusJson { robot, tick, epoch: 1, healthy_sensors: vec![1], oho: true, qp_fallback, lambda_min: 0.5, neighbours_heard: vec![2], estimate: vec![0.25; 15], unacked_reports: 0 };
        let command = |robot: usize, tick: u64, v: f64| VelocityCommandJson { robot, tick, v, omega: 0.0, epoch: 1 };
        let rec = Recording {
            scenario_toml: String::new(),
            scenario: s.clone(),
            world_ticks: vec![],
            truths: vec![],
            commands: vec![command(1, 0, 0.1), command(1, 1, 0.0), command(1, 2, 0.05)],
            measurements: vec![],
            statuses: vec![status(1, None, false), status(1, Some(0), false), status(1, Some(1), true), status(1, Some(2), true), status(1, Some(2), false), status(99, Some(0), false)],
            reports: vec![],
            acks: vec![],
            graphs: vec![],
            stats: vec![],
            run_facts: BTreeMap::new(),
            recorder_facts: BTreeMap::new(),
            incomplete: None,
        };
        let r = records_from(&rec);
        assert_eq!(r.agents.len(), 9);
        let modes: Vec<(u64, &str)> = r.agents[0].iter().map(|a| (a.tick, a.qp_mode.as_str())).collect();
        // The hello is no record, a repeated tick keeps its later status, robot 99 is no robot.
        assert_eq!(modes, [(0, "nominal"), (1, "stopped"), (2, "nominal")]);
        assert!(r.agents[1..].iter().all(Vec::is_empty));
        assert_eq!((r.agents[0][0].robot, &r.agents[0][0].neighbours_heard), (1, &vec![2]));
    }
}
