//! A run's summary (`summary.json`, the documented schema users script against) and time series
//! (`timeseries.csv`, the data behind the paper's Figs. 5–7): pure functions of the records its
//! processes wrote under `RUN_DIR/data/`.

use runtime::records::{data_path, read_jsonl, AgentRecord, BaseRecord, ProcessStats, RecordError, WorldRecord};
use ipc_types::Verdict;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use team_model::sensors::set_members;
use team_model::Scenario;

/// The process name of the recorder's stats.
use runtime::records::{agent_process, BASE_STATION_PROCESS, RECORDER_PROCESS as RECORDER, WORLD_PROCESS};

/// One fault of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultSummary {
    pub tick: u64,
    pub robot: usize,
    pub sensor: usize,
    pub verdict: Verdict,
    pub lost_oho: Vec<usize>,
    pub added: Vec<[usize; 2]>,
    pub removed: Vec<[usize; 2]>,
    /// Wall-clock planning time: the one field of the summary that differs between identical runs.
    pub decision_ms: f64,
    pub epoch: u64,
    pub objective: Option<f64>,
    pub assembled_tick: Option<u64>,
}

/// Robots lost or rejoined, and the re-planned edges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeamChangeSummary {
    pub tick: u64,
    pub lost: Vec<usize>,
    pub rejoined: Vec<usize>,
    pub added: Vec<[usize; 2]>,
    pub removed: Vec<[usize; 2]>,
    pub epoch: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotSummary {
    pub id: usize,
    pub mean_error_before_first_fault: Option<f64>,
    pub mean_error_after_last_assembly: Option<f64>,
}

/// `summary.json` (ids 1-based, edges [i, j] with i < j, sorted).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub ticks: u64,
    pub faults: Vec<FaultSummary>,
    pub final_edges: Vec<[usize; 2]>,
    pub final_resources: Vec<Vec<usize>>,
    /// Every alive robot OHO and the alive team connected, in the final graph.
    pub final_team_oho: bool,
    /// Robots declared lost (silent past the grace period) and not back at the end.
    pub lost_robots: Vec<usize>,
    pub team_changes: Vec<TeamChangeSummary>,
    pub robots: Vec<RobotSummary>,
    /// Messages the control loop's processes (world, agents, base station) failed to receive.
    pub dropped_messages: u64,
    /// Messages the recorder could not keep up with (it never slows the loop, so it drops
    /// instead); like `decision_ms`, it depends on the machine's load, not on the scenario.
    #[serde(default)]
    pub recorder_dropped: u64,
    pub invalid_messages: u64,
    pub qp_fallbacks: u64,
    pub deadline_misses: u64,
}

/// Everything a run recorded.
pub struct RunRecords {
    pub world: Vec<WorldRecord>,
    pub agents: Vec<Vec<AgentRecord>>,
    pub base: Vec<BaseRecord>,
    pub stats: Vec<ProcessStats>,
}

/// Reads the records of a run of scenario `s`; a missing agent or stats file counts as empty.
pub fn read_records(run_dir: &Path, s: &Scenario) -> Result<RunRecords, RecordError> {
    let optional = |name: &str| -> Result<Option<std::path::PathBuf>, RecordError> {
        let p = data_path(run_dir, name);
        Ok(p.exists().then_some(p))
    };
    let world = read_jsonl(&data_path(run_dir, "world.jsonl"))?;
    let base = match optional("base.jsonl")? {
        Some(p) => read_jsonl(&p)?,
        None => Vec::new(),
    };
    let mut agents = Vec::new();
    for id in 1..=s.robot_count() {
        agents.push(match optional(&format!("{}.jsonl", agent_process(id)))? {
            Some(p) => latest_per_tick(read_jsonl(&p)?),
            None => Vec::new(),
        });
    }
    let mut stats = Vec::new();
    // The recorder's counters too: messages it dropped show in `recorder_dropped`.
    let names = [WORLD_PROCESS, BASE_STATION_PROCESS].map(String::from).into_iter().chain((1..=s.robot_count()).map(agent_process)).chain(std::iter::once(RECORDER.to_string()));
    for name in names {
        if let Some(p) = optional(&format!("{name}.stats.json"))? {
            let text = std::fs::read_to_string(&p).map_err(|source| RecordError::Open { path: p.clone(), source })?;
            let st: ProcessStats = serde_json::from_str(&text).map_err(|e| RecordError::Parse { path: p.clone(), line: 1, message: e.to_string() })?;
            stats.push(st);
        }
    }
    Ok(RunRecords { world, agents, base, stats })
}

