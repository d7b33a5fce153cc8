//! The wire messages. Every field is a plain integer or float, so any bit pattern found in shared
//! memory is a valid value of the type; meaning (ranges, enums, flags) is checked by
//! [`crate::Validate`]. Indices inside messages are 0-based.

use iceoryx2::prelude::ZeroCopySend;

use crate::error::InvalidMessage;
use crate::{MAX_ROBOTS, MAX_ROWS_PER_ROBOT, MAX_STATE};

/// Sensor readings of one robot in one tick: the rows of every sensor that produced data,
/// concatenated in ascending sensor order.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::RobotReadings")]
pub struct RobotReadings {
    /// Mask of the sensors that produced data this tick (bit k = sensor index k).
    pub sensors_with_data: u32,
    /// Number of used entries of `values`.
    pub row_count: u32,
    /// Measurement rows; entries from `row_count` on are unused.
    pub values: [f64; MAX_ROWS_PER_ROBOT],
}

impl RobotReadings {
    /// No sensor, no rows.
    pub const fn zeroed() -> Self {
        Self {
            sensors_with_data: 0,
            row_count: 0,
            values: [0.0; MAX_ROWS_PER_ROBOT],
        }
    }

    /// The used rows (clamped to the capacity, so this never panics on a hostile `row_count`).
    pub fn values(&self) -> &[f64] {
        &self.values[..clamp_len(self.row_count, MAX_ROWS_PER_ROBOT)]
    }

    /// Sets the sensor mask and copies `rows` in; fails if `rows` exceeds the capacity.
    pub fn set(&mut self, sensors_with_data: u32, rows: &[f64]) -> Result<(), InvalidMessage> {
        let row_count = copy_rows("values", rows, &mut self.values)?;
        self.sensors_with_data = sensors_with_data;
        self.row_count = row_count;
        Ok(())
    }
}

impl Default for RobotReadings {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// `WorldTick::flags` bit: the run is over.
pub const WORLD_TICK_FINAL: u32 = 1;
/// `WorldTick::flags` bit: the world published this tick after it had the base station's graph
/// of the previous tick (of start-up, for tick 0). In lockstep that graph is in force for this
/// tick, and an agent it has not reached yet waits for it: within one host the graph arrives
/// first, across hosts the graph and the tick travel separately.
pub const WORLD_TICK_GRAPH_SEEN: u32 = 2;
/// Every `WorldTick::flags` bit.
pub const WORLD_TICK_FLAGS: u32 = WORLD_TICK_FINAL | WORLD_TICK_GRAPH_SEEN;

/// One simulation tick as seen by everyone (process_sim -> all).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::WorldTick")]
pub struct WorldTick {
    /// Tick number.
    pub tick: u64,
    /// Simulated time in seconds.
    pub time_s: f64,
    /// Number of robots in the run; entries from `robot_count` on are unused.
    pub robot_count: u32,
    /// Number of drones of the monitored swarm (0 for an explicit process).
    pub drone_count: u32,
    /// `WORLD_TICK_FINAL`: the scenario's last tick has passed; receivers flush and exit.
    /// `WORLD_TICK_GRAPH_SEEN`: the graph of the previous tick was in when this one was sent.
    pub flags: u32,
    /// Pose of each robot: x, y, heading.
    pub poses: [[f64; 3]; MAX_ROBOTS],
    /// Sensor readings of each robot.
    pub readings: [RobotReadings; MAX_ROBOTS],
    /// Bit i set = robot body i is being commanded.
    pub alive: u128,
}

impl WorldTick {
    /// Tick 0, no robots.
    pub const fn zeroed() -> Self {
        Self {
            tick: 0,
            time_s: 0.0,
            robot_count: 0,
            drone_count: 0,
            flags: 0,
            poses: [[0.0; 3]; MAX_ROBOTS],
            readings: [RobotReadings::zeroed(); MAX_ROBOTS],
            alive: 0,
        }
    }
}

impl Default for WorldTick {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// Ground truth of the monitored process (process_sim -> recorder/summary only).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::WorldTruth")]
pub struct WorldTruth {
    /// Tick number.
    pub tick: u64,
    /// Simulated time in seconds.
    pub time_s: f64,
    /// Dimension of the process state; entries from `state_dim` on are unused.
    pub state_dim: u32,
    /// True process state.
    pub state: [f64; MAX_STATE],
}

impl WorldTruth {
    /// Tick 0, empty state.
    pub const fn zeroed() -> Self {
        Self {
            tick: 0,
            time_s: 0.0,
            state_dim: 0,
            state: [0.0; MAX_STATE],
        }
    }

