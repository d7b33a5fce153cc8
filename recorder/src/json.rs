//! The JSON form of every wire message as it is stored in `run.mcap`: only the meaningful entries
//! (the run's robots, the used rows and state entries), masks as lists, robot and sensor ids
//! 1-based as in every other resmon file, enums by name. `resmon replay` reads the same types
//! back, so writer and reader cannot disagree on a field.

use runtime::records::BaseRecord;
use ipc_types::{AgentStatus, BaseDecision, DesiredGraph, FaultAck, FaultReport, InvalidMessage, MAX_ROBOTS, Phase, SharedMeasurement, ValidationContext, VelocityCommand, Verdict, WORLD_TICK_FINAL, WorldTick, WorldTruth};
use serde::{Deserialize, Serialize};

/// Tick of a hello `AgentStatus` and of the first `DesiredGraph`: "before tick 0". Stored as
/// `null`, since 2^64 − 1 is no integer a JSON tool such as Foxglove reads exactly.
pub const BEFORE_TICK_0: u64 = u64::MAX;

/// 1-based ids of the set bits of a robot mask, below `count`.
pub fn robot_ids(mask: u128, count: usize) -> Vec<usize> {
    (0..count.min(MAX_ROBOTS)).filter(|&i| mask >> i & 1 == 1).map(|i| i + 1).collect()
}

/// 1-based ids of the sensors in a sensor mask.
pub fn sensor_ids(mask: u32) -> Vec<usize> {
    (0..32).filter(|&k| mask >> k & 1 == 1).map(|k| k + 1).collect()
}

fn tick_or_null(tick: u64) -> Option<u64> {
    (tick != BEFORE_TICK_0).then_some(tick)
}

/// x, y, heading of one robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseJson {
    pub robot: usize,
    pub x: f64,
    pub y: f64,
    pub heading: f64,
}

/// One robot's sensor readings of a tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReadingsJson {
    pub robot: usize,
    /// Sensors that produced data.
    pub sensors: Vec<usize>,
    /// Their rows, in ascending sensor order.
    pub values: Vec<f64>,
}

/// `/world/tick`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldTickJson {
    pub tick: u64,
    pub time_s: f64,
    /// The run is over (published once, after the last tick).
    #[serde(rename = "final")]
    pub is_final: bool,
    pub drone_count: u32,
    /// Robots whose bodies are commanded.
    pub alive: Vec<usize>,
    /// One per robot, in id order.
    pub poses: Vec<PoseJson>,
    /// One per robot, in id order.
    pub readings: Vec<ReadingsJson>,
}

impl From<&WorldTick> for WorldTickJson {
    fn from(m: &WorldTick) -> Self {
        let n = (m.robot_count as usize).min(MAX_ROBOTS);
        Self {
            tick: m.tick,
            time_s: m.time_s,
            is_final: m.flags & WORLD_TICK_FINAL != 0,
            drone_count: m.drone_count,
            alive: robot_ids(m.alive, n),
            poses: m.poses[..n].iter().enumerate().map(|(i, p)| PoseJson { robot: i + 1, x: p[0], y: p[1], heading: p[2] }).collect(),
            readings: m.readings[..n]
                .iter()
                .enumerate()
                .map(|(i, r)| ReadingsJson { robot: i + 1, sensors: sensor_ids(r.sensors_with_data), values: r.values().to_vec() })
                .collect(),
        }
    }
}

/// `/world/truth`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldTruthJson {
    pub tick: u64,
    pub time_s: f64,
    /// True process state.
    pub state: Vec<f64>,
}

impl From<&WorldTruth> for WorldTruthJson {
    fn from(m: &WorldTruth) -> Self {
        Self { tick: m.tick, time_s: m.time_s, state: m.state().to_vec() }
    }
}

/// `/agent/command`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VelocityCommandJson {
    pub robot: usize,
    pub tick: u64,
    /// Linear velocity, m/s.
    pub v: f64,
    /// Angular velocity, rad/s.
    pub omega: f64,
    pub epoch: u64,
}

