//! `resmon replay RUN.mcap [--out DIR]`: the outputs of a run (`summary.json`, `timeseries.csv`,
//! the figures) regenerated from its recording alone, so a run recorded on a robot can be
//! analysed elsewhere. The scenario comes from the recording's `scenario.toml` attachment and
//! the process counters from its `resmon.process_stats` metadata.
//!
//! Where each record comes from:
//! - world records: `/world/truth` (state) joined with `/world/tick` (poses) by tick;
//! - agent records: `/agent/status`; `qp_mode` is "nominal" without a QP fallback, else
//!   "stopped" when the robot's command of that tick is zero and "fcbf_slack" otherwise;
//! - base-station records: `/base/decision`, each the record the station wrote to `base.jsonl`,
//!   `decision_ms` included; one per position in the file, in file order.

use crate::outputs::write_outputs_from;
use crate::summary::{outcome, RunRecords, Summary};
use runtime::records::{AgentRecord, BaseRecord, ProcessStats, QpMode, WorldRecord};
use recorder::json::*;
use recorder::schema::channel_of_topic;
use recorder::{RECORDER_METADATA, RUN_METADATA, SCENARIO_ATTACHMENT, STATS_METADATA};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use team_model::Scenario;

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
    /// The base station's decisions, as received (a restarted station sends its records again).
    pub decisions: Vec<DecisionJson>,
    /// Whether the recording has the `/base/decision` topic (a recorder before it had none).
    pub has_decision_topic: bool,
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
        self.world_ticks.len() + self.truths.len() + self.commands.len() + self.measurements.len() + self.statuses.len() + self.reports.len() + self.acks.len() + self.graphs.len() + self.decisions.len()
    }

    /// The base station's records, one per position in `base.jsonl`, in file order.
    pub fn base_records(&self) -> Vec<BaseRecord> {
        // Repeats of a position are copies of one line of the file: keep the first.
        let by_seq: BTreeMap<u64, &BaseRecord> = self.decisions.iter().rev().map(|d| (d.seq, &d.record)).collect();
        by_seq.into_values().cloned().collect()
    }

    /// Why the base station's records replayed are not all it wrote, if they are not: positions
    /// of `base.jsonl` with no decision in the recording before the last one that has, or no
    /// decision topic in a finished recording (a file cut short may end before it is declared).
    pub fn missing_decisions(&self) -> Option<String> {
        if !self.has_decision_topic && self.incomplete.is_none() {
            return Some(format!("the recording has no {} topic (an older recorder): the replayed summary lists no decisions", recorder::schema::topic(ipc_types::Channel::BaseDecision)));
        }
        let seqs: std::collections::BTreeSet<u64> = self.decisions.iter().map(|d| d.seq).collect();
        let last = *seqs.last()?;
        let missing: Vec<u64> = (0..last).filter(|s| !seqs.contains(s)).collect();
        (!missing.is_empty()).then(|| format!("the recording lacks base-station records {missing:?} (0-based positions in base.jsonl): the replayed summary leaves them out"))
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
    let (mut world_ticks, mut truths, mut commands, mut measurements, mut statuses, mut reports, mut acks, mut graphs, mut decisions) = (vec![], vec![], vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut incomplete = None;
    let mut saw_footer = false;
    let mut has_decision_topic = false;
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
                has_decision_topic |= channel_of_topic(&c.topic) == Some(ipc_types::Channel::BaseDecision);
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
                    C::BaseDecision => decode(path, topic, index, &data, &mut decisions)?,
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
    Ok(Recording { scenario_toml, scenario, world_ticks, truths, commands, measurements, statuses, reports, acks, graphs, decisions, has_decision_topic, stats, run_facts, recorder_facts, incomplete })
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
            (false, _) => QpMode::Nominal,
            (true, Some(true)) => QpMode::Stopped,
            (true, _) => QpMode::FcbfSlack,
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
                qp_mode,
            },
        );
    }
    RunRecords {
        world: world.into_values().collect(),
        agents: agents.into_iter().map(|m| m.into_values().collect()).collect(),
        base: rec.base_records(),
        stats: rec.stats.clone(),
    }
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
        outcome(&s),
        s.dropped_messages,
        out.display()
    );
    if let Some(why) = &rec.incomplete {
        line = format!("warning: {why}; replayed what it holds\n{line}");
    }
    if let Some(why) = rec.missing_decisions() {
        line = format!("warning: {why}\n{line}");
    }
    Ok(line)
}