    /// The used state entries (clamped to the capacity).
    pub fn state(&self) -> &[f64] {
        &self.state[..clamp_len(self.state_dim, MAX_STATE)]
    }

    /// Copies `state` in and sets `state_dim`; fails if it exceeds the capacity.
    pub fn set_state(&mut self, state: &[f64]) -> Result<(), InvalidMessage> {
        self.state_dim = copy_rows("state", state, &mut self.state)?;
        Ok(())
    }
}

impl Default for WorldTruth {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// Unicycle velocity command of one robot (agent -> world).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::VelocityCommand")]
pub struct VelocityCommand {
    /// Commanded robot (0-based).
    pub robot: u32,
    /// The [`WorldTick::tick`] this command answers.
    pub tick: u64,
    /// Linear velocity.
    pub v: f64,
    /// Angular velocity.
    pub omega: f64,
    /// Desired-graph epoch in force when the command was computed.
    pub epoch: u64,
}

impl VelocityCommand {
    /// All zero.
    pub const fn zeroed() -> Self {
        Self {
            robot: 0,
            tick: 0,
            v: 0.0,
            omega: 0.0,
            epoch: 0,
        }
    }
}

/// The measurement rows one agent shares with the team in one tick (agent -> agents).
/// Sent every tick, also when empty.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::SharedMeasurement")]
pub struct SharedMeasurement {
    /// Sending robot (0-based).
    pub robot: u32,
    /// Tick the rows belong to.
    pub tick: u64,
    /// Desired-graph epoch in force at the sender.
    pub epoch: u64,
    /// Mask of the sensors whose rows are included.
    pub sensors: u32,
    /// Number of used entries of `values`.
    pub row_count: u32,
    /// Rows in ascending sensor order.
    pub values: [f64; MAX_ROWS_PER_ROBOT],
}

impl SharedMeasurement {
    /// All zero.
    pub const fn zeroed() -> Self {
        Self {
            robot: 0,
            tick: 0,
            epoch: 0,
            sensors: 0,
            row_count: 0,
            values: [0.0; MAX_ROWS_PER_ROBOT],
        }
    }

    /// The used rows (clamped to the capacity).
    pub fn values(&self) -> &[f64] {
        &self.values[..clamp_len(self.row_count, MAX_ROWS_PER_ROBOT)]
    }

    /// Sets the sensor mask and copies `rows` in; fails if `rows` exceeds the capacity.
    pub fn set_rows(&mut self, sensors: u32, rows: &[f64]) -> Result<(), InvalidMessage> {
        let row_count = copy_rows("values", rows, &mut self.values)?;
        self.sensors = sensors;
        self.row_count = row_count;
        Ok(())
    }
}

impl Default for SharedMeasurement {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// A detected sensor fault (agent -> base). Retried until acknowledged by a [`FaultAck`] with
/// the same `robot` and `report_id`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::FaultReport")]
pub struct FaultReport {
    /// Reporting robot (0-based).
    pub robot: u32,
    /// Faulty sensor (0-based sensor index).
    pub sensor: u32,
    /// Tick at which the fault was detected.
    pub detected_tick: u64,
    /// Per-agent sequence number of the report.
    pub report_id: u64,
}

impl FaultReport {
    /// All zero.
    pub const fn zeroed() -> Self {
        Self {
            robot: 0,
            sensor: 0,
            detected_tick: 0,
            report_id: 0,
        }
    }
}

/// Acknowledgement of a [`FaultReport`] (base -> agents).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::FaultAck")]
pub struct FaultAck {
    /// Robot whose report is acknowledged (0-based).
    pub robot: u32,
    /// Sensor of the acknowledged report (0-based).
    pub sensor: u32,
    /// `report_id` of the acknowledged report.
    pub report_id: u64,
}

impl FaultAck {
    /// All zero.
    pub const fn zeroed() -> Self {
        Self {
            robot: 0,
            sensor: 0,
            report_id: 0,
        }
    }
}

/// The recorder's progress (recorder -> world): it has received every world tick up to and
/// including `tick`, and everything published before it. [`RecorderProgress::HELLO`] says it is
/// up and records from the next tick it sees. In lockstep the world runs at most
/// [`crate::services::RECORDER_LAG_TICKS`] ticks ahead of it, so a recorder that the scheduler
/// starves never finds its queues overrun (no sample is lost); in realtime the world never waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::RecorderProgress")]
pub struct RecorderProgress {
    /// Newest world tick received, or [`RecorderProgress::HELLO`].
    pub tick: u64,
}

impl RecorderProgress {
    /// The `tick` of a hello, before any tick is received.
    pub const HELLO: u64 = u64::MAX;