/// One record per tick, in tick order: a restarted agent may record again the tick it was
/// killed in; its later record is the one the team saw.
pub fn latest_per_tick(records: Vec<AgentRecord>) -> Vec<AgentRecord> {
    let by_tick: BTreeMap<u64, AgentRecord> = records.into_iter().map(|r| (r.tick, r)).collect();
    by_tick.into_values().collect()
}

pub use team_model::exogenous::axis_errors;

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, count) = v.fold((0.0, 0usize), |(s, c), x| (s + x, c + 1));
    (count > 0).then(|| sum / count as f64)
}

/// The base station's desired team replayed from its records onto the scenario's initial one:
/// the desired graph, Γ and the robots alive (0-based, as in the libraries).
#[derive(Debug, Clone, PartialEq)]
pub struct DesiredTeam {
    pub graph: team_model::Graph,
    pub resources: Vec<team_model::sensors::SensorSet>,
    pub alive: u128,
}

impl DesiredTeam {
    /// The scenario's initial graph and Γ, every robot alive.
    pub fn initial(s: &Scenario) -> Self {
        Self { graph: s.initial_graph.clone(), resources: s.initial_resources.clone(), alive: team_model::graph::all_robots(s.robot_count()) }
    }

    /// Applies one base-station record, as the station did: a team change removes before it
    /// adds, a fault adds before it removes and clears the failed sensor; an assembly changes
    /// nothing. Ids outside the team (a corrupt recording) are skipped.
    pub fn apply(&mut self, b: &BaseRecord) {
        let n = self.graph.n();
        let valid = |[i, j]: [usize; 2]| (1..=n).contains(&i) && (1..=n).contains(&j);
        let (add, remove, add_first) = match b {
            BaseRecord::TeamChanged { added, removed, alive, .. } => {
                self.alive = alive.iter().filter(|&&i| (1..=team_model::MAX_ROBOTS).contains(&i)).fold(0u128, |m, i| m | 1u128 << (i - 1));
                (added, removed, false)
            }
            BaseRecord::Fault { robot, sensor, added, removed, .. } => {
                if let (Some(g), true) = (robot.checked_sub(1).and_then(|r| self.resources.get_mut(r)), (1..=team_model::sensors::MAX_SENSOR_TYPES).contains(sensor)) {
                    *g &= !(1 << (sensor - 1));
                }
                (added, removed, true)
            }
            BaseRecord::Assembled { .. } => return,
        };
        let add_all = |g: &mut team_model::Graph| add.iter().filter(|e| valid(**e)).for_each(|[i, j]| g.add_edge(i - 1, j - 1));
        let remove_all = |g: &mut team_model::Graph| remove.iter().filter(|e| valid(**e)).for_each(|[i, j]| g.remove_edge(i - 1, j - 1));
        if add_first {
            add_all(&mut self.graph);
            remove_all(&mut self.graph);
        } else {
            remove_all(&mut self.graph);
            add_all(&mut self.graph);
        }
    }
}

