//! Semantic validation of received messages against the run they belong to, and the epoch guard.

use crate::messages::{
    AgentStatus, BaseDecision, DecisionKind, DesiredGraph, FaultAck, FaultReport, Phase, RecorderProgress, RobotReadings, SharedMeasurement,
    VelocityCommand, Verdict, WorldTick, WorldTruth,
};
use crate::{MAX_ROBOTS, MAX_ROWS_PER_ROBOT, MAX_SENSORS, MAX_STATE};
pub use crate::error::InvalidMessage;

/// A [`ValidationContext`] that cannot describe a run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid validation context: {field} = {value} must be in {min}..={max}")]
pub struct ContextError {
    /// Offending parameter.
    pub field: &'static str,
    /// Its value.
    pub value: u64,
    /// Smallest allowed value.
    pub min: u64,
    /// Largest allowed value.
    pub max: u64,
}

/// Describes the run a message must fit. Invariants (checked by the constructor): robot_count in
/// 1..=MAX_ROBOTS, sensor_count in 1..=MAX_SENSORS, state_dim in 1..=MAX_STATE,
/// max_rows_per_robot in 1..=MAX_ROWS_PER_ROBOT.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ValidationContext {
    robot_count: u32,
    sensor_count: u32,
    state_dim: u32,
    max_rows_per_robot: u32,
    rows_per_sensor: Option<[u32; MAX_SENSORS]>,
}

fn check_param(field: &'static str, value: u64, min: u64, max: u64) -> Result<(), ContextError> {
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(ContextError {
            field,
            value,
            min,
            max,
        })
    }
}

impl ValidationContext {
    /// A context for a run with the given sizes.
    pub fn new(
        robot_count: u32,
        sensor_count: u32,
        state_dim: u32,
        max_rows_per_robot: u32,
    ) -> Result<Self, ContextError> {
        check_param("robot_count", robot_count.into(), 1, MAX_ROBOTS as u64)?;
        check_param("sensor_count", sensor_count.into(), 1, MAX_SENSORS as u64)?;
        check_param("state_dim", state_dim.into(), 1, MAX_STATE as u64)?;
        check_param(
            "max_rows_per_robot",
            max_rows_per_robot.into(),
            1,
            MAX_ROWS_PER_ROBOT as u64,
        )?;
        Ok(Self {
            robot_count,
            sensor_count,
            state_dim,
            max_rows_per_robot,
            rows_per_sensor: None,
        })
    }

    /// Additionally requires row counts to equal the sum of the rows of the sensors in the mask.
    /// `rows[k]` = rows produced by sensor k; needs exactly `sensor_count` entries, each in
    /// 1..=max_rows_per_robot.
    pub fn with_rows_per_sensor(mut self, rows: &[u32]) -> Result<Self, ContextError> {
        check_param(
            "rows_per_sensor.len()",
            rows.len() as u64,
            self.sensor_count.into(),
            self.sensor_count.into(),
        )?;
        let mut table = [0u32; MAX_SENSORS];
        for (slot, &r) in table.iter_mut().zip(rows) {
            check_param(
                "rows_per_sensor[k]",
                r.into(),
                1,
                self.max_rows_per_robot.into(),
            )?;
            *slot = r;
        }
        self.rows_per_sensor = Some(table);
        Ok(self)
    }

    /// Robots in the run.
    pub fn robot_count(&self) -> u32 {
        self.robot_count
    }
    /// Sensor types in the run.
    pub fn sensor_count(&self) -> u32 {
        self.sensor_count
    }
    /// Process state dimension.
    pub fn state_dim(&self) -> u32 {
        self.state_dim
    }
    /// Most measurement rows one robot can produce per tick.
    pub fn max_rows_per_robot(&self) -> u32 {
        self.max_rows_per_robot
    }
    /// Rows per sensor, if set with [`Self::with_rows_per_sensor`].
    pub fn rows_per_sensor(&self) -> Option<&[u32]> {
        self.rows_per_sensor
            .as_ref()
            .map(|t| &t[..self.sensor_count as usize])
    }

    /// Allowed row counts for a sensor mask (the mask itself must already be checked).
    fn row_range(&self, mask: u32) -> (u32, u32) {
        if mask == 0 {
            return (0, 0);
        }
        match &self.rows_per_sensor {
            Some(table) => {
                let exact = (0..MAX_SENSORS)
                    .filter(|k| mask >> k & 1 == 1)
                    .map(|k| table[k])
                    .sum();
                (exact, exact)
            }
            // Every sensor contributes at least one row.
            None => (mask.count_ones(), self.max_rows_per_robot),
        }
    }
}