    /// All zero.
    pub const fn zeroed() -> Self {
        Self { tick: 0 }
    }
}

/// Phase of the base station's reconfiguration cycle (carried as `u32`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[repr(u32)]
pub enum Phase {
    /// Graph in force, watching for faults.
    #[default]
    Monitoring = 0,
    /// Computing a new graph.
    Planning = 1,
    /// Robots moving to assemble the new graph.
    Assembling = 2,
}

/// Outcome of a fault the base station decided (carried as `u32`). Spelled by
/// [`Verdict::name`] in every file resmon writes (`base.jsonl`, `summary.json`, recordings).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u32)]
pub enum Verdict {
    /// No fault handled yet.
    #[default]
    None = 0,
    /// The fault left the team observable; no change.
    Benign = 1,
    /// A new graph was planned.
    Reconfigured = 2,
    /// No feasible graph exists.
    Catastrophic = 3,
}

impl Verdict {
    /// Every verdict, in wire order.
    pub const ALL: [Verdict; 4] = [Verdict::None, Verdict::Benign, Verdict::Reconfigured, Verdict::Catastrophic];

    /// The verdict's name in files and on screen.
    pub const fn name(self) -> &'static str {
        match self {
            Verdict::None => "none",
            Verdict::Benign => "benign",
            Verdict::Reconfigured => "reconfigured",
            Verdict::Catastrophic => "catastrophic",
        }
    }

    /// The verdict called `name` ([`Verdict::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.name() == name)
    }
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl serde::Serialize for Verdict {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> serde::Deserialize<'de> for Verdict {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Verdict::from_name(&name).ok_or_else(|| {
            let known: Vec<&str> = Verdict::ALL.iter().map(|v| v.name()).collect();
            serde::de::Error::custom(format!("unknown verdict {name:?}: expected one of {}", known.join(", ")))
        })
    }
}

/// A `u32` that is not a value of the enum named `kind`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{value} is not a valid {kind}")]
pub struct InvalidEnumValue {
    /// Enum name.
    pub kind: &'static str,
    /// Offending value.
    pub value: u32,
}

macro_rules! u32_enum {
    ($ty:ident, $kind:literal, [$($variant:ident),+]) => {
        impl TryFrom<u32> for $ty {
            type Error = InvalidEnumValue;
            fn try_from(value: u32) -> Result<Self, Self::Error> {
                $(if value == $ty::$variant as u32 { return Ok($ty::$variant); })+
                Err(InvalidEnumValue { kind: $kind, value })
            }
        }
        impl From<$ty> for u32 {
            fn from(value: $ty) -> u32 {
                value as u32
            }
        }
    };
}

u32_enum!(Phase, "Phase", [Monitoring, Planning, Assembling]);
u32_enum!(DecisionKind, "DecisionKind", [Fault, TeamChanged, Assembled]);
u32_enum!(
    Verdict,
    "Verdict",
    [None, Benign, Reconfigured, Catastrophic]
);

/// The communication graph and resource allocation the team shall assemble (base -> everyone).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::DesiredGraph")]
pub struct DesiredGraph {
    /// Strictly increasing version of the graph.
    pub epoch: u64,
    /// Number of robots in the run.
    pub robot_count: u32,
    /// Neighbour bitsets: bit j of row i = edge i–j (symmetric, zero diagonal).
    pub adjacency: [u128; MAX_ROBOTS],
    /// Current sensor masks Γ of each robot.
    pub resources: [u32; MAX_ROBOTS],
    /// Bit i set = robot i is in the team.
    pub alive: u128,
    /// Tick at which the graph was decided.
    pub decided_tick: u64,
    /// [`Phase`] as `u32`.
    pub phase: u32,
    /// [`Verdict`] as `u32`.
    pub last_verdict: u32,
}

/// Whether a graph decided at tick `decided` ([`DesiredGraph::decided_tick`]; `u64::MAX`: at
/// start-up; `None`: no graph yet) is the one in force at tick `t` or a newer one: in lockstep the
/// base station's graph of tick t-1 is in force at tick t.
pub fn graph_covers_tick(decided: Option<u64>, t: u64) -> bool {
    match decided {
        None => false,
        Some(u64::MAX) => t == 0,
        Some(d) => d + 1 >= t,
    }
}

