//! The world's side of docs/protocol.md, free of IO: the start-up wait for every agent's hello
//! and the base station's first graph, then per tick what to publish and record, the lockstep
//! barrier with its deadline (or the realtime period), and the final tick. `process_sim` hands
//! it the messages it drains and the time, waits until [`WorldProtocol::poll_timeout`] or
//! [`WorldProtocol::ready`], and carries out its [`Output`]s; the simulation is [`World`]'s.

use crate::barrier::TickBarrier;
use crate::recorder_gate::RecorderGate;
use crate::world::{Readings, World, WorldError};
use runtime::records::{LatencySummary, ProcessStats, WorldRecord, WORLD_PROCESS};
use runtime::shell::Mode;
use ipc_types::{AgentStatus, DesiredGraph, InvalidMessage, RecorderProgress, VelocityCommand, WorldTick, WorldTruth, MAX_ROBOTS, WORLD_TICK_FINAL, WORLD_TICK_GRAPH_SEEN, graph_covers_tick, newest_decided};
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use team_model::graph::{all_robots, bits};
use team_model::Scenario;
use tracing::{info, warn};

/// How the process runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WorldConfig {
    pub mode: Mode,
    /// Lockstep: how long a tick waits for its answers (`--deadline-ms`).
    pub deadline: Duration,
    /// How long to wait for every agent and the base station to come up.
    pub startup_timeout: Duration,
}

/// Something the process is to do, in the order given.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Publish [`WorldProtocol::truth`].
    Truth,
    /// Publish [`WorldProtocol::world_tick`].
    Tick,
    /// Append to the world's record.
    Record(WorldRecord),
}

#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    #[error("start-up timed out: agents up {hello:b}, base station graph {graph}")]
    StartupTimedOut { hello: u128, graph: bool },
    #[error(transparent)]
    Message(#[from] InvalidMessage),
}

enum Phase {
    Startup { until: Instant },
    /// The next tick is due: [`WorldProtocol::begin_tick`].
    Due,
    /// The world's current tick is out; its answers are awaited until `until`.
    Tick { barrier: TickBarrier, began: Instant, until: Instant },
    Finished,
}

/// The world between its messages: see the module documentation.
pub struct WorldProtocol {
    world: World,
    config: WorldConfig,
    ticks: u64,
    period: Duration,
    drones: usize,
    everyone: u128,
    hello: u128,
    alive: u128,
    /// decided_tick of the newest graph; `u64::MAX`: "before tick 0".
    decided: Option<u64>,
    recorder: RecorderGate,
    /// The newest tick published.
    published: Option<u64>,
    phase: Phase,
    /// When start-up ended: the realtime schedule and the loop's wall time count from here.
    started: Instant,
    msg: Box<WorldTick>,
    truth: Box<WorldTruth>,
    deadline_misses: u64,
    late_ticks: u64,
    tick_times_us: Vec<f64>,
    loop_s: f64,
    outputs: VecDeque<Output>,
}

impl WorldProtocol {
    /// The world of `s`, waiting from `now` for the team to come up.
    pub fn new(s: &Scenario, config: WorldConfig, now: Instant) -> Result<Self, WorldError> {
        let everyone = all_robots(s.robot_count());
        let ticks = s.file.team.ticks;
        Ok(Self {
            world: World::from_scenario(s)?,
            config,
            ticks,
            // The scenario's time step is validated positive and finite.
            period: Duration::try_from_secs_f64(s.file.team.time_step).unwrap_or_default(),
            drones: s.drones.unwrap_or(0),
            everyone,
            hello: 0,
            alive: everyone,
            decided: None,
            recorder: RecorderGate::default(),
            published: None,
            phase: Phase::Startup { until: after(now, config.startup_timeout) },
            started: now,
            msg: Box::new(WorldTick::zeroed()),
            truth: Box::new(WorldTruth::zeroed()),
            deadline_misses: 0,
            late_ticks: 0,
            // A tick count read from a file reserves at most 8 MiB up front.
            tick_times_us: Vec::with_capacity(ticks.min(1 << 20) as usize),
            loop_s: 0.0,
            outputs: VecDeque::new(),
        })
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// The tick to publish for [`Output::Tick`].
    pub fn world_tick(&self) -> &WorldTick {
        &self.msg
    }

    /// The true state to publish for [`Output::Truth`].
    pub fn truth(&self) -> &WorldTruth {
        &self.truth
    }

    /// Lockstep ticks that ended on their deadline.
    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }

    pub fn poll_output(&mut self) -> Option<Output> {
        self.outputs.pop_front()
    }

    /// An agent's status: only its hello matters, at start-up.
    pub fn handle_status(&mut self, m: &AgentStatus) {
        if m.tick == AgentStatus::HELLO {
            self.hello |= bit(m.robot);
        }
    }

    /// The newest graph's alive robots and decided tick; an older one changes nothing.
    pub fn handle_desired_graph(&mut self, g: &DesiredGraph) {
        let newest = newest_decided(self.decided, g.decided_tick);
        if newest == g.decided_tick {
            self.alive = g.alive;
        }
        self.decided = Some(newest);
    }

    pub fn handle_recorder_progress(&mut self, p: &RecorderProgress) {
        self.recorder.receive(p, self.published);
    }

    /// A velocity command: applied while a tick is out if the barrier says so (see
    /// [`TickBarrier::command`]).
    pub fn handle_command(&mut self, c: &VelocityCommand) {
        let Phase::Tick { barrier, .. } = &mut self.phase else { return };
        if (c.robot as usize) < self.world.poses().len() && barrier.command(c.robot, c.tick) {
            // A non-finite command is dropped: the body's watchdog stops it.
            let _ = self.world.command(c.robot as usize, c.tick, c.v, c.omega);
        }
    }

    /// Whether [`Self::advance`] makes progress: at start-up, every agent said hello and the
    /// base station's graph is in; in lockstep, the tick out is complete (a realtime tick ends
    /// only with its period).
    pub fn ready(&self) -> bool {
        match &self.phase {
            Phase::Startup { .. } => self.hello & self.everyone == self.everyone && self.decided.is_some(),
            Phase::Tick { barrier, .. } => {
                self.config.mode == Mode::Lockstep && barrier.complete(self.alive, self.decided, self.recorder.allows(self.world.tick() + 1))
            }
            Phase::Due | Phase::Finished => false,
        }
    }

    /// The end of the current wait: the start-up timeout or the tick's deadline.
    pub fn poll_timeout(&self) -> Option<Instant> {
        match self.phase {
            Phase::Startup { until } | Phase::Tick { until, .. } => Some(until),
            Phase::Due | Phase::Finished => None,
        }
    }

    /// Goes on once [`Self::ready`]: ends start-up, or the tick out.
    pub fn advance(&mut self, now: Instant) {
        if !self.ready() {
            return;
        }
        match self.phase {
            Phase::Startup { .. } => {
                info!("all {} agents and the base station are up", self.everyone.count_ones());
                self.started = now;
                self.phase = Phase::Due;
            }
            Phase::Tick { .. } => self.end_tick(now),
            Phase::Due | Phase::Finished => {}
        }
    }