/// Semantic check of a message against its run. Never panics, whatever the bytes.
pub trait Validate {
    /// `Ok` if every used field is meaningful for the run described by `ctx`.
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage>;
}

fn index_below(field: &'static str, value: u32, limit: u32) -> Result<(), InvalidMessage> {
    if value < limit {
        Ok(())
    } else {
        Err(InvalidMessage::OutOfRange {
            field: field.into(),
            value: value.into(),
            limit: limit.into(),
        })
    }
}

fn equals(field: &'static str, value: u32, expected: u32) -> Result<(), InvalidMessage> {
    if value == expected {
        Ok(())
    } else {
        Err(InvalidMessage::Mismatch {
            field: field.into(),
            value: value.into(),
            expected: expected.into(),
        })
    }
}

fn at_most(field: &'static str, value: u32, limit: u32) -> Result<(), InvalidMessage> {
    if value <= limit {
        Ok(())
    } else {
        Err(InvalidMessage::TooLarge {
            field: field.into(),
            value: value.into(),
            limit: limit.into(),
        })
    }
}

/// Bits `count..` of `mask` must be clear (`count` ≤ 128).
fn mask_within(field: &'static str, mask: u128, count: u32) -> Result<(), InvalidMessage> {
    let beyond = if count >= 128 { 0 } else { mask >> count };
    if beyond == 0 {
        Ok(())
    } else {
        Err(InvalidMessage::MaskBeyondRange {
            field: field.into(),
            mask,
            count,
        })
    }
}

fn all_finite(field: &'static str, values: &[f64]) -> Result<(), InvalidMessage> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(InvalidMessage::NonFinite {
            field: format!("{field}[{i}]"),
            value: values[i],
        }),
    }
}

fn finite(field: &'static str, value: f64) -> Result<(), InvalidMessage> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(InvalidMessage::NonFinite {
            field: field.into(),
            value,
        })
    }
}

fn flag(field: &'static str, value: u8) -> Result<(), InvalidMessage> {
    if value <= 1 {
        Ok(())
    } else {
        Err(InvalidMessage::InvalidFlag {
            field: field.into(),
            value,
        })
    }
}

fn valid_enum<E: TryFrom<u32>>(
    field: &'static str,
    kind: &'static str,
    value: u32,
) -> Result<(), InvalidMessage> {
    match E::try_from(value) {
        Ok(_) => Ok(()),
        Err(_) => Err(InvalidMessage::InvalidEnum {
            field: field.into(),
            kind,
            value,
        }),
    }
}

/// Checks a sensor mask, its row count and the used rows.
fn sensor_rows(
    ctx: &ValidationContext,
    mask_field: &'static str,
    mask: u32,
    row_count: u32,
    values: &[f64; MAX_ROWS_PER_ROBOT],
) -> Result<(), InvalidMessage> {
    mask_within(mask_field, mask.into(), ctx.sensor_count)?;
    at_most("row_count", row_count, ctx.max_rows_per_robot)?;
    let (min, max) = ctx.row_range(mask);
    if !(min..=max).contains(&row_count) {
        return Err(InvalidMessage::RowsInconsistent {
            field: "row_count".into(),
            row_count,
            mask,
            min,
            max,
        });
    }
    // row_count <= max_rows_per_robot <= MAX_ROWS_PER_ROBOT, checked above.
    all_finite("values", &values[..row_count as usize])
}

impl Validate for RobotReadings {
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        sensor_rows(
            ctx,
            "sensors_with_data",
            self.sensors_with_data,
            self.row_count,
            &self.values,
        )
    }
}