/// The decided tick of the newer of a graph held (`current`) and one received: a start-up graph
/// (`u64::MAX`) is older than any decided one, so a late or repeated older graph (across hosts,
/// as a bridge reconnects) never takes back a newer one.
pub fn newest_decided(current: Option<u64>, incoming: u64) -> u64 {
    match current {
        Some(c) if c != u64::MAX && (incoming == u64::MAX || incoming < c) => c,
        _ => incoming,
    }
}

impl DesiredGraph {
    /// Epoch 0, no robots, no edges, Monitoring, no verdict.
    pub const fn zeroed() -> Self {
        Self {
            epoch: 0,
            robot_count: 0,
            adjacency: [0; MAX_ROBOTS],
            resources: [0; MAX_ROBOTS],
            alive: 0,
            decided_tick: 0,
            phase: Phase::Monitoring as u32,
            last_verdict: Verdict::None as u32,
        }
    }

    /// Decoded phase.
    pub fn phase(&self) -> Result<Phase, InvalidEnumValue> {
        Phase::try_from(self.phase)
    }

    /// Decoded last verdict.
    pub fn last_verdict(&self) -> Result<Verdict, InvalidEnumValue> {
        Verdict::try_from(self.last_verdict)
    }

    /// True if the edge i–j is set in row i (false for indices out of range).
    pub fn has_edge(&self, i: usize, j: usize) -> bool {
        i < MAX_ROBOTS && j < MAX_ROBOTS && self.adjacency[i] >> j & 1 == 1
    }

    /// Sets or clears the undirected edge i–j in both rows; returns false (and changes nothing)
    /// for an index out of range or a self-loop.
    pub fn set_edge(&mut self, i: usize, j: usize, present: bool) -> bool {
        if i >= MAX_ROBOTS || j >= MAX_ROBOTS || i == j {
            return false;
        }
        if present {
            self.adjacency[i] |= 1 << j;
            self.adjacency[j] |= 1 << i;
        } else {
            self.adjacency[i] &= !(1 << j);
            self.adjacency[j] &= !(1 << i);
        }
        true
    }
}

impl Default for DesiredGraph {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// What a [`BaseDecision`] is about (carried as `u32`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum DecisionKind {
    /// A fault accepted and decided.
    Fault = 0,
    /// Robots were declared lost or came back, and the team was re-planned.
    TeamChanged = 1,
    /// The desired graph of an epoch is realised by the robots' poses.
    Assembled = 2,
}

impl DecisionKind {
    /// The kind's name, the `kind` tag of its `base.jsonl` record.
    pub const fn name(self) -> &'static str {
        match self {
            DecisionKind::Fault => "fault",
            DecisionKind::TeamChanged => "team_changed",
            DecisionKind::Assembled => "assembled",
        }
    }
}

/// One base-station decision: the content of one `base.jsonl` record, sent when the record is
/// written (base -> recorder, tools). The fields a kind does not use are zero.
/// The runtime's `BaseRecord::decision` and `BaseRecord::from_decision` convert from and to the
/// record exactly.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::BaseDecision")]
pub struct BaseDecision {
    /// Position of the record in `base.jsonl` (0-based). A restarted station sends its records
    /// again (the last one its predecessor wrote may not have gone out): readers keep one per
    /// `seq`.
    pub seq: u64,
    /// [`DecisionKind`] as `u32`.
    pub kind: u32,
    /// Number of robots in the run.
    pub robot_count: u32,
    /// Fault, team change: the epoch the decision starts. Assembly: the epoch assembled.
    pub epoch: u64,
    /// Fault: tick at which the fault was detected.
    pub detected_tick: u64,
    /// Fault, team change: tick at which the decision was taken.
    pub decided_tick: u64,
    /// Assembly: tick whose poses realise the desired graph of `epoch`.
    pub assembled_tick: u64,
    /// Fault: the faulty robot (0-based).
    pub robot: u32,
    /// Fault: the faulty sensor (0-based).
    pub sensor: u32,
    /// Fault: [`Verdict`] as `u32` (never [`Verdict::None`]); other kinds: `Verdict::None`.
    pub verdict: u32,
    /// Fault: 1 if `objective` holds the planner's objective of the decided team, else 0.
    pub has_objective: u8,
    /// Fault: the planner's objective (mean trace of the inverse one-hop Gramians).
    pub objective: f64,
    /// Fault: wall-clock planning time, milliseconds.
    pub decision_ms: f64,
    /// Fault: bit i set = robot i is not one-hop observable after the fault.
    pub lost_oho: u128,
    /// Team change: robots declared lost.
    pub lost: u128,
    /// Team change: robots back.
    pub rejoined: u128,
    /// Team change: the robots in the team after it.
    pub alive: u128,
    /// Fault, team change: edges added to the desired graph, as neighbour bitsets (symmetric,
    /// zero diagonal, like [`DesiredGraph::adjacency`]).
    pub added: [u128; MAX_ROBOTS],
    /// Fault, team change: edges removed, as `added`.
    pub removed: [u128; MAX_ROBOTS],
}

