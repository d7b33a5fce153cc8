//! The recorder's rules, free of IO: what each received message becomes in the recording and
//! which tick stamps it, the samples counted as lost, when progress goes out to the world, when
//! the run is over, and the metadata the recording ends with. The `recorder` process hands it the
//! messages it receives and the time, waits until [`RecorderCore::poll_timeout`] or
//! [`RecorderCore::wait_over`], queues each [`RecorderCore::poll_capture`] for the writer and
//! carries out each [`Output`].

use crate::gaps::StreamGaps;
use crate::json::*;
use crate::schema::topic;
use crate::{Captured, Payload};
use runtime::records::{BASE_STATION_PROCESS, ProcessStats, RECORDER_PROCESS, WORLD_PROCESS, agent_process};
use runtime::shell::Mode;
use runtime::wait::{STARTUP_REPEAT, WaitCounts};
use ipc_types::{AgentStatus, BaseDecision, Channel, DesiredGraph, FaultAck, FaultReport, RecorderProgress, SharedMeasurement, ValidationContext, VelocityCommand, WORLD_TICK_FINAL, WorldTick, WorldTruth};
use runtime::InboxStats;
use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};
use team_model::Scenario;
use tracing::warn;

#[cfg(test)]
mod tests;

/// How long to wait for the next tick before looking again (the heartbeat is touched meanwhile).
pub const IDLE_WAIT: Duration = Duration::from_millis(500);

/// What the core needs of the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecorderConfig {
    pub robots: usize,
    pub ctx: ValidationContext,
    /// After the final tick: how long to wait for the other processes' stats files.
    pub stats_wait: Duration,
}

/// `--stats-wait-s`: a non-negative number of seconds a `Duration` holds.
pub fn stats_wait(seconds: f64) -> Result<Duration, String> {
    Duration::try_from_secs_f64(seconds).map_err(|_| format!("--stats-wait-s must be a non-negative number, got {seconds}"))
}

/// `--queue-capacity`: at least one message may wait for the writer.
pub fn queue_capacity(messages: usize) -> Result<usize, String> {
    if messages == 0 { Err("--queue-capacity must be at least 1".into()) } else { Ok(messages) }
}

/// Something the process is to do, in the order given.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Output {
    /// Publish `RecorderProgress { tick }`, waking the world's listener only if `wake`.
    Progress { tick: u64, wake: bool },
}

/// Why the writer's queue refused a capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    QueueFull,
    WriterGone,
}

/// What the process waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waiting {
    /// The next world tick.
    Ticks,
    /// After the final tick (or a signal): the stats files of [`RecorderCore::stats_missing`].
    Stats,
    /// Nothing: receive once more, then finish the recording.
    Finished,
}

enum Phase {
    Ticks { until: Instant },
    Stats { until: Instant },
    Finished,
}

/// The recording's closing records and the recorder's own counters.
#[derive(Debug, Clone, PartialEq)]
pub struct Ending {
    /// The recorder's stats file.
    pub stats: ProcessStats,
    /// [`crate::STATS_METADATA`]: every process's counters as compact JSON, by process name.
    pub process_stats: BTreeMap<String, String>,
    /// [`crate::RECORDER_METADATA`].
    pub recorder: BTreeMap<String, String>,
}

/// The recorder between its messages: see the module documentation.
pub struct RecorderCore {
    config: RecorderConfig,
    /// Newest world tick received: it stamps reports and acks, which carry no time.
    current_tick: u64,
    ticks_this_wait: usize,
    seen_a_tick: bool,
    world_final: bool,
    queue_full: u64,
    writer_gone: u64,
    /// The world's tick and truth streams: consecutive from tick 0, so any gap is a loss.
    world_gaps: StreamGaps<&'static str>,
    /// Per topic and robot: a gap is a loss or a tick the agent did not answer (restart).
    agent_gaps: StreamGaps<(&'static str, usize)>,
    /// The processes whose stats files the recording embeds, and those read so far.
    expected: Vec<String>,
    others: BTreeMap<String, String>,
    phase: Phase,
    captures: VecDeque<Captured>,
    outputs: VecDeque<Output>,
}

impl RecorderCore {
    /// Starts at `now`; the first output is the hello.
    pub fn new(config: RecorderConfig, now: Instant) -> Self {
        let expected = [WORLD_PROCESS, BASE_STATION_PROCESS].map(String::from).into_iter().chain((1..=config.robots).map(agent_process)).collect();
        Self {
            config,
            current_tick: 0,
            ticks_this_wait: 0,
            seen_a_tick: false,
            world_final: false,
            queue_full: 0,
            writer_gone: 0,
            world_gaps: StreamGaps::new(),
            agent_gaps: StreamGaps::new(),
            expected,
            others: BTreeMap::new(),
            phase: Phase::Ticks { until: now + STARTUP_REPEAT },
            captures: VecDeque::new(),
            outputs: VecDeque::from([Output::Progress { tick: RecorderProgress::HELLO, wake: true }]),
        }
    }

