//! Writing `run.mcap`: one channel per topic with its JSON Schema, messages stamped with
//! simulated time, the scenario as an attachment and the run's facts and process counters as
//! metadata records, so that `resmon replay` needs nothing but the file.

use crate::json::*;
use crate::scene::{SceneChannel, SceneMessage};
use crate::schema::{recorded_channels, schema, schema_name, topic};
use ipc_types::Channel;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// The recording's file name in the run directory.
pub const RECORDING_FILE: &str = "run.mcap";
/// Name of the attachment holding the run's scenario (TOML).
pub const SCENARIO_ATTACHMENT: &str = "scenario.toml";
/// Metadata record with the run's facts (scenario name, robots, ticks, time step, mode, prefix).
pub const RUN_METADATA: &str = "resmon.run";
/// Metadata record with every process's `ProcessStats` as JSON, keyed by process name.
pub const STATS_METADATA: &str = "resmon.process_stats";
/// Metadata record with the recorder's own per-topic counts and the gaps it saw.
pub const RECORDER_METADATA: &str = "resmon.recorder";
/// The MCAP profile written in the header.
pub const PROFILE: &str = "resmon";

/// One received message in its JSON form.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    WorldTick(WorldTickJson),
    WorldTruth(WorldTruthJson),
    Command(VelocityCommandJson),
    Measurement(SharedMeasurementJson),
    Status(AgentStatusJson),
    FaultReport(FaultReportJson),
    FaultAck(FaultAckJson),
    DesiredGraph(DesiredGraphJson),
    Decision(DecisionJson),
}

impl Payload {
    /// The channel the message came on.
    pub fn channel(&self) -> Channel {
        match self {
            Payload::WorldTick(_) => Channel::WorldTick,
            Payload::WorldTruth(_) => Channel::WorldTruth,
            Payload::Command(_) => Channel::AgentCommand,
            Payload::Measurement(_) => Channel::AgentMeasurement,
            Payload::Status(_) => Channel::AgentStatus,
            Payload::FaultReport(_) => Channel::FaultReport,
            Payload::FaultAck(_) => Channel::FaultAck,
            Payload::DesiredGraph(_) => Channel::DesiredGraph,
            Payload::Decision(_) => Channel::BaseDecision,
        }
    }

    /// The tick the message itself names for its simulated time: 0 for "before tick 0" (a hello,
    /// the initial graph); `None` for fault reports and acks, which carry no time of sending.
    pub fn own_tick(&self) -> Option<u64> {
        match self {
            Payload::WorldTick(m) => Some(m.tick),
            Payload::WorldTruth(m) => Some(m.tick),
            Payload::Command(m) => Some(m.tick),
            Payload::Measurement(m) => Some(m.tick),
            Payload::Status(m) => Some(m.tick.unwrap_or(0)),
            Payload::DesiredGraph(m) => Some(m.decided_tick.unwrap_or(0)),
            Payload::Decision(m) => Some(m.tick()),
            Payload::FaultReport(_) | Payload::FaultAck(_) => None,
        }
    }

    fn to_json(&self) -> serde_json::Result<Vec<u8>> {
        match self {
            Payload::WorldTick(m) => serde_json::to_vec(m),
            Payload::WorldTruth(m) => serde_json::to_vec(m),
            Payload::Command(m) => serde_json::to_vec(m),
            Payload::Measurement(m) => serde_json::to_vec(m),
            Payload::Status(m) => serde_json::to_vec(m),
            Payload::FaultReport(m) => serde_json::to_vec(m),
            Payload::FaultAck(m) => serde_json::to_vec(m),
            Payload::DesiredGraph(m) => serde_json::to_vec(m),
            Payload::Decision(m) => serde_json::to_vec(m),
        }
    }
}

/// A message with the tick that stamps it.
#[derive(Debug, Clone, PartialEq)]
pub struct Captured {
    pub payload: Payload,
    /// Its simulated time in ticks: the message's own tick, or for reports and acks the newest
    /// world tick the recorder had seen when it received them.
    pub tick: u64,
}

impl Captured {
    /// Stamps `payload` with its own tick, or `current_tick` when it names none.
    pub fn new(payload: Payload, current_tick: u64) -> Self {
        let tick = payload.own_tick().unwrap_or(current_tick);
        Self { payload, tick }
    }
}

/// A failure while writing the recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("cannot encode a {topic} message as JSON: {source}")]
    Json { topic: String, source: serde_json::Error },
    #[error("time step {0} s is not a positive finite number")]
    TimeStep(f64),
    #[error("scene message on channel {0}, which the recording never added")]
    UnknownSceneChannel(usize),
}