impl BaseDecision {
    /// All zero: a fault of robot 0 without verdict, which is invalid.
    pub const fn zeroed() -> Self {
        Self {
            seq: 0,
            kind: DecisionKind::Fault as u32,
            robot_count: 0,
            epoch: 0,
            detected_tick: 0,
            decided_tick: 0,
            assembled_tick: 0,
            robot: 0,
            sensor: 0,
            verdict: Verdict::None as u32,
            has_objective: 0,
            objective: 0.0,
            decision_ms: 0.0,
            lost_oho: 0,
            lost: 0,
            rejoined: 0,
            alive: 0,
            added: [0; MAX_ROBOTS],
            removed: [0; MAX_ROBOTS],
        }
    }

    /// Decoded kind.
    pub fn kind(&self) -> Result<DecisionKind, InvalidEnumValue> {
        DecisionKind::try_from(self.kind)
    }
}

impl Default for BaseDecision {
    fn default() -> Self {
        Self::zeroed()
    }
}


/// One agent's state for supervisors, recorder and peers (agent -> everyone).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("resmon::v1::AgentStatus")]
pub struct AgentStatus {
    /// Reporting robot (0-based).
    pub robot: u32,
    /// Last tick handled, or [`AgentStatus::HELLO`] before the first.
    pub tick: u64,
    /// Desired-graph epoch in force.
    pub epoch: u64,
    /// Mask of the sensors the agent considers healthy.
    pub healthy_sensors: u32,
    /// One-hop observability: 0 or 1.
    pub oho: u8,
    /// 1 if the controller's QP fell back to a slack/backup solution this tick, else 0.
    pub qp_fallback: u8,
    /// Smallest eigenvalue of the local information (observability margin).
    pub lambda_min: f64,
    /// Bit j set = a measurement from robot j arrived for this tick.
    pub neighbours_heard: u128,
    /// Number of used entries of `estimate` (0 = no estimate yet).
    pub estimate_dim: u32,
    /// State estimate.
    pub estimate: [f64; MAX_STATE],
    /// Fault reports sent but not yet acknowledged.
    pub unacked_reports: u32,
}

impl AgentStatus {
    /// The `tick` of a hello: the agent is up, before it handled a tick.
    pub const HELLO: u64 = u64::MAX;

    /// All zero.
    pub const fn zeroed() -> Self {
        Self {
            robot: 0,
            tick: 0,
            epoch: 0,
            healthy_sensors: 0,
            oho: 0,
            qp_fallback: 0,
            lambda_min: 0.0,
            neighbours_heard: 0,
            estimate_dim: 0,
            estimate: [0.0; MAX_STATE],
            unacked_reports: 0,
        }
    }

    /// The used estimate entries (clamped to the capacity).
    pub fn estimate(&self) -> &[f64] {
        &self.estimate[..clamp_len(self.estimate_dim, MAX_STATE)]
    }

    /// Copies `estimate` in and sets `estimate_dim`; fails if it exceeds the capacity.
    pub fn set_estimate(&mut self, estimate: &[f64]) -> Result<(), InvalidMessage> {
        self.estimate_dim = copy_rows("estimate", estimate, &mut self.estimate)?;
        Ok(())
    }
}

impl Default for AgentStatus {
    fn default() -> Self {
        Self::zeroed()
    }
}

fn clamp_len(len: u32, capacity: usize) -> usize {
    (len as usize).min(capacity)
}

/// Copies `rows` to the front of `dest`, zeroing the rest; returns the length as `u32`.
fn copy_rows(field: &'static str, rows: &[f64], dest: &mut [f64]) -> Result<u32, InvalidMessage> {
    if rows.len() > dest.len() {
        return Err(InvalidMessage::TooLarge {
            field: field.to_string(),
            value: rows.len() as u64,
            limit: dest.len() as u64,
        });
    }
    let (used, rest) = dest.split_at_mut(rows.len());
    used.copy_from_slice(rows);
    rest.fill(0.0);
    // rows.len() <= dest.len() <= MAX_ROWS_PER_ROBOT / MAX_STATE, far below u32::MAX.
    Ok(rows.len() as u32)
}