/// Builds the summary of a run.
pub fn summarize(s: &Scenario, r: &RunRecords) -> Summary {
    let truth: BTreeMap<u64, &WorldRecord> = r.world.iter().map(|w| (w.tick, w)).collect();
    let assembled: Vec<(u64, u64)> = r.base.iter().filter_map(|b| if let BaseRecord::Assembled { epoch, tick } = b { Some((*epoch, *tick)) } else { None }).collect();
    let mut team = DesiredTeam::initial(s);
    let mut faults = Vec::new();
    let mut team_changes = Vec::new();
    for b in &r.base {
        team.apply(b);
        if let BaseRecord::TeamChanged { tick, lost, rejoined, added, removed, epoch, .. } = b {
            team_changes.push(TeamChangeSummary { tick: *tick, lost: lost.clone(), rejoined: rejoined.clone(), added: added.clone(), removed: removed.clone(), epoch: *epoch });
        }
        if let BaseRecord::Fault { tick, robot, sensor, verdict, lost_oho, added, removed, decision_ms, epoch, objective, .. } = b {
            let assembled_tick = if *verdict == Verdict::Reconfigured { assembled.iter().find(|(e, _)| e >= epoch).map(|(_, t)| *t) } else { None };
            faults.push(FaultSummary {
                tick: *tick,
                robot: *robot,
                sensor: *sensor,
                verdict: *verdict,
                lost_oho: lost_oho.clone(),
                added: added.clone(),
                removed: removed.clone(),
                decision_ms: *decision_ms,
                epoch: *epoch,
                objective: *objective,
                assembled_tick,
            });
        }
    }
    let first_fault = faults.first().map(|f| f.tick).unwrap_or(u64::MAX);
    let settled_from = faults.iter().map(|f| f.assembled_tick.unwrap_or(f.tick)).max().unwrap_or(0);
    let robots = (0..s.robot_count())
        .map(|i| {
            let errors: Vec<(u64, f64)> = r.agents[i]
                .iter()
                .filter_map(|a| truth.get(&a.tick).map(|w| (a.tick, axis_errors(&a.estimate, &w.state, s.drones).iter().sum::<f64>() / 3.0)))
                .collect();
            RobotSummary {
                id: i + 1,
                mean_error_before_first_fault: mean(errors.iter().filter(|(t, _)| *t < first_fault).map(|(_, e)| *e)),
                mean_error_after_last_assembly: mean(errors.iter().filter(|(t, _)| *t >= settled_from).map(|(_, e)| *e)),
            }
        })
        .collect();
    let total = |f: fn(&ProcessStats) -> u64| r.stats.iter().map(f).sum::<u64>();
    let DesiredTeam { graph, resources, alive } = team;
    Summary {
        ticks: r.world.len() as u64,
        faults,
        final_edges: graph.edges().into_iter().map(|(i, j)| [i + 1, j + 1]).collect(),
        final_resources: resources.iter().map(|g| set_members(*g).map(|k| k + 1).collect()).collect(),
        final_team_oho: planner::is_healthy(&s.team, &graph, &resources, alive),
        lost_robots: team_model::graph::bits(!alive).filter(|&i| i < s.robot_count()).map(|i| i + 1).collect(),
        team_changes,
        robots,
        dropped_messages: total(|p| if p.process == RECORDER { 0 } else { p.dropped }),
        recorder_dropped: total(|p| if p.process == RECORDER { p.dropped } else { 0 }),
        invalid_messages: total(|p| p.invalid),
        qp_fallbacks: total(|p| p.qp_fallbacks),
        deadline_misses: total(|p| p.deadline_misses),
    }
}

/// `timeseries.csv`: one row per robot per tick.
pub fn timeseries_csv(s: &Scenario, r: &RunRecords) -> String {
    let truth: BTreeMap<u64, &WorldRecord> = r.world.iter().map(|w| (w.tick, w)).collect();
    let mut rows: Vec<(u64, usize, String)> = Vec::new();
    for (i, records) in r.agents.iter().enumerate() {
        for a in records {
            let Some(w) = truth.get(&a.tick) else { continue };
            let e = axis_errors(&a.estimate, &w.state, s.drones);
            let p = w.poses.get(i).copied().unwrap_or([f64::NAN; 3]);
            rows.push((
                a.tick,
                i + 1,
                format!("{},{},{},{:.6e},{:.6e},{:.6e},{:.6e},{:.6},{:.6},{:.6},{}", a.tick, i + 1, a.oho as u8, a.lambda_min, e[0], e[1], e[2], p[0], p[1], p[2], a.neighbours_heard.len()),
            ));
        }
    }
    // A restarted agent may have recorded a tick twice: keep the last record of each (tick, robot).
    rows.sort_by_key(|(t, i, _)| (*t, *i));
    rows.dedup_by(|later, earlier| {
        let same = later.0 == earlier.0 && later.1 == earlier.1;
        if same {
            std::mem::swap(later, earlier);
        }
        same
    });
    let mut out = String::from("tick,robot,oho,lambda_min,err_x,err_y,err_z,x,y,heading,neighbours_heard\n");
    for (_, _, line) in rows {
        let _ = writeln!(out, "{line}");
    }
    out
}