/// Simulated time of `tick` in nanoseconds: tick × dt.
pub fn tick_time_ns(tick: u64, time_step_s: f64) -> u64 {
    // f64 → u64 saturates; ticks of a run are far below where the product loses whole ns.
    (tick as f64 * time_step_s * 1e9).round() as u64
}

/// An open recording.
pub struct RecordingWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    time_step_s: f64,
    channel_ids: [u16; Channel::ALL.len()],
    written: [u64; Channel::ALL.len()],
    /// The scene's channels, by [`SceneMessage::channel`], and messages written on each.
    scene_ids: Vec<u16>,
    scene_written: Vec<u64>,
}

fn index(channel: Channel) -> usize {
    Channel::ALL.iter().position(|c| *c == channel).unwrap_or(0)
}

impl<W: Write + Seek> RecordingWriter<W> {
    /// Starts a recording on `out`: header, one schema and one channel per topic.
    pub fn create(out: W, time_step_s: f64) -> Result<Self, RecordingError> {
        if !(time_step_s.is_finite() && time_step_s > 0.0) {
            return Err(RecordingError::TimeStep(time_step_s));
        }
        // Single-threaded compression at zstd's fastest level: the recorder must leave the cores to
        // the control loop (level 1 took a fifth less of the recorder's CPU than the default 3 in
        // a 9-robot lockstep run, for files 1.4 % smaller: its messages repeat within a chunk).
        let options = mcap::WriteOptions::new().profile(PROFILE).compression(Some(mcap::Compression::Zstd)).compression_level(1).compression_threads(0);
        let mut mcap = options.create(out)?;
        let mut channel_ids = [0u16; Channel::ALL.len()];
        for channel in recorded_channels() {
            let text = serde_json::to_vec(&schema(channel)).map_err(|source| RecordingError::Json { topic: topic(channel), source })?;
            let schema_id = mcap.add_schema(schema_name(channel), "jsonschema", &text)?;
            channel_ids[index(channel)] = mcap.add_channel(schema_id, &topic(channel), "json", &BTreeMap::new())?;
        }
        Ok(Self { mcap, time_step_s, channel_ids, written: [0; Channel::ALL.len()], scene_ids: vec![], scene_written: vec![] })
    }

    /// Adds the scene's channels (see [`crate::scene`]), in the order its messages index them.
    pub fn add_scene_channels(&mut self, channels: &[SceneChannel]) -> Result<(), RecordingError> {
        for c in channels {
            let schema_id = self.mcap.add_schema(&c.schema.name, &c.schema.encoding, &c.schema.data)?;
            self.scene_ids.push(self.mcap.add_channel(schema_id, &c.topic, c.message_encoding, &c.metadata)?);
            self.scene_written.push(0);
        }
        Ok(())
    }

    /// Writes one scene message at its simulated time.
    pub fn write_scene(&mut self, m: &SceneMessage) -> Result<(), RecordingError> {
        let (Some(&channel_id), Some(written)) = (self.scene_ids.get(m.channel), self.scene_written.get_mut(m.channel)) else {
            return Err(RecordingError::UnknownSceneChannel(m.channel));
        };
        let time = tick_time_ns(m.tick, self.time_step_s);
        let header = mcap::records::MessageHeader { channel_id, sequence: *written as u32, log_time: time, publish_time: time };
        self.mcap.write_to_known_channel(&header, &m.data)?;
        *written += 1;
        Ok(())
    }

    /// Attaches the run's scenario TOML.
    pub fn attach_scenario(&mut self, toml: &str) -> Result<(), RecordingError> {
        self.mcap.attach(&mcap::Attachment { log_time: 0, create_time: 0, name: SCENARIO_ATTACHMENT.into(), media_type: "application/toml".into(), data: Cow::Borrowed(toml.as_bytes()) })?;
        Ok(())
    }

    /// Writes a metadata record.
    pub fn write_metadata(&mut self, name: &str, entries: BTreeMap<String, String>) -> Result<(), RecordingError> {
        self.mcap.write_metadata(&mcap::records::Metadata { name: name.into(), metadata: entries })?;
        Ok(())
    }

