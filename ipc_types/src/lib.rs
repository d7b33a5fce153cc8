//! Every message that crosses a resmon process boundary, the names of the services that carry
//! them (under a per-run prefix) and the iceoryx2 configuration each process uses.
//!
//! Payloads are `#[repr(C)]`, `ZeroCopySend`, fixed capacity, and carry a versioned type name so
//! that an incompatible binary is refused rather than misread. Each type has a validation
//! function; receivers drop and count invalid messages instead of panicking.
//!
//! Layout: [`messages`] (payloads), [`validate`] (semantic checks, [`EpochGuard`]), [`services`]
//! (names, QoS, config), [`transport`] ([`Outbox`]/[`Inbox`], node creation, cleanup).

pub mod messages;
pub mod services;
pub mod transport;
pub mod records;
pub mod runtime;
pub mod validate;

#[cfg(test)]
mod validate_tests;

// The wire's capacities are the model's limits, which scenarios are validated against: most
// robots (masks are `u128`), sensor types (a `u32` mask), state dimension, rows per robot.
pub use team_model::graph::MAX_ROBOTS;
pub use team_model::scenario::{MAX_ROWS_PER_ROBOT, MAX_STATE_DIM as MAX_STATE};
pub use team_model::sensors::MAX_SENSOR_TYPES as MAX_SENSORS;
/// Wire protocol version; part of every payload type name (`resmon::v1::…`).
pub const PROTOCOL_VERSION: u32 = 1;

pub use messages::{
    AgentStatus, BaseDecision, DecisionKind, DesiredGraph, FaultAck, FaultReport, InvalidEnumValue, Phase, RecorderProgress, RobotReadings,
    SharedMeasurement, VelocityCommand, Verdict, WORLD_TICK_FINAL, WORLD_TICK_FLAGS, WORLD_TICK_GRAPH_SEEN, WorldTick, WorldTruth, graph_covers_tick,
};
pub use services::{
    Channel, ConfigError, DECISION_HISTORY, EventQos, FAULT_REPORT_HISTORY, MAX_RUN_PREFIX_LEN, Message, PerSenderMessage, PrefixError, PubSubQos,
    QosProfile, RECORDER_LAG_TICKS, ServiceNames, bridged_backlog, bridged_event_qos, bridged_pubsub_qos, event_qos, iceoryx2_bridge_config,
    iceoryx2_config, iceoryx2_file_prefix, pubsub_qos,
    validate_run_prefix,
};
pub use transport::{
    CleanupReport, Doorbell, EventService, Inbox, InboxStats, IpcError, Outbox, PubSubService, SenderInboxes,
    cleanup_stale_resources, create_node, open_event, open_publish_subscribe,
};
pub use validate::{
    ContextError, EpochGuard, InvalidMessage, StaleEpoch, Validate, ValidationContext,
    validate_adjacency,
};