impl From<&VelocityCommand> for VelocityCommandJson {
    fn from(m: &VelocityCommand) -> Self {
        Self { robot: m.robot as usize + 1, tick: m.tick, v: m.v, omega: m.omega, epoch: m.epoch }
    }
}

/// `/agent/measurement`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SharedMeasurementJson {
    pub robot: usize,
    pub tick: u64,
    pub epoch: u64,
    /// Sensors whose rows are included.
    pub sensors: Vec<usize>,
    pub values: Vec<f64>,
}

impl From<&SharedMeasurement> for SharedMeasurementJson {
    fn from(m: &SharedMeasurement) -> Self {
        Self { robot: m.robot as usize + 1, tick: m.tick, epoch: m.epoch, sensors: sensor_ids(m.sensors), values: m.values().to_vec() }
    }
}

/// `/agent/status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentStatusJson {
    pub robot: usize,
    /// Last tick handled; `null` for the hello an agent sends before tick 0.
    pub tick: Option<u64>,
    pub epoch: u64,
    pub healthy_sensors: Vec<usize>,
    /// One-hop observable.
    pub oho: bool,
    /// The controller's QP fell back to a slack or stop solution this tick.
    pub qp_fallback: bool,
    /// λ_min of the robot's one-hop Gramian.
    pub lambda_min: f64,
    pub neighbours_heard: Vec<usize>,
    pub estimate: Vec<f64>,
    pub unacked_reports: u32,
}

impl From<&AgentStatus> for AgentStatusJson {
    fn from(m: &AgentStatus) -> Self {
        Self {
            robot: m.robot as usize + 1,
            tick: tick_or_null(m.tick),
            epoch: m.epoch,
            healthy_sensors: sensor_ids(m.healthy_sensors),
            oho: m.oho != 0,
            qp_fallback: m.qp_fallback != 0,
            lambda_min: m.lambda_min,
            neighbours_heard: robot_ids(m.neighbours_heard, MAX_ROBOTS),
            estimate: m.estimate().to_vec(),
            unacked_reports: m.unacked_reports,
        }
    }
}

/// `/base/fault_report`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultReportJson {
    pub robot: usize,
    pub sensor: usize,
    /// First tick the sensor gave no data.
    pub detected_tick: u64,
    pub report_id: u64,
}

impl From<&FaultReport> for FaultReportJson {
    fn from(m: &FaultReport) -> Self {
        Self { robot: m.robot as usize + 1, sensor: m.sensor as usize + 1, detected_tick: m.detected_tick, report_id: m.report_id }
    }
}

/// `/base/fault_ack`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultAckJson {
    pub robot: usize,
    pub sensor: usize,
    pub report_id: u64,
}

impl From<&FaultAck> for FaultAckJson {
    fn from(m: &FaultAck) -> Self {
        Self { robot: m.robot as usize + 1, sensor: m.sensor as usize + 1, report_id: m.report_id }
    }
}

/// `/base/desired_graph`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesiredGraphJson {
    pub epoch: u64,
    pub robot_count: u32,
    /// Tick the graph was decided at; `null` for the initial graph ("before tick 0").
    pub decided_tick: Option<u64>,
    pub alive: Vec<usize>,
    /// Edges [i, j], i < j, sorted.
    pub edges: Vec<[usize; 2]>,
    /// Γ: each robot's current sensors, in id order.
    pub resources: Vec<Vec<usize>>,
    /// "monitoring", "planning" or "assembling".
    pub phase: String,
    /// Outcome of the last fault handled ("none" before the first).
    pub last_verdict: Verdict,
}

/// Names of [`Phase`] values in recordings.
pub const PHASES: [&str; 3] = ["monitoring", "planning", "assembling"];