    pub fn poll_output(&mut self) -> Option<Output> {
        self.outputs.pop_front()
    }

    /// The next message for the writer, in the order received.
    pub fn poll_capture(&mut self) -> Option<Captured> {
        self.captures.pop_front()
    }

    /// The end of the current wait; `None` once finished.
    pub fn poll_timeout(&self) -> Option<Instant> {
        match self.phase {
            Phase::Ticks { until } | Phase::Stats { until } => Some(until),
            Phase::Finished => None,
        }
    }

    pub fn waiting_for(&self) -> Waiting {
        match self.phase {
            Phase::Ticks { .. } => Waiting::Ticks,
            Phase::Stats { .. } => Waiting::Stats,
            Phase::Finished => Waiting::Finished,
        }
    }

    /// Whether the current wait may end before its timeout: a world tick arrived, or every
    /// stats file is in.
    pub fn wait_over(&self) -> bool {
        match self.phase {
            Phase::Ticks { .. } => self.ticks_this_wait > 0 || self.world_final,
            Phase::Stats { .. } => self.others.len() == self.expected.len(),
            Phase::Finished => true,
        }
    }

    /// The current wait ended, [`Self::wait_over`] or at its timeout. Progress goes out for the
    /// ticks received; before the first one the hello goes out again, for a world (or a bridge
    /// to it) that came up after it.
    pub fn handle_wait_end(&mut self, now: Instant) {
        let ticks = std::mem::take(&mut self.ticks_this_wait);
        match self.phase {
            Phase::Ticks { .. } => {
                self.seen_a_tick |= ticks > 0;
                if !self.seen_a_tick {
                    self.outputs.push_back(Output::Progress { tick: RecorderProgress::HELLO, wake: false });
                } else if ticks > 0 {
                    // Keeping up, it received one tick, and the world, at most one tick further,
                    // needs no wake-up (RECORDER_LAG_TICKS >= 2). Having fallen behind, it may be
                    // waited for.
                    self.outputs.push_back(Output::Progress { tick: self.current_tick, wake: ticks > 1 });
                }
                // The other processes write their stats when they exit, right after the final
                // tick and their last messages, which are still received meanwhile.
                self.phase = if self.world_final {
                    Phase::Stats { until: now + self.config.stats_wait }
                } else {
                    Phase::Ticks { until: now + if self.seen_a_tick { IDLE_WAIT } else { STARTUP_REPEAT } }
                };
            }
            Phase::Stats { .. } => self.end_stats_wait(),
            Phase::Finished => {}
        }
    }

    /// SIGTERM or SIGINT: take the stats files already there, then finish.
    pub fn handle_signal(&mut self, now: Instant) {
        self.ticks_this_wait = 0;
        match self.phase {
            Phase::Ticks { .. } => self.phase = Phase::Stats { until: now },
            Phase::Stats { .. } => self.end_stats_wait(),
            Phase::Finished => {}
        }
    }

    fn end_stats_wait(&mut self) {
        let missing = self.stats_missing();
        if !missing.is_empty() {
            warn!("no stats from {missing:?}: the recording's counters leave them out");
        }
        self.phase = Phase::Finished;
    }

    /// The processes whose stats files to look for now (none before the stats wait).
    pub fn stats_missing(&self) -> Vec<String> {
        match self.phase {
            Phase::Ticks { .. } => Vec::new(),
            _ => self.expected.iter().filter(|n| !self.others.contains_key(*n)).cloned().collect(),
        }
    }

    /// The text of `name`'s stats file: taken once it parses (a file being written does not
    /// yet). Returns whether it was taken.
    pub fn handle_stats_file(&mut self, name: &str, text: &str) -> bool {
        if !self.expected.iter().any(|n| n == name) || self.others.contains_key(name) {
            return false;
        }
        let Some(compact) = serde_json::from_str::<ProcessStats>(text).ok().and_then(|p| serde_json::to_string(&p).ok()) else {
            return false;
        };
        self.others.insert(name.to_string(), compact);
        true
    }

    /// The writer's queue refused the last capture: the sample is lost, and counted.
    pub fn handle_refused(&mut self, why: Refused) {
        match why {
            Refused::QueueFull => self.queue_full += 1,
            Refused::WriterGone => self.writer_gone += 1,
        }
    }

    fn capture(&mut self, payload: Payload) {
        self.captures.push_back(Captured::new(payload, self.current_tick));
    }