    /// Time passed to `now` without [`Self::ready`]. Start-up past its timeout fails; a tick past
    /// its deadline ends without what is missing (in lockstep a deadline miss, and the world
    /// stops waiting for a recorder that stayed behind; in realtime a late tick if a command is
    /// missing).
    pub fn handle_timeout(&mut self, now: Instant) -> Result<(), ProtocolError> {
        match &self.phase {
            Phase::Startup { until } if now >= *until => Err(ProtocolError::StartupTimedOut { hello: self.hello, graph: self.decided.is_some() }),
            Phase::Tick { barrier, until, .. } if now >= *until => {
                let (t, missing) = (self.world.tick(), barrier.missing(self.alive));
                match self.config.mode {
                    Mode::Lockstep => {
                        self.deadline_misses += 1;
                        if missing != 0 || !graph_covers_tick(self.decided, t + 1) {
                            let robots: Vec<usize> = bits(missing).map(|i| i + 1).collect();
                            warn!("tick {t}: deadline passed; missing commands from {robots:?}, base station at {:?}", self.decided);
                        }
                        if !self.recorder.allows(t + 1) {
                            warn!("tick {t}: deadline passed; the recorder has received ticks only up to {:?}; no longer waiting for it", self.recorder.waiting_for().and_then(|n| n.checked_sub(1)));
                            self.recorder.give_up();
                        }
                    }
                    Mode::Realtime if missing != 0 => self.late_ticks += 1,
                    Mode::Realtime => {}
                }
                self.end_tick(now);
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// Publishes the next tick, begun at `now` (its readings, the truth, the record), and returns
    /// its deadline; the deadline of the tick out if one is; `None` once the scenario's ticks are
    /// done.
    pub fn begin_tick(&mut self, now: Instant) -> Result<Option<Instant>, ProtocolError> {
        match self.phase {
            Phase::Tick { until, .. } => return Ok(Some(until)),
            Phase::Due if self.world.tick() < self.ticks => {}
            _ => return Ok(None),
        }
        let t = self.world.tick();
        let readings = self.world.sense();
        // Lockstep: the base station's graph of tick t-1 (of start-up, for tick 0) is in force at
        // tick t; say whether we had it, so agents across hosts wait for it.
        let flags = if graph_covers_tick(self.decided, t) { WORLD_TICK_GRAPH_SEEN } else { 0 };
        fill_tick(&mut self.msg, &self.world, &readings, self.drones, self.alive, flags)?;
        self.truth.tick = t;
        self.truth.time_s = self.world.time();
        self.truth.set_state(self.world.state().as_slice())?;
        let w = &self.world;
        let record = WorldRecord { tick: t, time_s: w.time(), state: w.state().iter().cloned().collect(), poses: w.poses().to_vec() };
        self.outputs.extend([Output::Truth, Output::Tick, Output::Record(record)]);
        self.published = Some(t);
        let until = match self.config.mode {
            Mode::Lockstep => after(now, self.config.deadline),
            Mode::Realtime => after(self.started, self.period.saturating_mul(u32::try_from(t + 1).unwrap_or(u32::MAX))),
        };
        self.phase = Phase::Tick { barrier: TickBarrier::new(t), began: now, until };
        Ok(Some(until))
    }

    /// Publishes the final tick (after the scenario's last, or on shutdown): receivers flush and
    /// exit. Nothing before start-up ended, or once finished.
    pub fn finish(&mut self, now: Instant) -> Result<(), ProtocolError> {
        if matches!(self.phase, Phase::Startup { .. } | Phase::Finished) {
            return Ok(());
        }
        self.loop_s = now.saturating_duration_since(self.started).as_secs_f64();
        let readings = self.world.sense();
        fill_tick(&mut self.msg, &self.world, &readings, self.drones, self.alive, WORLD_TICK_FINAL)?;
        self.outputs.push_back(Output::Tick);
        self.phase = Phase::Finished;
        info!("world finished at tick {} ({} deadline misses)", self.world.tick(), self.deadline_misses);
        Ok(())
    }

    /// The world's figures: deadline misses, late ticks, tick latency, implausible recorder
    /// progress (the process adds its inboxes').
    pub fn stats(&self) -> ProcessStats {
        ProcessStats {
            process: WORLD_PROCESS.into(),
            deadline_misses: self.deadline_misses,
            tick_latency_us: Some(LatencySummary::from_samples(self.tick_times_us.clone(), self.loop_s)),
            late_ticks: self.late_ticks,
            invalid: self.recorder.implausible(),
            ..Default::default()
        }
    }

    fn end_tick(&mut self, now: Instant) {
        if let Phase::Tick { began, .. } = self.phase {
            self.tick_times_us.push(now.saturating_duration_since(began).as_secs_f64() * 1e6);
            self.world.step();
            self.phase = Phase::Due;
        }
    }
}

/// Fills `msg` with the world's current tick: time, poses, the `readings` sensed for it, the
/// `alive` robots and `flags`.
pub fn fill_tick(msg: &mut WorldTick, world: &World, readings: &[Readings], drones: usize, alive: u128, flags: u32) -> Result<(), InvalidMessage> {
    if readings.len() > MAX_ROBOTS {
        return Err(InvalidMessage::TooLarge { field: "robot_count".into(), value: readings.len() as u64, limit: MAX_ROBOTS as u64 });
    }
    msg.tick = world.tick();
    msg.time_s = world.time();
    msg.robot_count = readings.len() as u32;
    msg.drone_count = drones as u32;
    msg.flags = flags;
    msg.alive = alive;
    for ((r, p), (pose, out)) in readings.iter().zip(world.poses()).zip(msg.poses.iter_mut().zip(msg.readings.iter_mut())) {
        *pose = *p;
        out.set(r.sensors, &r.rows)?;
    }
    Ok(())
}

fn bit(robot: u32) -> u128 {
    1u128.checked_shl(robot).unwrap_or(0)
}

/// `at + d`, or `at` if that is beyond what an `Instant` holds (the wait then ends at once).
fn after(at: Instant, d: Duration) -> Instant {
    at.checked_add(d).unwrap_or(at)
}

#[cfg(test)]
mod tests;