/// The recording's name of a phase carried as `u32` (validated messages carry known values).
pub fn phase_name(phase: u32) -> &'static str {
    match Phase::try_from(phase) {
        Ok(Phase::Monitoring) => PHASES[0],
        Ok(Phase::Planning) => PHASES[1],
        Ok(Phase::Assembling) => PHASES[2],
        Err(_) => "unknown",
    }
}


impl From<&DesiredGraph> for DesiredGraphJson {
    fn from(m: &DesiredGraph) -> Self {
        let n = (m.robot_count as usize).min(MAX_ROBOTS);
        let mut edges = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                if m.has_edge(i, j) {
                    edges.push([i + 1, j + 1]);
                }
            }
        }
        Self {
            epoch: m.epoch,
            robot_count: m.robot_count,
            decided_tick: tick_or_null(m.decided_tick),
            alive: robot_ids(m.alive, n),
            edges,
            resources: m.resources[..n].iter().map(|g| sensor_ids(*g)).collect(),
            phase: phase_name(m.phase).into(),
            // Validated messages carry a known verdict.
            last_verdict: m.last_verdict().unwrap_or_default(),
        }
    }
}

/// `/base/decision`: one base-station decision, its `base.jsonl` record as the station wrote it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionJson {
    /// Position of the record in `base.jsonl` (a restarted station sends its records again).
    pub seq: u64,
    pub record: BaseRecord,
}

impl DecisionJson {
    /// The JSON form of a decision valid in the run `ctx`.
    pub fn new(m: &BaseDecision, ctx: &ValidationContext) -> Result<Self, InvalidMessage> {
        Ok(Self { seq: m.seq, record: BaseRecord::from_decision(m, ctx)? })
    }