    pub fn handle_world_tick(&mut self, m: &WorldTick) {
        self.world_final |= m.flags & WORLD_TICK_FINAL != 0;
        self.world_gaps.see("world/tick", m.tick, true);
        self.current_tick = self.current_tick.max(m.tick);
        self.ticks_this_wait += 1;
        self.capture(Payload::WorldTick(m.into()));
    }

    pub fn handle_world_truth(&mut self, m: &WorldTruth) {
        self.world_gaps.see("world/truth", m.tick, true);
        self.capture(Payload::WorldTruth(m.into()));
    }

    pub fn handle_desired_graph(&mut self, m: &DesiredGraph) {
        self.capture(Payload::DesiredGraph(m.into()));
    }

    /// A decision that does not convert is skipped (it was validated on receipt, so none is).
    pub fn handle_decision(&mut self, m: &BaseDecision) {
        if let Ok(d) = DecisionJson::new(m, &self.config.ctx) {
            self.capture(Payload::Decision(d));
        }
    }

    pub fn handle_fault_report(&mut self, m: &FaultReport) {
        self.capture(Payload::FaultReport(m.into()));
    }

    pub fn handle_fault_ack(&mut self, m: &FaultAck) {
        self.capture(Payload::FaultAck(m.into()));
    }

    pub fn handle_measurement(&mut self, m: &SharedMeasurement) {
        self.agent_gaps.see(("agent/measurement", m.robot as usize + 1), m.tick, false);
        self.capture(Payload::Measurement(m.into()));
    }

    pub fn handle_command(&mut self, m: &VelocityCommand) {
        self.agent_gaps.see(("agent/command", m.robot as usize + 1), m.tick, false);
        self.capture(Payload::Command(m.into()));
    }

    /// A hello (before tick 0) is no tick of the status stream.
    pub fn handle_status(&mut self, m: &AgentStatus) {
        if m.tick != BEFORE_TICK_0 {
            self.agent_gaps.see(("agent/status", m.robot as usize + 1), m.tick, false);
        }
        self.capture(Payload::Status(m.into()));
    }

    /// The closing records, from each channel's receive counts and `written` messages, the
    /// writer's failures, the recorder's CPU time (ms) and peak memory (KiB), and what its waits
    /// did.
    pub fn ending(&self, channels: &[(Channel, InboxStats)], written: impl Fn(Channel) -> u64, write_failures: u64, usage: (f64, u64), waits: Option<WaitCounts>) -> Result<Ending, serde_json::Error> {
        let mut stats = ProcessStats { process: RECORDER_PROCESS.into(), ..Default::default() };
        let mut topics = BTreeMap::new();
        for (channel, st) in channels {
            stats.absorb(st);
            topics.insert(topic(*channel), serde_json::json!({ "received": st.received, "invalid": st.invalid, "written": written(*channel) }));
        }
        stats.dropped += self.queue_full + self.writer_gone + self.world_gaps.total() + write_failures;
        (stats.cpu_ms, stats.max_rss_kib) = usage;
        stats.loop_waits = waits;
        let mut process_stats = self.others.clone();
        process_stats.insert(RECORDER_PROCESS.into(), serde_json::to_string(&stats)?);
        let agent_gaps: BTreeMap<String, u64> = self.agent_gaps.skipped().iter().map(|((t, robot), n)| (format!("{t}/{robot}"), *n)).collect();
        let recorder = [
            ("topics", serde_json::to_string(&topics)?),
            ("world_stream_gaps", serde_json::to_string(self.world_gaps.skipped())?),
            ("agent_stream_gaps", serde_json::to_string(&agent_gaps)?),
            ("queue_full", self.queue_full.to_string()),
            ("write_failures", write_failures.to_string()),
            ("ended_by", if self.world_final { "final tick" } else { "signal" }.to_string()),
        ];
        Ok(Ending { stats, process_stats, recorder: recorder.into_iter().map(|(k, v)| (k.to_string(), v)).collect() })
    }
}

/// [`crate::RUN_METADATA`]: the run's facts.
pub fn run_facts(scenario_file: &str, s: &Scenario, mode: Mode, prefix: &str) -> BTreeMap<String, String> {
    [
        ("scenario_file", scenario_file.to_string()),
        ("robots", s.robot_count().to_string()),
        ("ticks", s.file.team.ticks.to_string()),
        ("time_step_s", s.file.team.time_step.to_string()),
        ("mode", mode.to_string()),
        ("prefix", prefix.to_string()),
        ("protocol_version", ipc_types::PROTOCOL_VERSION.to_string()),
        ("recorder_version", env!("CARGO_PKG_VERSION").to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}
