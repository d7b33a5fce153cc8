//! The base station's side of docs/protocol.md, free of IO: which tick to handle, when its
//! statuses and reports are in (lockstep), which robots are lost or back, which fault reports are
//! new, in what order a tick's decisions are journaled, recorded, acknowledged and published, and
//! what a restarted station redoes of its predecessor's journal and records. The `base_station`
//! process hands it the messages it receives and the time, waits until
//! [`StationProtocol::poll_timeout`] or [`StationProtocol::ready`], and carries out its
//! [`Output`]s; the decisions themselves are [`StationCore`]'s.

use crate::journal::{record_json, unrecorded, JournalEntry};
use crate::station::{reports_in_hand, Fault, StationCore, StatusBoard};
use runtime::records::BaseRecord;
use runtime::shell::Mode;
use runtime::wait::STARTUP_REPEAT;
use ipc_types::{AgentStatus, DesiredGraph, FaultAck, FaultReport, WorldTick, WORLD_TICK_FINAL};
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use team_model::graph::{all_robots, bits};
use team_model::sensors::SensorSet;
use tracing::{info, warn};

#[cfg(test)]
mod tests;

/// How long to wait for the next tick before checking again.
pub const IDLE_WAIT: Duration = Duration::from_secs(1);

/// How the process runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StationConfig {
    pub mode: Mode,
    /// Lockstep: how long to wait for a tick's statuses (`--deadline-ms`).
    pub deadline: Duration,
    /// The run spans bridged domains (`--qos bridged`): the last graph is published again while
    /// the statuses of a tick are awaited.
    pub bridged: bool,
    /// An agent silent this long is a lost robot (`--robot-lost-grace-s`).
    pub robot_lost_grace: Duration,
    /// Chaos testing only: a pause between accepting faults and deciding them (zero: none).
    pub plan_delay: Duration,
}

/// Chaos testing (`resmon chaos`): milliseconds to pause between accepting a fault and deciding
/// it, so that a kill can land mid-plan.
pub const PLAN_DELAY_ENV: &str = "RESMON_CHAOS_PLAN_DELAY_MS";

/// `--robot-lost-grace-s`: a positive number of seconds a `Duration` holds, checked before any
/// IPC resource exists.
pub fn robot_lost_grace(seconds: f64) -> Result<Duration, String> {
    Some(seconds)
        .filter(|g| g.is_finite() && *g > 0.0)
        .and_then(|g| Duration::try_from_secs_f64(g).ok())
        .ok_or_else(|| format!("--robot-lost-grace-s must be a positive number of seconds, got {seconds}"))
}

/// The pause of [`PLAN_DELAY_ENV`], given its value if set: none when unset.
pub fn plan_delay(value: Option<&str>) -> Result<Duration, String> {
    value.map_or(Ok(Duration::ZERO), |v| v.parse::<u64>().map(Duration::from_millis).map_err(|e| format!("{PLAN_DELAY_ENV}={v:?}: {e}")))
}

/// Something the process is to do, in the order given. A failure of one that is not marked as
/// harmless stops the station before the next: nothing is acknowledged that is not on disk.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Append to the journal and force it to disk.
    JournalAppend(JournalEntry),
    /// Append to `base.jsonl` (flushed), as its line `seq`, then send it as the `BaseDecision`
    /// numbered `seq` (a failure to send is logged: the file is the record of the run).
    Record { seq: u64, record: BaseRecord },
    /// Send line `seq` of `base.jsonl` again as a `BaseDecision` (a failure is logged).
    RecordAgain { seq: u64, record: BaseRecord },
    Ack(FaultAck),
    PublishGraph(Box<DesiredGraph>),
    /// Publish the last graph again; a failure is no error.
    PublishGraphAgain(Box<DesiredGraph>),
    /// Sleep this long (chaos testing: a kill can land mid-plan).
    Pause(Duration),
}

/// What the process waits for, and so which messages it takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waiting {
    /// The next tick: world ticks.
    Tick,
    /// The statuses of the tick begun, and fault reports.
    Statuses,
    /// Nothing: the final tick came.
    Finished,
}

/// What a restarted station finds of its predecessor: the journal and the records of
/// `base.jsonl`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Saved {
    pub journal: Vec<JournalEntry>,
    pub records: Vec<BaseRecord>,
}