    /// Writes one message; log and publish time are its simulated time.
    pub fn write(&mut self, c: &Captured) -> Result<(), RecordingError> {
        let channel = c.payload.channel();
        let data = c.payload.to_json().map_err(|source| RecordingError::Json { topic: topic(channel), source })?;
        let i = index(channel);
        let time = tick_time_ns(c.tick, self.time_step_s);
        // MCAP sequence numbers are u32 and may wrap.
        let header = mcap::records::MessageHeader { channel_id: self.channel_ids[i], sequence: self.written[i] as u32, log_time: time, publish_time: time };
        self.mcap.write_to_known_channel(&header, &data)?;
        self.written[i] += 1;
        Ok(())
    }

    /// Messages written per channel so far.
    pub fn written(&self, channel: Channel) -> u64 {
        self.written[index(channel)]
    }

    /// Writes buffered chunks out, so a reader sees everything up to here.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.mcap.flush()?;
        Ok(())
    }

    /// Writes the summary section and the footer; returns the output.
    pub fn finish(mut self) -> Result<W, RecordingError> {
        self.mcap.finish()?;
        Ok(self.mcap.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    #[test]
    fn a_recording_reads_back_with_schemas_times_attachment_and_metadata() {
        let mut w = RecordingWriter::create(Cursor::new(Vec::new()), 1.0 / 30.0).unwrap();
        w.attach_scenario("[team]\nticks = 3\n").unwrap();
        w.write_metadata(RUN_METADATA, BTreeMap::from([("ticks".to_string(), "3".to_string())])).unwrap();
        let truth = WorldTruthJson { tick: 30, time_s: 1.0, state: vec![0.5] };
        w.write(&Captured::new(Payload::WorldTruth(truth.clone()), 0)).unwrap();
        let ack = FaultAckJson { robot: 2, sensor: 1, report_id: 4 };
        w.write(&Captured::new(Payload::FaultAck(ack.clone()), 45)).unwrap();
        assert_eq!((w.written(Channel::WorldTruth), w.written(Channel::FaultAck), w.written(Channel::WorldTick)), (1, 1, 0));
        let bytes = w.finish().unwrap().into_inner();

        let summary = mcap::Summary::read(&bytes).unwrap().expect("summary section written");
        assert_eq!(summary.channels.len(), 9);
        for ch in summary.channels.values() {
            let s = ch.schema.as_ref().expect("every channel has a schema");
            assert_eq!((s.encoding.as_str(), ch.message_encoding.as_str()), ("jsonschema", "json"));
            let channel = crate::schema::channel_of_topic(&ch.topic).expect("a resmon topic");
            assert_eq!(s.name, schema_name(channel));
            let parsed: serde_json::Value = serde_json::from_slice(&s.data).unwrap();
            assert_eq!(parsed, schema(channel));
        }
        let messages: Vec<mcap::Message> = mcap::MessageStream::new(&bytes).unwrap().collect::<Result<_, _>>().unwrap();
        assert_eq!(messages.len(), 2);
        assert_eq!(messages[0].channel.topic, "/world/truth");
        assert_eq!(messages[0].log_time, 1_000_000_000);
        assert_eq!(serde_json::from_slice::<WorldTruthJson>(&messages[0].data).unwrap(), truth);
        assert_eq!(messages[1].log_time, 1_500_000_000, "an ack is stamped with the current tick");
        assert_eq!(serde_json::from_slice::<FaultAckJson>(&messages[1].data).unwrap(), ack);
        assert_eq!(summary.attachment_indexes.len(), 1);
        let att = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).unwrap();
        assert_eq!((att.name.as_str(), &att.data[..]), (SCENARIO_ATTACHMENT, &b"[team]\nticks = 3\n"[..]));
        let meta = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
        assert_eq!(meta.name, RUN_METADATA);
        assert_eq!(meta.metadata["ticks"], "3");
    }

    #[test]
    fn hellos_and_the_initial_graph_are_stamped_at_time_zero() {
        let hello = AgentStatusJson { robot: 1, tick: None, epoch: 0, healthy_sensors: vec![], oho: false, qp_fallback: false, lambda_min: 0.0, neighbours_heard: vec![], estimate: vec![], unacked_reports: 0 };
        assert_eq!(Captured::new(Payload::Status(hello), 99).tick, 0);
        let report = FaultReportJson { robot: 1, sensor: 2, detected_tick: 150, report_id: 1 };
        assert_eq!(Captured::new(Payload::FaultReport(report), 152).tick, 152);
        assert_eq!(tick_time_ns(3, 0.5), 1_500_000_000);
        assert!(matches!(RecordingWriter::create(Cursor::new(Vec::new()), 0.0), Err(RecordingError::TimeStep(_))));
    }
}
