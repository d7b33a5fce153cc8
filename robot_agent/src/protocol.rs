//! The agent's side of docs/protocol.md, free of IO: which desired graph is in force, when a tick
//! may start, whose measurements a tick fuses (ones that came early are kept for their tick),
//! when our measurement goes out again, and what is published, recorded and saved per tick. The
//! `robot_agent` process hands it the messages it receives and the time, waits until
//! [`AgentProtocol::poll_timeout`] or [`AgentProtocol::ready`], and carries out its [`Output`]s;
//! the estimation, control and fault detection are [`AgentCore`]'s.

use crate::agent::{AgentCore, AgentState, GraphInForce, Rows};
use crate::controller::ControlMode;
use runtime::records::{AgentRecord, QpMode};
use runtime::shell::Mode;
use runtime::wait::STARTUP_REPEAT;
use ipc_types::validate::InvalidMessage;
use ipc_types::{AgentStatus, DesiredGraph, FaultAck, FaultReport, RobotReadings, SharedMeasurement, VelocityCommand, WorldTick, WORLD_TICK_FINAL, WORLD_TICK_GRAPH_SEEN, graph_covers_tick, newest_decided};
use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};
use team_model::graph::bits;
use team_model::sensors::set_members;
use team_model::Graph;
use tracing::{info, warn};

#[cfg(test)]
mod tests;

/// Realtime mode: how long to wait for neighbours' measurements of a tick.
pub const REALTIME_SHARE_WAIT: Duration = Duration::from_millis(10);
/// How long to wait for the next tick before checking again (the world may still be starting).
pub const IDLE_WAIT: Duration = Duration::from_secs(1);
/// Across hosts, how long an answered tick waits for the next before the answer goes out again.
pub const BRIDGED_ANSWER_REPEAT: Duration = Duration::from_millis(250);

/// The 0-based index of `--robot ROBOT` (1-based, as in the scenario) in a team of
/// `robot_count`, or why it is not in the team.
pub fn robot_index(robot: usize, robot_count: usize) -> Result<usize, String> {
    if (1..=robot_count).contains(&robot) { Ok(robot - 1) } else { Err(format!("--robot {robot} is not in the scenario's team 1..={robot_count}")) }
}

/// How the process runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AgentConfig {
    pub mode: Mode,
    /// Lockstep: the tick deadline (`--deadline-ms`), which the world and the base station keep
    /// too; the neighbours' measurements are awaited for part of it ([`Self::share_wait`]).
    pub deadline: Duration,
    /// The run spans bridged domains (`--qos bridged`): our measurement is sent again until the
    /// next one (see [`AgentProtocol::handle_timeout`]).
    pub bridged: bool,
}

impl AgentConfig {
    /// How long a tick waits for the neighbours' measurements. In lockstep half the deadline: a
    /// neighbour cut off (its host's link down) then costs this robot a late answer, not the
    /// world's deadline, and the base station does not take this robot for lost with it.
    pub fn share_wait(&self) -> Duration {
        match self.mode {
            Mode::Lockstep => self.deadline / 2,
            Mode::Realtime => REALTIME_SHARE_WAIT,
        }
    }
}

/// Something the process is to do, in the order given.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Publish [`AgentProtocol::share`], our measurement of the tick begun, waking these robots.
    Share { to: u128 },
    /// Publish [`AgentProtocol::share`] again (to the robots it went to); a failure is no error.
    ShareAgain { to: u128 },
    /// Publish [`AgentProtocol::status`].
    Status,
    /// Send a fault report (new, or again while unacknowledged).
    Report(FaultReport),
    /// Append to the agent's record and flush it, before the command: a crash after the world
    /// moved on loses no tick of the record, and a restarted agent finds its latest estimate.
    Record(AgentRecord),
    Command(VelocityCommand),
    /// Save the agent's state, which changed (see [`AgentState`]).
    SaveState(AgentState),
}

/// What the process waits for, and so which messages it takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waiting {
    /// The next tick: ticks, graphs and acks; the followed robots' measurements once a tick is
    /// pending ([`AgentProtocol::shares_wanted`]).
    Tick,
    /// The measurements of the tick begun from [`AgentProtocol::shares_wanted`].
    Shares,
    /// Nothing: the final tick came.
    Finished,
}