/// One line of what a run did: ticks, faults, how many were reconfigured and assembled, OHO.
pub fn outcome(s: &Summary) -> String {
    let reconf = s.faults.iter().filter(|f| f.verdict == Verdict::Reconfigured).count();
    let assembled = s.faults.iter().filter(|f| f.assembled_tick.is_some()).count();
    format!(
        "{} ticks, {} faults ({} reconfigured, {} assembled), team OHO at the end: {}",
        s.ticks,
        s.faults.len(),
        reconf,
        assembled,
        if s.final_team_oho { "yes" } else { "no" }
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use runtime::records::QpMode;

    #[test]
    fn a_tick_recorded_twice_keeps_its_later_record() {
        let rec = |tick, epoch| AgentRecord { tick, robot: 1, epoch, healthy_sensors: vec![], oho: true, lambda_min: 0.1, estimate: vec![], neighbours_heard: vec![], qp_mode: QpMode::Nominal };
        let kept = latest_per_tick(vec![rec(1, 1), rec(2, 1), rec(2, 2), rec(3, 2)]);
        assert_eq!(kept.iter().map(|r| (r.tick, r.epoch)).collect::<Vec<_>>(), [(1, 1), (2, 2), (3, 2)]);
    }

    #[test]
    fn axis_errors_average_over_drones() {
        let truth = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let est = [1.5, 2.0, 2.0, 4.5, 6.0, 6.0];
        assert_eq!(axis_errors(&est, &truth, Some(2)), [0.5, 0.5, 0.5]);
        assert_eq!(axis_errors(&est, &truth, None), [0.5; 3]);
    }

    #[test]
    fn summary_replays_decisions_onto_the_initial_graph() {
        let s = team_model::embedded::load_scenario(None).unwrap();
        let state = s.initial_state.clone();
        let world: Vec<WorldRecord> = (0..300).map(|t| WorldRecord { tick: t, time_s: 0.0, state: state.clone(), poses: s.initial_poses() }).collect();
        let agents = (0..9)
            .map(|i| {
                (0..300)
                    .map(|t| AgentRecord { tick: t, robot: i + 1, epoch: 1, healthy_sensors: vec![], oho: true, lambda_min: 0.1, estimate: state.iter().map(|v| v + if t < 150 { 0.01 } else { 0.02 }).collect(), neighbours_heard: vec![], qp_mode: QpMode::Nominal })
                    .collect()
            })
            .collect();
        let base = vec![
            BaseRecord::Fault { tick: 150, robot: 7, sensor: 4, verdict: Verdict::Reconfigured, lost_oho: vec![8], added: vec![[5, 8]], removed: vec![], decision_ms: 0.1, epoch: 2, decided_tick: 152, objective: Some(1.0) },
            BaseRecord::Assembled { epoch: 2, tick: 190 },
        ];
        let stats = vec![ProcessStats { process: "world".into(), invalid: 2, ..Default::default() }];
        let sum = summarize(&s, &RunRecords { world, agents, base, stats });
        assert_eq!(sum.faults[0].assembled_tick, Some(190));
        assert!(sum.final_edges.contains(&[5, 8]));
        assert_eq!(sum.final_edges.len(), s.initial_graph.edge_count() + 1);
        assert_eq!(sum.final_resources[6], Vec::<usize>::new());
        assert_eq!(sum.invalid_messages, 2);
        let r = &sum.robots[0];
        assert!((r.mean_error_before_first_fault.unwrap() - 0.01).abs() < 1e-12);
        assert!((r.mean_error_after_last_assembly.unwrap() - 0.02).abs() < 1e-12);
    }
}