enum Phase {
    Tick { until: Instant },
    Statuses { tick: u64, poses: Vec<[f64; 3]>, world_alive: u128, until: Instant },
    Finished,
}

/// What the station needs of a WorldTick, copied out of the sample.
struct TickInput {
    tick: u64,
    last: bool,
    /// The robot bodies the world commands.
    alive: u128,
    poses: Vec<[f64; 3]>,
}

/// The base station between its messages: see the module documentation.
pub struct StationProtocol {
    core: StationCore,
    config: StationConfig,
    robots: usize,
    tick: Option<TickInput>,
    statuses: StatusBoard,
    /// Robots heard from (any status) during the tick begun.
    heard: u128,
    /// Per robot, the sensors of the reports in hand.
    reported: Vec<SensorSet>,
    /// Reports received and not yet acknowledged.
    reports: Vec<FaultReport>,
    /// Faults accepted and not yet decided.
    in_flight: Vec<Fault>,
    last_seen: Vec<Instant>,
    ticks_seen: bool,
    /// decided_tick of the graph last published (u64::MAX: the start-up graph), and when.
    last_decided: u64,
    graph_sent: Instant,
    /// Lines of `base.jsonl`.
    records: u64,
    deadline_misses: u64,
    phase: Phase,
    outputs: VecDeque<Output>,
}

fn sensor_bit(sensor: usize) -> SensorSet {
    u32::try_from(sensor).ok().and_then(|s| (1 as SensorSet).checked_shl(s)).unwrap_or(0)
}

fn bits_u32(mask: u128) -> Vec<u32> {
    bits(mask).map(|i| i as u32).collect()
}

impl StationProtocol {
    /// The station of `core`, starting at `now` from what a predecessor left (`saved`). Its first
    /// outputs: every record of `base.jsonl` sent again (the predecessor may have died between
    /// writing one and sending it), the records the journal holds and the file lacks (journaled
    /// before recorded, a crash in between left them out), and the start-up graph. The faults
    /// accepted but not decided are decided with the first tick.
    pub fn new(mut core: StationCore, config: StationConfig, saved: &Saved, now: Instant) -> Self {
        let in_flight = core.restore(&saved.journal);
        if !saved.journal.is_empty() {
            info!("replayed {} journal entries: epoch {}, {} decision(s) in flight", saved.journal.len(), core.epoch(), in_flight.len());
        }
        let robots = core.graph().n();
        let outputs = saved.records.iter().enumerate().map(|(seq, r)| Output::RecordAgain { seq: seq as u64, record: r.clone() }).collect();
        let mut station = Self {
            core,
            config,
            robots,
            tick: None,
            statuses: StatusBoard::new(robots),
            heard: 0,
            reported: vec![0; robots],
            reports: Vec::new(),
            in_flight,
            last_seen: vec![now; robots],
            ticks_seen: false,
            last_decided: u64::MAX,
            graph_sent: now,
            records: saved.records.len() as u64,
            deadline_misses: 0,
            phase: Phase::Tick { until: now + IDLE_WAIT },
            outputs,
        };
        let missing = unrecorded(&saved.journal, saved.records.len());
        if !missing.is_empty() {
            info!("restoring {} record(s) from the journal", missing.len());
        }
        for r in missing {
            station.record(r);
        }
        station.outputs.push_back(Output::PublishGraph(Box::new(station.core.message(u64::MAX))));
        station
    }

    pub fn core(&self) -> &StationCore {
        &self.core
    }