    /// The tick the decision was taken at (a fault's `decided_tick`, not its detection).
    pub fn tick(&self) -> u64 {
        match &self.record {
            BaseRecord::Fault { decided_tick, .. } => *decided_tick,
            BaseRecord::TeamChanged { tick, .. } | BaseRecord::Assembled { tick, .. } => *tick,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_tick_keeps_only_the_runs_robots_and_used_rows() {
        let mut m = WorldTick::zeroed();
        m.tick = 7;
        m.time_s = 7.0 / 30.0;
        m.robot_count = 3;
        m.drone_count = 2;
        m.alive = 0b101 | 1 << 40; // a bit beyond the team is not a robot of the run
        m.poses[0] = [0.5, -0.25, 1.0];
        m.poses[2] = [1.5, 2.0, -3.0];
        m.poses[3] = [9.0, 9.0, 9.0];
        m.readings[0].set(0b10010, &[1.0, 2.0, 3.0]).unwrap();
        m.readings[3].set(1, &[42.0]).unwrap();
        let j = WorldTickJson::from(&m);
        assert_eq!((j.tick, j.is_final, j.drone_count), (7, false, 2));
        assert_eq!(j.alive, vec![1, 3]);
        assert_eq!(j.poses.len(), 3);
        assert_eq!(j.poses[2], PoseJson { robot: 3, x: 1.5, y: 2.0, heading: -3.0 });
        assert_eq!(j.readings[0], ReadingsJson { robot: 1, sensors: vec![2, 5], values: vec![1.0, 2.0, 3.0] });
        assert_eq!(j.readings.len(), 3);
        assert!(j.readings[1].values.is_empty() && j.readings[1].sensors.is_empty());
        m.flags = WORLD_TICK_FINAL;
        let v = serde_json::to_value(WorldTickJson::from(&m)).unwrap();
        assert_eq!(v["final"], true);
        assert_eq!(v["poses"][0]["heading"], 1.0);
    }

    #[test]
    fn status_hello_and_ids_are_one_based() {
        let mut m = AgentStatus::zeroed();
        m.robot = 4;
        m.tick = BEFORE_TICK_0;
        m.healthy_sensors = 0b1011;
        m.neighbours_heard = 1 << 0 | 1 << 8;
        m.oho = 1;
        m.lambda_min = 0.125;
        m.set_estimate(&[1.0, -2.0]).unwrap();
        let j = AgentStatusJson::from(&m);
        assert_eq!(j.robot, 5);
        assert_eq!(j.tick, None);
        assert_eq!(j.healthy_sensors, vec![1, 2, 4]);
        assert_eq!(j.neighbours_heard, vec![1, 9]);
        assert_eq!(j.estimate, vec![1.0, -2.0]);
        assert!(j.oho && !j.qp_fallback);
        let text = serde_json::to_string(&j).unwrap();
        assert!(text.contains("\"tick\":null"), "{text}");
        assert_eq!(serde_json::from_str::<AgentStatusJson>(&text).unwrap(), j);
        m.tick = 12;
        assert_eq!(AgentStatusJson::from(&m).tick, Some(12));
    }

    #[test]
    fn desired_graph_lists_edges_once_with_names() {
        let mut m = DesiredGraph::zeroed();
        m.epoch = 3;
        m.robot_count = 4;
        m.set_edge(0, 1, true);
        m.set_edge(3, 1, true);
        m.set_edge(2, 3, true);
        m.resources[..4].copy_from_slice(&[0b1, 0b110, 0, 0b10000]);
        m.alive = 0b1111;
        m.decided_tick = 150;
        m.phase = Phase::Assembling.into();
        m.last_verdict = Verdict::Reconfigured.into();
        let j = DesiredGraphJson::from(&m);
        assert_eq!(j.edges, vec![[1, 2], [2, 4], [3, 4]]);
        assert_eq!(j.resources, vec![vec![1], vec![2, 3], vec![], vec![5]]);
        assert_eq!((j.phase.as_str(), j.last_verdict, j.decided_tick), ("assembling", Verdict::Reconfigured, Some(150)));
        assert_eq!(serde_json::to_value(&j).unwrap()["last_verdict"], "reconfigured");
        m.decided_tick = BEFORE_TICK_0;
        assert_eq!(DesiredGraphJson::from(&m).decided_tick, None);
    }

    #[test]
    fn small_messages_convert_field_by_field() {
        let c = VelocityCommandJson::from(&VelocityCommand { robot: 0, tick: 9, v: 0.1, omega: -0.2, epoch: 2 });
        assert_eq!(c, VelocityCommandJson { robot: 1, tick: 9, v: 0.1, omega: -0.2, epoch: 2 });
        let r = FaultReportJson::from(&FaultReport { robot: 6, sensor: 3, detected_tick: 150, report_id: 1 });
        assert_eq!(r, FaultReportJson { robot: 7, sensor: 4, detected_tick: 150, report_id: 1 });
        let a = FaultAckJson::from(&FaultAck { robot: 6, sensor: 3, report_id: 1 });
        assert_eq!(a, FaultAckJson { robot: 7, sensor: 4, report_id: 1 });
        let mut s = SharedMeasurement::zeroed();
        s.robot = 2;
        s.tick = 5;
        s.set_rows(0b101, &[0.5, 0.25]).unwrap();
        assert_eq!(SharedMeasurementJson::from(&s), SharedMeasurementJson { robot: 3, tick: 5, epoch: 0, sensors: vec![1, 3], values: vec![0.5, 0.25] });
        let mut t = WorldTruth::zeroed();
        t.set_state(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!(WorldTruthJson::from(&t).state, vec![1.0, 2.0, 3.0]);
    }

    #[test]
    fn floats_survive_the_json_round_trip_exactly() {
        // Replay rebuilds summary and time series from these numbers: they must come back bit
        // for bit, like the JSON-lines records the processes write.
        let values = [0.1, 1.0 / 3.0, -2.718281828459045e-7, 123456.789e10, f64::MIN_POSITIVE, 5e-324];
        let t = WorldTruthJson { tick: 1, time_s: 1.0 / 30.0, state: values.to_vec() };
        let back: WorldTruthJson = serde_json::from_str(&serde_json::to_string(&t).unwrap()).unwrap();
        for (a, b) in back.state.iter().zip(&values) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(back.time_s.to_bits(), t.time_s.to_bits());
    }
}