#[cfg(test)]
mod tests {
    use super::*;
    use planner::Policy;
    use base_station::station::{Fault, StationCore};

    fn paper() -> Scenario {
        team_model::embedded::load_scenario(None).unwrap()
    }

    fn recording(s: &Scenario, decisions: Vec<DecisionJson>) -> Recording {
        Recording {
            scenario_toml: String::new(),
            scenario: s.clone(),
            world_ticks: vec![],
            truths: vec![],
            commands: vec![],
            measurements: vec![],
            statuses: vec![],
            reports: vec![],
            acks: vec![],
            graphs: vec![],
            decisions,
            has_decision_topic: true,
            stats: vec![],
            run_facts: BTreeMap::new(),
            recorder_facts: BTreeMap::new(),
            incomplete: None,
        }
    }

    #[test]
    fn the_base_stations_records_come_back_exactly_from_its_decisions() {
        // The paper's faults decided by the station's logic, sent and recorded as in a run.
        let s = paper();
        let ctx = runtime::shell::validation_context(&s).unwrap();
        let mut st = StationCore::new(&s, Policy::Exact);
        let together: Vec<[f64; 3]> = (0..s.robot_count()).map(|i| [0.02 * i as f64, 0.0, 0.0]).collect();
        let mut records = Vec::new();
        for (tick, robot, sensor) in s.failures() {
            records.extend(st.decide(Fault { detected_tick: tick, robot, sensor }, tick + 2, &s.initial_poses()));
            records.extend(st.check_assembly(tick + 40, &together));
        }
        records.extend(st.change_team(1 << 1, 0, 500, &s.initial_poses()));
        let sent: Vec<DecisionJson> = records.iter().enumerate().map(|(seq, r)| DecisionJson::new(&r.decision(seq as u64, &ctx).unwrap(), &ctx).unwrap()).collect();
        let text: Vec<String> = sent.iter().map(|d| serde_json::to_string(d).unwrap()).collect();
        let mut received: Vec<DecisionJson> = text.iter().map(|t| serde_json::from_str(t).unwrap()).collect();
        // A restarted station sends the records of its predecessor again.
        received.extend(received[..4].to_vec());
        let rec = recording(&s, received);
        assert_eq!(rec.base_records(), records, "every record, decision_ms included, once, in file order");
        assert!(records.iter().any(|r| matches!(r, BaseRecord::TeamChanged { .. })) && records.iter().any(|r| matches!(r, BaseRecord::Assembled { .. })));
        assert_eq!(rec.missing_decisions(), None);
        let summary = crate::summary::summarize(&s, &records_from(&rec));
        assert_eq!(summary.faults.len(), 6);

        let mut gap = recording(&s, sent.clone());
        gap.decisions.remove(2);
        assert!(gap.missing_decisions().is_some_and(|w| w.contains("[2]")), "{:?}", gap.missing_decisions());
        assert_eq!(gap.base_records().len(), records.len() - 1);
        let mut old = recording(&s, vec![]);
        old.has_decision_topic = false;
        assert!(old.missing_decisions().is_some_and(|w| w.contains("/base/decision")));
        old.incomplete = Some("cut short".into());
        assert_eq!(old.missing_decisions(), None, "said once, by the incomplete recording's warning");
        assert_eq!(recording(&s, vec![]).missing_decisions(), None, "a run without decisions");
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
            decisions: vec![],
            has_decision_topic: true,
            stats: vec![],
            run_facts: BTreeMap::new(),
            recorder_facts: BTreeMap::new(),
            incomplete: None,
        };
        let r = records_from(&rec);
        assert_eq!(r.agents.len(), 9);
        let modes: Vec<(u64, QpMode)> = r.agents[0].iter().map(|a| (a.tick, a.qp_mode)).collect();
        // The hello is no record, a repeated tick keeps its later status, robot 99 is no robot.
        assert_eq!(modes, [(0, QpMode::Nominal), (1, QpMode::Stopped), (2, QpMode::Nominal)]);
        assert!(r.agents[1..].iter().all(Vec::is_empty));
        assert_eq!((r.agents[0][0].robot, &r.agents[0][0].neighbours_heard), (1, &vec![2]));
    }
}