enum Phase {
    Tick { until: Instant },
    Shares { tick: u64, poses: Vec<[f64; 3]>, own: Rows, expected: Vec<usize>, expected_mask: u128, until: Instant },
    Finished,
}

/// What a restarted agent finds of its predecessor under RUN_DIR/data/.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Saved {
    pub state: Option<AgentState>,
    pub last_record: Option<AgentRecord>,
}

/// What [`restore`] took of a [`Saved`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Restored {
    /// Whether the saved state was taken (refused if it belongs to another robot); `None`: none
    /// was saved.
    pub state: Option<bool>,
    /// The estimator restarts from the estimate recorded at this tick.
    pub estimate_of: Option<u64>,
}

/// After a crash: the saved fault-detection state and unacknowledged reports, and the last
/// recorded estimate (the filter restarts from it with the prior covariance).
pub fn restore(core: &mut AgentCore, saved: &Saved) -> Restored {
    Restored {
        state: saved.state.as_ref().map(|st| core.restore(st)),
        estimate_of: saved.last_record.as_ref().and_then(|last| core.restore_estimate(last.tick, &last.estimate).then_some(last.tick)),
    }
}

/// The graph a `DesiredGraph` message describes.
pub fn graph_in_force(g: &DesiredGraph) -> GraphInForce {
    let n = g.robot_count as usize;
    let mut graph = Graph::empty(n).unwrap_or_else(|_| Graph::empty(0).expect("empty graph"));
    for i in 0..n {
        for j in bits(g.adjacency[i]).filter(|&j| j > i && j < n) {
            graph.add_edge(i, j);
        }
    }
    GraphInForce { epoch: g.epoch, graph, resources: g.resources[..n].to_vec(), alive: g.alive }
}

/// What an agent needs of a WorldTick, copied out of the sample: the team's poses and its own
/// readings (a whole WorldTick is 68 KiB).
#[derive(Debug, Default)]
struct TickInput {
    /// A tick was taken and not begun yet.
    pending: bool,
    tick: u64,
    /// The world's final tick: flush and exit.
    last: bool,
    /// The world had the graph in force at this tick when it sent it (`WORLD_TICK_GRAPH_SEEN`).
    graph_seen: bool,
    poses: Vec<[f64; 3]>,
    own: RobotReadings,
}

impl TickInput {
    /// Takes `t` unless a newer tick (or the final one) is already pending.
    fn take_if_newer(&mut self, t: &WorldTick, me: usize, robots: usize) {
        let is_final = t.flags & WORLD_TICK_FINAL != 0;
        if self.pending && !(t.tick > self.tick || is_final) {
            return;
        }
        self.pending = true;
        self.tick = t.tick;
        self.last = is_final;
        self.graph_seen = t.flags & WORLD_TICK_GRAPH_SEEN != 0;
        self.poses.clear();
        self.poses.extend_from_slice(&t.poses[..robots]);
        self.own = t.readings[me];
    }
}

/// One robot's agent between its messages: see the module documentation.
pub struct AgentProtocol {
    core: AgentCore,
    config: AgentConfig,
    robots: usize,
    /// decided_tick of the newest graph received.
    graph_decided: Option<u64>,
    input: TickInput,
    /// Measurements shared by others, by tick (they may arrive before our own WorldTick).
    shared: BTreeMap<u64, Vec<Rows>>,
    share: Box<SharedMeasurement>,
    /// Across hosts only: the robots our last measurement went to, and when it was last sent.
    share_sent: Option<(u128, Instant)>,
    status: Box<AgentStatus>,
    /// The command of the tick last answered (sent again with the status across hosts).
    last_command: Option<VelocityCommand>,
    saved_state: AgentState,
    phase: Phase,
    deadline_misses: u64,
    outputs: VecDeque<Output>,
}

impl AgentProtocol {
    /// The agent of `core` in a team of `robots`, starting at `now`; its first output is the
    /// hello status.
    pub fn new(core: AgentCore, robots: usize, config: AgentConfig, now: Instant) -> Self {
        let mut status = Box::new(AgentStatus::zeroed());
        status.robot = core.robot() as u32;
        status.tick = AgentStatus::HELLO;
        status.healthy_sensors = core.believed_healthy();
        Self {
            saved_state: core.state(),
            core,
            config,
            robots,
            graph_decided: None,
            input: TickInput::default(),
            shared: BTreeMap::new(),
            share: Box::new(SharedMeasurement::zeroed()),
            share_sent: None,
            status,
            last_command: None,
            phase: Phase::Tick { until: now + IDLE_WAIT },
            deadline_misses: 0,
            outputs: VecDeque::from([Output::Status]),
        }
    }

