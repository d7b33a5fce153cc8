//! The wire: every message that crosses a resmon process boundary, the names of the services that
//! carry them (under a per-run prefix) and the iceoryx2 configuration each process uses. Plain
//! data: the transport, the process shell and the record files are the `runtime` crate's.
//!
//! Payloads are `#[repr(C)]`, `ZeroCopySend`, fixed capacity, and carry a versioned type name so
//! that an incompatible binary is refused rather than misread. Each type has a validation
//! function; receivers drop and count invalid messages instead of panicking.
//!
//! Layout: [`messages`] (payloads), [`error`] ([`InvalidMessage`]), [`validate`] (semantic checks,
//! [`EpochGuard`]), [`services`] (names, QoS, config).

pub mod error;
pub mod messages;
pub mod services;
pub mod validate;

#[cfg(test)]
mod validate_tests;

// The wire's capacities are the model's limits, which scenarios are validated against.
pub use capacities::{MAX_ROBOTS, MAX_ROWS_PER_ROBOT, MAX_SENSOR_TYPES as MAX_SENSORS, MAX_STATE_DIM as MAX_STATE};
/// Wire protocol version; part of every payload type name (`resmon::v1::…`).
pub const PROTOCOL_VERSION: u32 = 1;

pub use messages::{
    AgentStatus, BaseDecision, DecisionKind, DesiredGraph, FaultAck, FaultReport, InvalidEnumValue, Phase, RecorderProgress, RobotReadings,
    SharedMeasurement, VelocityCommand, Verdict, WORLD_TICK_FINAL, WORLD_TICK_FLAGS, WORLD_TICK_GRAPH_SEEN, WorldTick, WorldTruth, graph_covers_tick, newest_decided,
};
pub use services::{
    Channel, ConfigError, DECISION_HISTORY, EventQos, FAULT_REPORT_HISTORY, MAX_RUN_PREFIX_LEN, Message, PerSenderMessage, PrefixError, PubSubQos,
    QosProfile, RECORDER_LAG_TICKS, UnknownQosProfile, ServiceNames, bridged_backlog, bridged_event_qos, bridged_pubsub_qos, event_qos, iceoryx2_bridge_config,
    iceoryx2_config, iceoryx2_file_prefix, pubsub_qos,
    validate_run_prefix,
};
pub use validate::{
    ContextError, EpochGuard, InvalidMessage, StaleEpoch, Validate, ValidationContext,
    validate_adjacency,
};
