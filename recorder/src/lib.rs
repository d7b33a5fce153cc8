//! The recorder of a resmon run: a process of the run's process set that subscribes to every
//! topic like any other process (validating each message, dropping and counting invalid ones)
//! and writes them all to `RUN_DIR/run.mcap` — one MCAP channel per topic, JSON messages with a
//! JSON Schema, log and publish time = simulated time (tick × dt) — so the run opens in Foxglove
//! Studio and `resmon replay` can rebuild its summary and time series elsewhere.
//!
//! It is not part of the lockstep barrier (one tick waits for the agents and the base station),
//! but it publishes how far it has received ([`ipc_types::RecorderProgress`]) and in lockstep
//! the world keeps at most [`ipc_types::RECORDER_LAG_TICKS`] ticks ahead of it: a recorder the
//! scheduler starves holds the loop back rather than have its iceoryx2 queues overrun. A
//! receiving thread copies the messages of each drain, as one batch, into a queue bounded in
//! messages, and a lower-priority thread encodes and writes; when the queue is full, or a publisher's iceoryx2 queue overflowed (realtime, or a
//! recorder behind for a whole deadline: a gap in the world's tick sequence), messages are dropped
//! and counted in `RUN_DIR/data/recorder.stats.json`.
//!
//! Layout: [`core`] (the recorder's rules, free of IO: what is captured and stamped, the counts,
//! progress, when the run ends, the closing metadata), [`json`] (the JSON form of each wire
//! message), [`schema`] (topics and JSON Schemas), [`recording`] (the MCAP writer, attachment and
//! metadata names), [`writer`] (the writer thread), [`gaps`] (lost samples).

pub mod core;
pub mod gaps;
pub mod json;
pub mod layout;
pub mod live;
pub mod recording;
pub mod scene;
pub mod schema;
pub mod writer;

pub use recording::{
    Captured, Payload, RECORDER_METADATA, RECORDING_FILE, RUN_METADATA, RecordingError,
    RecordingWriter, SCENARIO_ATTACHMENT, STATS_METADATA,
};