impl Validate for WorldTick {
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        let n = ctx.robot_count;
        finite("time_s", self.time_s)?;
        equals("robot_count", self.robot_count, n)?;
        at_most("drone_count", self.drone_count, (crate::MAX_STATE / 3) as u32)?;
        if self.flags & !crate::messages::WORLD_TICK_FLAGS != 0 {
            return Err(InvalidMessage::OutOfRange { field: "flags".into(), value: self.flags as u64, limit: crate::messages::WORLD_TICK_FLAGS as u64 + 1 });
        }
        let poses = self.poses[..n as usize].as_flattened();
        if let Some(at) = poses.iter().position(|v| !v.is_finite()) {
            let field = format!("poses[{}][{}]", at / 3, at % 3);
            return Err(InvalidMessage::NonFinite {
                field,
                value: poses[at],
            });
        }
        for (i, r) in self.readings[..n as usize].iter().enumerate() {
            r.validate(ctx).map_err(|e| e.within("readings", i))?;
        }
        mask_within("alive", self.alive, n)
    }
}

impl Validate for WorldTruth {
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        finite("time_s", self.time_s)?;
        equals("state_dim", self.state_dim, ctx.state_dim)?;
        all_finite("state", &self.state[..ctx.state_dim as usize])
    }
}

impl Validate for VelocityCommand {
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        index_below("robot", self.robot, ctx.robot_count)?;
        finite("v", self.v)?;
        finite("omega", self.omega)
    }
}

impl Validate for SharedMeasurement {
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        index_below("robot", self.robot, ctx.robot_count)?;
        sensor_rows(ctx, "sensors", self.sensors, self.row_count, &self.values)
    }
}

impl Validate for FaultReport {
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        index_below("robot", self.robot, ctx.robot_count)?;
        index_below("sensor", self.sensor, ctx.sensor_count)
    }
}

impl Validate for FaultAck {
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        index_below("robot", self.robot, ctx.robot_count)?;
        index_below("sensor", self.sensor, ctx.sensor_count)
    }
}

/// Any tick is well-formed; whether it is plausible (not ahead of the world) only the world
/// knows, and it checks (`process_sim::recorder_gate`).
impl Validate for RecorderProgress {
    fn validate(&self, _ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        Ok(())
    }
}

impl Validate for DesiredGraph {
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        let n = ctx.robot_count;
        equals("robot_count", self.robot_count, n)?;
        validate_adjacency(&self.adjacency, n)?;
        for (i, &gamma) in self.resources.iter().enumerate() {
            // Robots beyond the team hold no resources.
            let count = if (i as u32) < n { ctx.sensor_count } else { 0 };
            mask_within("resources", gamma.into(), count).map_err(|e| e.within_index(i))?;
        }
        mask_within("alive", self.alive, n)?;
        valid_enum::<Phase>("phase", "Phase", self.phase)?;
        valid_enum::<Verdict>("last_verdict", "Verdict", self.last_verdict)
    }
}

/// Symmetric, zero diagonal, no bits at or beyond `n`, rows from `n` on empty.
pub fn validate_adjacency(adjacency: &[u128; MAX_ROBOTS], n: u32) -> Result<(), InvalidMessage> {
    neighbour_bitsets("adjacency", adjacency, n)
}

/// [`validate_adjacency`] of the field `field`.
fn neighbour_bitsets(field: &'static str, adjacency: &[u128; MAX_ROBOTS], n: u32) -> Result<(), InvalidMessage> {
    for (i, &row) in adjacency.iter().enumerate() {
        let count = if (i as u32) < n { n } else { 0 };
        mask_within(field, row, count).map_err(|e| e.within_index(i))?;
        if row >> i & 1 == 1 {
            return Err(InvalidMessage::SelfLoop {
                field: format!("{field}[{i}]"),
                robot: i as u32,
            });
        }
        let mut rest = row;
        while rest != 0 {
            let j = rest.trailing_zeros() as usize;
            rest &= rest - 1;
            if adjacency[j] >> i & 1 == 0 {
                return Err(InvalidMessage::Asymmetric {
                    field: field.into(),
                    from: i as u32,
                    to: j as u32,
                });
            }
        }
    }
    Ok(())
}