    pub fn core(&self) -> &AgentCore {
        &self.core
    }

    /// How long to wait for the next tick before repeating ourselves.
    fn idle_wait(&self) -> Duration {
        if self.config.bridged { BRIDGED_ANSWER_REPEAT } else { IDLE_WAIT }
    }

    /// Ticks handled late: the graph in force or (lockstep) a neighbour's measurement did not
    /// arrive within its wait.
    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }

    /// decided_tick of the newest graph received.
    pub fn graph_decided(&self) -> Option<u64> {
        self.graph_decided
    }

    /// Our measurement of the tick begun last.
    pub fn share(&self) -> &SharedMeasurement {
        &self.share
    }

    /// Our status as of the last tick handled (a hello before the first).
    pub fn status(&self) -> &AgentStatus {
        &self.status
    }

    /// The robots whose measurement services to follow: our neighbours in the graph in force.
    pub fn graph_neighbours(&self) -> u128 {
        self.core.graph_neighbours()
    }

    /// Whether the wait for the neighbours' measurements keeps yielding the CPU while other
    /// processes run before it blocks: on one host the senders are what it yields to; across
    /// hosts the tunnels need the cores the yields would keep busy.
    pub fn share_wait_yields(&self) -> bool {
        !self.config.bridged
    }

    pub fn waiting_for(&self) -> Waiting {
        match self.phase {
            Phase::Tick { .. } => Waiting::Tick,
            Phase::Shares { .. } => Waiting::Shares,
            Phase::Finished => Waiting::Finished,
        }
    }

    /// A tick was taken and waits to begin.
    pub fn tick_pending(&self) -> bool {
        self.input.pending
    }

    /// The followed robots whose measurements to take now: once a tick is pending (they come
    /// only after the tick) all not yet heard at it, then the fused neighbours still missing.
    pub fn shares_wanted(&self) -> u128 {
        match &self.phase {
            Phase::Tick { .. } if self.input.pending => !self.heard(self.input.tick),
            Phase::Shares { tick, expected_mask, .. } => expected_mask & !self.heard(*tick),
            _ => 0,
        }
    }

    fn heard(&self, tick: u64) -> u128 {
        self.shared.get(&tick).map_or(0, |v| v.iter().fold(0u128, |m, r| m | 1u128 << r.robot))
    }

    /// Whether [`Self::advance`] makes progress: a tick is pending (in lockstep, with the graph
    /// in force at it: across hosts it may come after the tick), or every fused neighbour's
    /// measurement of the tick begun is in.
    pub fn ready(&self) -> bool {
        match &self.phase {
            Phase::Tick { .. } => {
                let i = &self.input;
                i.pending && !(self.config.mode == Mode::Lockstep && i.graph_seen && !graph_covers_tick(self.graph_decided, i.tick))
            }
            Phase::Shares { .. } => self.shares_wanted() == 0,
            Phase::Finished => false,
        }
    }

    /// When [`Self::handle_timeout`] is due: the end of the current wait, or sending our
    /// measurement again; `None` once finished.
    pub fn poll_timeout(&self) -> Option<Instant> {
        let until = match self.phase {
            Phase::Tick { until } | Phase::Shares { until, .. } => until,
            Phase::Finished => return None,
        };
        Some(self.share_sent.map_or(until, |(_, at)| until.min(at + STARTUP_REPEAT)))
    }

    pub fn poll_output(&mut self) -> Option<Output> {
        self.outputs.pop_front()
    }

    /// A WorldTick arrived. The newest is kept: in realtime mode an older one is stale.
    pub fn handle_world_tick(&mut self, t: &WorldTick) {
        self.input.take_if_newer(t, self.core.robot(), self.robots);
    }

    /// A desired graph arrived: adopted if its epoch is newer (converted only then: the base
    /// station republishes the graph every tick). The tick it was decided at is noted, but a
    /// start-up graph, sent again by a restarted base station, or an older graph arriving late
    /// does not take back a newer one.
    pub fn handle_desired_graph(&mut self, g: &DesiredGraph) {
        self.graph_decided = Some(newest_decided(self.graph_decided, g.decided_tick));
        if self.core.would_adopt(g.epoch) {
            self.core.adopt_graph(graph_in_force(g));
        }
    }

    /// A robot's measurement arrived: kept for its tick (one per robot and tick), unless it is
    /// our own or its rows do not match its sensors. Only fused neighbours' are used.
    pub fn handle_share(&mut self, m: &SharedMeasurement) {
        let robot = m.robot as usize;
        if robot == self.core.robot() || self.core.rows_for(m.sensors) != m.values().len() {
            return;
        }
        let list = self.shared.entry(m.tick).or_default();
        if !list.iter().any(|r| r.robot == robot) {
            list.push(Rows { robot, sensors: m.sensors, values: m.values().to_vec() });
        }
    }

    /// [`Self::handle_share`], then the robots whose measurements it still wants
    /// ([`Self::shares_wanted`]): what a drain of the followed robots' queues asks after each.
    pub fn take_share(&mut self, m: &SharedMeasurement) -> u128 {
        self.handle_share(m);
        self.shares_wanted()
    }

    /// The base station acknowledged a fault report (of ours, or another robot's).
    pub fn handle_fault_ack(&mut self, a: &FaultAck) {
        if a.robot as usize == self.core.robot() {
            self.core.acknowledge(a.sensor as usize, a.report_id);
        }
    }

    /// Time passed to `now` without [`Self::ready`]. Across hosts our last measurement goes out
    /// again [`STARTUP_REPEAT`] after it last did: a neighbour on another host whose tunnel
    /// bridged our measurement service only after we sent it (at start-up) would otherwise wait
    /// for it until the deadline, and hold the tick (receivers keep one per robot and tick).
    /// At the end of a wait: before the first tick, the hello again (a world that started after
    /// it still hears us; later a quiet spell means the world is held, e.g. by a paused recorder,
    /// and repeating the status would only duplicate it); a pending tick begins without the
    /// graph in force; a tick begun ends without the missing measurements.
    pub fn handle_timeout(&mut self, now: Instant) -> Result<(), InvalidMessage> {
        if let Some((to, at)) = self.share_sent.as_mut().filter(|(_, at)| now >= *at + STARTUP_REPEAT) {
            self.outputs.push_back(Output::ShareAgain { to: *to });
            *at = now;
        }
        match self.phase {
            Phase::Tick { until } if now >= until => {
                if !self.input.pending {
                    if self.status.tick == AgentStatus::HELLO {
                        self.outputs.push_back(Output::Status);
                    } else if let Some(command) = self.last_command.filter(|_| self.config.bridged) {
                        // A tunnel that restarted lost what crossed it meanwhile: the world or
                        // the base station may still be waiting for this answer.
                        self.outputs.push_back(Output::Command(command));
                        self.outputs.push_back(Output::Status);
                    }
                    self.phase = Phase::Tick { until: now + self.idle_wait() };
                    return Ok(());
                }
                self.deadline_misses += 1;
                warn!("tick {}: the graph in force did not arrive (newest decided at tick {:?}); going on with epoch {}", self.input.tick, self.graph_decided, self.core.epoch());
                self.begin_tick(now)
            }
            Phase::Shares { until, .. } if now >= until => self.end_tick(now, true),
            _ => Ok(()),
        }
    }

    /// Goes on once [`Self::ready`]: begins the pending tick, or ends the tick begun.
    pub fn advance(&mut self, now: Instant) -> Result<(), InvalidMessage> {
        if !self.ready() {
            return Ok(());
        }
        match self.phase {
            Phase::Tick { .. } => self.begin_tick(now),
            Phase::Shares { .. } => self.end_tick(now, false),
            Phase::Finished => Ok(()),
        }
    }

    /// Our own readings of the pending tick: fault detection, and our measurement out to the
    /// neighbours we fuse.
    fn begin_tick(&mut self, now: Instant) -> Result<(), InvalidMessage> {
        let input = &mut self.input;
        input.pending = false;
        if input.last {
            info!("final tick {}: flushing records", input.tick);
            self.phase = Phase::Finished;
            return Ok(());
        }
        let t = input.tick;
        let own = self.core.observe_own(t, input.own.sensors_with_data, input.own.values());
        self.share.robot = self.core.robot() as u32;
        self.share.tick = t;
        self.share.epoch = self.core.epoch();
        self.share.set_rows(own.sensors, &own.values)?;
        // Fusion is symmetric (same graph, alive set and poses on both ends), so the robots we
        // expect measurements from are the ones that expect ours: wake only those.
        let expected = self.core.fused_neighbours(&input.poses);
        let expected_mask = expected.iter().fold(0u128, |m, &j| m | 1u128 << j);
        self.outputs.push_back(Output::Share { to: expected_mask });
        self.share_sent = self.config.bridged.then_some((expected_mask, now));
        let wait = self.config.share_wait();
        let poses = std::mem::take(&mut input.poses);
        self.phase = Phase::Shares { tick: t, poses, own, expected, expected_mask, until: now + wait };
        Ok(())
    }

    /// Fuses what arrived of the tick begun, and outputs its reports, record, command and status.
    fn end_tick(&mut self, now: Instant, deadline_passed: bool) -> Result<(), InvalidMessage> {
        let until = now + self.idle_wait();
        let phase = std::mem::replace(&mut self.phase, Phase::Tick { until });
        let Phase::Shares { tick: t, poses, own, expected, .. } = phase else {
            self.phase = phase;
            return Ok(());
        };
        let mut this_tick = self.shared.remove(&t).unwrap_or_default();
        self.shared.retain(|&k, _| k > t);
        this_tick.retain(|r| expected.contains(&r.robot));
        this_tick.sort_by_key(|r| r.robot); // fuse in a fixed order: lockstep runs are reproducible
        if deadline_passed && self.config.mode == Mode::Lockstep {
            self.deadline_misses += 1;
            warn!("tick {t}: missing measurements from {:?}", expected.iter().filter(|j| !this_tick.iter().any(|r| r.robot == **j)).map(|j| j + 1).collect::<Vec<_>>());
        }
        let core = &mut self.core;
        let out = core.finish_tick(t, &poses, &own, &this_tick);
        let state = core.state();
        if state != self.saved_state {
            self.outputs.push_back(Output::SaveState(state.clone()));
            self.saved_state = state;
        }
        let me = core.robot();
        for r in &out.reports {
            self.outputs.push_back(Output::Report(FaultReport { robot: me as u32, sensor: r.sensor as u32, detected_tick: r.detected_tick, report_id: r.report_id }));
            info!("reported failure of sensor {} (first silent at tick {}), report {}", r.sensor + 1, r.detected_tick, r.report_id);
        }
        let lambda_min = if out.lambda_min.is_finite() { out.lambda_min } else { 0.0 };
        self.outputs.push_back(Output::Record(AgentRecord {
            tick: t,
            robot: me + 1,
            epoch: core.epoch(),
            healthy_sensors: set_members(core.believed_healthy()).map(|k| k + 1).collect(),
            oho: out.oho,
            lambda_min,
            estimate: core.estimate().iter().cloned().collect(),
            neighbours_heard: bits(out.neighbours_heard).map(|j| j + 1).collect(),
            qp_mode: match out.mode {
                ControlMode::Nominal => QpMode::Nominal,
                ControlMode::FcbfSlack => QpMode::FcbfSlack,
                ControlMode::Stopped => QpMode::Stopped,
            },
        }));
        let command = VelocityCommand { robot: me as u32, tick: t, v: out.v, omega: out.omega, epoch: core.epoch() };
        self.last_command = Some(command);
        self.outputs.push_back(Output::Command(command));
        let status = &mut self.status;
        status.tick = t;
        status.epoch = core.epoch();
        status.healthy_sensors = core.believed_healthy();
        status.oho = out.oho as u8;
        status.qp_fallback = (out.mode != ControlMode::Nominal) as u8;
        status.lambda_min = lambda_min;
        status.neighbours_heard = out.neighbours_heard;
        status.set_estimate(core.estimate().as_slice())?;
        status.unacked_reports = core.unacked_reports() as u32;
        self.outputs.push_back(Output::Status);
        Ok(())
    }
}