    /// Ticks decided without every alive robot's status (lockstep).
    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }

    /// Whether the wait for the statuses keeps yielding the CPU while other processes run before
    /// it blocks: on one host the agents are what it yields to; across hosts the tunnels need the
    /// cores the yields would keep busy.
    pub fn status_wait_yields(&self) -> bool {
        !self.config.bridged
    }

    pub fn waiting_for(&self) -> Waiting {
        match self.phase {
            Phase::Tick { .. } => Waiting::Tick,
            Phase::Statuses { .. } => Waiting::Statuses,
            Phase::Finished => Waiting::Finished,
        }
    }

    /// Whether [`Self::advance`] makes progress: a tick is in; or, for the tick begun, every
    /// alive robot's status of it (or a later one) and a report of every sensor those statuses no
    /// longer believe healthy while the station still counts it (realtime: whatever arrived).
    pub fn ready(&self) -> bool {
        match &self.phase {
            Phase::Tick { .. } => self.tick.is_some(),
            Phase::Statuses { tick, .. } => {
                let alive = all_robots(self.robots) & self.core.alive();
                self.config.mode == Mode::Realtime
                    || (self.statuses.answered(*tick) & alive == alive && reports_in_hand(self.core.resources(), &self.statuses.believed_failed(*tick), &self.reported))
            }
            Phase::Finished => false,
        }
    }

    /// The last graph goes out again every [`STARTUP_REPEAT`] until the first tick, and across
    /// hosts while the statuses of a tick are awaited: a bridge passes on only what is sent after
    /// it connected, and agents there wait for the graph.
    fn repeating(&self) -> bool {
        match self.phase {
            Phase::Tick { .. } => !self.ticks_seen,
            Phase::Statuses { .. } => self.config.bridged,
            Phase::Finished => false,
        }
    }

    /// When [`Self::handle_timeout`] is due: the end of the current wait, or the graph's repeat;
    /// `None` once finished.
    pub fn poll_timeout(&self) -> Option<Instant> {
        let until = match self.phase {
            Phase::Tick { until } | Phase::Statuses { until, .. } => until,
            Phase::Finished => return None,
        };
        Some(if self.repeating() { until.min(self.graph_sent + STARTUP_REPEAT) } else { until })
    }

    pub fn poll_output(&mut self) -> Option<Output> {
        self.outputs.pop_front()
    }

    /// A WorldTick arrived. The newest is kept (or the final one): a station that fell behind
    /// catches up.
    pub fn handle_world_tick(&mut self, t: &WorldTick) {
        let last = t.flags & WORLD_TICK_FINAL != 0;
        if self.tick.as_ref().is_some_and(|old| t.tick <= old.tick && !last) {
            return;
        }
        let poses = t.poses.iter().take(self.robots).copied().collect();
        self.tick = Some(TickInput { tick: t.tick, last, alive: t.alive, poses });
    }

    /// An agent's status (a hello too: the robot was heard from).
    pub fn handle_status(&mut self, m: &AgentStatus) {
        let robot = m.robot as usize;
        if robot < self.robots {
            self.heard |= 1u128 << robot;
            self.statuses.record(robot, m.tick, m.healthy_sensors);
        }
    }

    /// A fault report: taken with the tick begun, acknowledged once that tick is decided.
    pub fn handle_report(&mut self, r: &FaultReport) {
        let Some(reported) = self.reported.get_mut(r.robot as usize).filter(|_| r.sensor < SensorSet::BITS) else {
            warn!("ignored a fault report of robot {} sensor {}: not of this team", r.robot, r.sensor);
            return;
        };
        *reported |= sensor_bit(r.sensor as usize);
        self.reports.push(*r);
    }

    /// Time passed to `now` without [`Self::ready`]: the graph's repeat if due; at the end of the
    /// status wait of a tick, the tick is decided with what arrived (a deadline miss).
    pub fn handle_timeout(&mut self, now: Instant) {
        if self.repeating() && now >= self.graph_sent + STARTUP_REPEAT {
            self.outputs.push_back(Output::PublishGraphAgain(Box::new(self.core.message(self.last_decided))));
            self.graph_sent = now;
        }
        match self.phase {
            Phase::Tick { until } if now >= until => self.phase = Phase::Tick { until: now + IDLE_WAIT },
            Phase::Statuses { tick, world_alive, until, .. } if now >= until => {
                if self.config.mode == Mode::Lockstep {
                    self.deadline_misses += 1;
                    warn!("tick {tick}: no status from {:?}", bits(world_alive & !self.statuses.answered(tick)).map(|i| i + 1).collect::<Vec<_>>());
                }
                self.end_tick(now);
            }
            _ => {}
        }
    }

    /// Goes on once [`Self::ready`]: begins the tick in, or decides the tick begun.
    pub fn advance(&mut self, now: Instant) {
        if !self.ready() {
            return;
        }
        match self.phase {
            Phase::Tick { .. } => self.begin_tick(now),
            Phase::Statuses { .. } => self.end_tick(now),
            Phase::Finished => {}
        }
    }

    fn begin_tick(&mut self, now: Instant) {
        let Some(input) = self.tick.take() else { return };
        self.ticks_seen = true;
        if input.last {
            info!("final tick {}: flushing records", input.tick);
            self.phase = Phase::Finished;
            return;
        }
        self.heard = 0;
        self.reported = vec![0; self.robots];
        let held = self.in_flight.iter().map(|f| (f.robot, f.sensor)).chain(self.reports.iter().map(|r| (r.robot as usize, r.sensor as usize)));
        for (robot, sensor) in held {
            if let Some(r) = self.reported.get_mut(robot) {
                *r |= sensor_bit(sensor);
            }
        }
        self.phase = Phase::Statuses { tick: input.tick, poses: input.poses, world_alive: input.alive, until: now + self.config.deadline };
    }

    /// The tick begun, decided: the team changes, then the new faults (journaled before anything
    /// else: an acknowledged fault is never lost), each decision, the acknowledgements, the
    /// assembly, and the graph decided at the tick.
    fn end_tick(&mut self, now: Instant) {
        let phase = std::mem::replace(&mut self.phase, Phase::Tick { until: now + IDLE_WAIT });
        let Phase::Statuses { tick: t, poses, .. } = phase else {
            self.phase = phase;
            return;
        };
        // Lost robots (silent past the grace period) and robots that came back.
        for i in bits(self.heard) {
            self.last_seen[i] = now;
        }
        let alive = self.core.alive();
        let grace = self.config.robot_lost_grace;
        let lost = bits(alive).filter(|&i| self.last_seen.get(i).is_some_and(|&seen| now.duration_since(seen) > grace)).fold(0u128, |m, i| m | 1u128 << i);
        let rejoined = self.heard & all_robots(self.robots) & !alive;
        if let Some(record) = self.core.change_team(lost, rejoined, t, &poses) {
            warn!("team changed: {record:?}");
            self.journal(JournalEntry::TeamChanged { lost: bits_u32(lost), rejoined: bits_u32(rejoined), state: self.core.team_state(t), record: record_json(&record) });
            self.record(record);
        }

        let reports = std::mem::take(&mut self.reports);
        for r in &reports {
            let f = Fault { detected_tick: r.detected_tick, robot: r.robot as usize, sensor: r.sensor as usize };
            if self.core.is_new(&f) && !self.in_flight.contains(&f) {
                self.journal(JournalEntry::FaultAccepted { robot: r.robot, sensor: r.sensor, detected_tick: r.detected_tick, received_tick: t });
                self.in_flight.push(f);
            }
        }
        if !self.config.plan_delay.is_zero() && !self.in_flight.is_empty() {
            self.outputs.push_back(Output::Pause(self.config.plan_delay));
        }
        // Decide in (tick, robot, sensor) order so the decisions do not depend on arrival order.
        self.in_flight.sort();
        for fault in std::mem::take(&mut self.in_flight) {
            if let Some(record) = self.core.decide(fault, t, &poses) {
                info!("fault: robot {} sensor {} (tick {}): {:?}", fault.robot + 1, fault.sensor + 1, fault.detected_tick, record);
                let (robot, sensor) = (fault.robot as u32, fault.sensor as u32);
                self.journal(JournalEntry::Decision { robot, sensor, detected_tick: fault.detected_tick, state: self.core.team_state(t), record: record_json(&record) });
                self.record(record);
            }
        }
        // Acknowledged once journaled and decided; duplicates too (at-least-once delivery).
        for r in reports {
            self.outputs.push_back(Output::Ack(FaultAck { robot: r.robot, sensor: r.sensor, report_id: r.report_id }));
        }
        if let Some(record) = self.core.check_assembly(t, &poses) {
            info!("assembled: {record:?}");
            if let BaseRecord::Assembled { epoch, tick } = record {
                self.journal(JournalEntry::Assembled { epoch, tick });
            }
            self.record(record);
        }
        self.outputs.push_back(Output::PublishGraph(Box::new(self.core.message(t))));
        (self.last_decided, self.graph_sent) = (t, now);
    }

    fn journal(&mut self, entry: JournalEntry) {
        self.outputs.push_back(Output::JournalAppend(entry));
    }

    fn record(&mut self, record: BaseRecord) {
        self.outputs.push_back(Output::Record { seq: self.records, record });
        self.records += 1;
    }
}