/// Every field a decision's kind uses is meaningful, every other is zero (so that the message
/// and its `base.jsonl` record convert into each other exactly).
impl Validate for BaseDecision {
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        let n = ctx.robot_count;
        equals("robot_count", self.robot_count, n)?;
        let kind = DecisionKind::try_from(self.kind).map_err(|e| InvalidMessage::InvalidEnum { field: "kind".into(), kind: e.kind, value: e.value })?;
        let zero = |field: &'static str, is_zero: bool| if is_zero { Ok(()) } else { Err(InvalidMessage::Unused { field: field.into(), kind: kind.name() }) };
        if kind == DecisionKind::Fault {
            index_below("robot", self.robot, n)?;
            index_below("sensor", self.sensor, ctx.sensor_count)?;
            valid_enum::<Verdict>("verdict", "Verdict", self.verdict)?;
            if self.verdict == Verdict::None as u32 {
                // A decided fault has an outcome; `None` only says "no fault yet" in a graph.
                return Err(InvalidMessage::InvalidEnum { field: "verdict".into(), kind: "Verdict of a fault", value: self.verdict });
            }
            flag("has_objective", self.has_objective)?;
            if self.has_objective == 1 {
                finite("objective", self.objective)?;
            } else {
                zero("objective", self.objective.to_bits() == 0)?;
            }
            finite("decision_ms", self.decision_ms)?;
            mask_within("lost_oho", self.lost_oho, n)?;
        } else {
            zero("detected_tick", self.detected_tick == 0)?;
            zero("robot", self.robot == 0)?;
            zero("sensor", self.sensor == 0)?;
            zero("verdict", self.verdict == Verdict::None as u32)?;
            zero("has_objective", self.has_objective == 0)?;
            zero("objective", self.objective.to_bits() == 0)?;
            zero("decision_ms", self.decision_ms.to_bits() == 0)?;
            zero("lost_oho", self.lost_oho == 0)?;
        }
        if kind == DecisionKind::TeamChanged {
            mask_within("lost", self.lost, n)?;
            mask_within("rejoined", self.rejoined, n)?;
            mask_within("alive", self.alive, n)?;
        } else {
            zero("lost", self.lost == 0)?;
            zero("rejoined", self.rejoined == 0)?;
            zero("alive", self.alive == 0)?;
        }
        if kind == DecisionKind::Assembled {
            zero("decided_tick", self.decided_tick == 0)?;
            zero("added", self.added.iter().all(|&r| r == 0))?;
            zero("removed", self.removed.iter().all(|&r| r == 0))?;
        } else {
            zero("assembled_tick", self.assembled_tick == 0)?;
            neighbour_bitsets("added", &self.added, n)?;
            neighbour_bitsets("removed", &self.removed, n)?;
        }
        Ok(())
    }
}

impl Validate for AgentStatus {
    fn validate(&self, ctx: &ValidationContext) -> Result<(), InvalidMessage> {
        index_below("robot", self.robot, ctx.robot_count)?;
        mask_within(
            "healthy_sensors",
            self.healthy_sensors.into(),
            ctx.sensor_count,
        )?;
        flag("oho", self.oho)?;
        flag("qp_fallback", self.qp_fallback)?;
        finite("lambda_min", self.lambda_min)?;
        mask_within("neighbours_heard", self.neighbours_heard, ctx.robot_count)?;
        at_most("estimate_dim", self.estimate_dim, ctx.state_dim)?;
        all_finite("estimate", &self.estimate[..self.estimate_dim as usize])
    }
}

/// An epoch the [`EpochGuard`] refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum StaleEpoch {
    /// Older than the newest accepted epoch.
    #[error("epoch {received} is older than the newest accepted epoch {latest}")]
    Older { received: u64, latest: u64 },
    /// Equal to the newest accepted epoch.
    #[error("epoch {received} was already accepted")]
    Repeated { received: u64 },
}

/// Accepts only strictly increasing epochs (e.g. of [`DesiredGraph`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EpochGuard {
    latest: Option<u64>,
}

impl EpochGuard {
    /// A guard that has accepted nothing yet (any first epoch is accepted).
    pub fn new() -> Self {
        Self::default()
    }

    /// Newest accepted epoch.
    pub fn latest(&self) -> Option<u64> {
        self.latest
    }

    /// Whether `epoch` would be accepted, without recording it.
    pub fn check(&self, epoch: u64) -> Result<(), StaleEpoch> {
        match self.latest {
            Some(latest) if epoch < latest => Err(StaleEpoch::Older {
                received: epoch,
                latest,
            }),
            Some(latest) if epoch == latest => Err(StaleEpoch::Repeated { received: epoch }),
            _ => Ok(()),
        }
    }

    /// Accepts and records `epoch` if it is newer than every accepted one.
    pub fn accept(&mut self, epoch: u64) -> Result<(), StaleEpoch> {
        self.check(epoch)?;
        self.latest = Some(epoch);
        Ok(())
    }
}
