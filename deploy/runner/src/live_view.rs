//! The live terminal view of `resmon run` (stdout a terminal, no `--quiet`).
//!
//! Three parts, kept apart so the first two are testable without a terminal or a run:
//! - [`LiveState`]: a pure model of what is known about the run, updated from the wire messages
//!   (`WorldTick`, `AgentStatus`, `DesiredGraph`) and from supervisor status snapshots; it keeps
//!   a bounded log of faults, decisions and process events.
//! - [`render`]: draws a [`LiveState`] into any ratatui [`Frame`] (a real terminal or a
//!   `TestBackend`).
//! - [`LiveView`]: a thread that subscribes to the run's services as one more passive iceoryx2
//!   node (lockstep never waits for subscribers, and overflowing queues drop the oldest sample,
//!   so a slow view only loses samples), owns the terminal, and redraws at 10 Hz.
//!
//! The terminal (raw mode, alternate screen, hidden cursor) is restored when the view finishes,
//! when it fails, when its owner drops it on an error path, and by a panic hook on a panic in any
//! thread. Raw mode turns Ctrl-C into a key press, so 'q' and Ctrl-C both send SIGINT to this
//! process: the supervisor's handler ([`supervisor::supervisor::install_signal_handlers`]) then
//! shuts the run down exactly as for a Ctrl-C outside raw mode.

use std::collections::VecDeque;
use std::io::{self, Stdout};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Once};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::prelude::{Node, ipc};
use runtime::records::agent_process;
use runtime::shell::Mode;
use ipc_types::{AgentStatus, DesiredGraph, MAX_ROBOTS, Phase, ServiceNames, ValidationContext, Verdict, WORLD_TICK_FINAL, WorldTick, iceoryx2_config};
use runtime::{Inbox, create_node};
use ratatui::Frame;
use ratatui::Terminal;
use ratatui::backend::CrosstermBackend;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use ratatui::crossterm::{cursor, execute, terminal};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Cell, Paragraph, Row, Table};

use supervisor::supervisor::{ProcessState, SupervisorStatus};

/// Events kept in [`LiveState`]; older ones are dropped first.
pub const EVENT_LOG_CAPACITY: usize = 200;
/// Time between two frames.
const FRAME_INTERVAL: Duration = Duration::from_millis(100);
/// Longest wait for a key press between two drains of the inboxes.
const INPUT_POLL: Duration = Duration::from_millis(10);
/// Node name of the view in the run's iceoryx2 namespace.
const NODE_NAME: &str = "resmon-live-view";
/// How long [`LiveView::start`] waits for the thread to open its services and the terminal.
const START_TIMEOUT: Duration = Duration::from_secs(10);

// ---------------------------------------------------------------------------------------------
// The model

/// What the view knows about the run before any message arrives.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewSetup {
    pub robot_count: usize,
    pub sensor_count: usize,
    /// Ticks of the scenario.
    pub ticks: u64,
    /// Simulated seconds per tick.
    pub time_step: f64,
    /// Each robot's sensor mask at the start (Γ; bit k = sensor k+1).
    pub initial_sensors: Vec<u32>,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// Where the outputs go (shown in the title).
    pub run_dir: String,
}

impl ViewSetup {
    pub fn from_scenario(scenario: &team_model::Scenario, mode: Mode, run_dir: &Path) -> Self {
        Self {
            robot_count: scenario.robot_count(),
            sensor_count: scenario.team.sensor_count(),
            ticks: scenario.file.team.ticks,
            time_step: scenario.file.team.time_step,
            initial_sensors: scenario.initial_resources.clone(),
            mode: mode.to_string(),
            run_dir: run_dir.display().to_string(),
        }
    }
}

/// One robot as seen by the world, its agent and the base station.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotView {
    /// 1-based id.
    pub id: usize,
    /// Sensors at the start.
    pub initial_sensors: u32,
    /// Sensors the agent considers healthy (its latest status); `None` before its first status.
    pub believed_healthy: Option<u32>,
    /// Sensors that produced data in the latest world tick.
    pub producing: Option<u32>,
    /// The robot's row of Γ in the desired graph.
    pub commanded_sensors: Option<u32>,
    /// One-hop observability from the latest status (`None` before the first tick status).
    pub oho: Option<bool>,
    /// The robot lost OHO at some point of the run.
    pub lost_oho_ever: bool,
    pub lambda_min: Option<f64>,
    /// Bit j: a measurement from robot j+1 arrived for the status tick.
    pub neighbours_heard: u128,
    /// Bit j: edge to robot j+1 in the desired graph.
    pub desired_neighbours: u128,
    /// The controller's QP fell back to a slack/backup solution in the status tick.
    pub qp_fallback: bool,
    /// Tick of the latest status (`None`: no tick status yet).
    pub status_tick: Option<u64>,
    /// The agent's start-up status ("hello") has been seen.
    pub said_hello: bool,
    /// Desired-graph epoch in force at the agent.
    pub epoch: u64,
    pub unacked_reports: u32,
    /// The world commands the robot's body.
    pub body_alive: Option<bool>,
}

impl RobotView {
    fn new(id: usize, initial_sensors: u32) -> Self {
        Self {
            id,
            initial_sensors,
            believed_healthy: None,
            producing: None,
            commanded_sensors: None,
            oho: None,
            lost_oho_ever: false,
            lambda_min: None,
            neighbours_heard: 0,
            desired_neighbours: 0,
            qp_fallback: false,
            status_tick: None,
            said_hello: false,
            epoch: 0,
            unacked_reports: 0,
            body_alive: None,
        }
    }

    /// Sensors the robot started with that its agent considers failed.
    pub fn failed_sensors(&self) -> u32 {
        self.believed_healthy.map_or(0, |h| self.initial_sensors & !h)
    }

    /// Sensors the agent still considers healthy although the world delivered no data for them
    /// in the latest tick (a failure inside the detection debounce).
    pub fn silent_sensors(&self) -> u32 {
        match (self.believed_healthy, self.producing) {
            (Some(h), Some(p)) => self.initial_sensors & h & !p,
            _ => 0,
        }
    }
}

/// The desired graph in force.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphView {
    pub epoch: u64,
    /// Tick of the latest decision (`u64::MAX`: before tick 0).
    pub decided_tick: u64,
    pub phase: Phase,
    /// Tick at which the current phase was first seen (`None`: in force before tick 0).
    pub phase_since: Option<u64>,
    pub last_verdict: Verdict,
    /// Undirected edges of the desired graph.
    pub edges: usize,
    /// Row i = neighbour bits of robot i+1.
    pub adjacency: Vec<u128>,
    /// Γ: row i = sensor mask of robot i+1.
    pub resources: Vec<u32>,
}

/// What an event is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    /// The world stopped delivering a sensor's data (the failure itself).
    SensorSilent,
    /// An agent reports one of its sensors failed.
    FaultDetected,
    /// The base station published a new desired-graph epoch.
    Decision,
    /// The robots realised every desired edge.
    Assembled,
    /// A robot lost or regained one-hop observability.
    Observability,
    /// The supervisor restarted or gave up on a process.
    Process,
}

/// One line of the event log.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveEvent {
    /// Tick it was observed at (`None`: before tick 0).
    pub tick: Option<u64>,
    pub kind: EventKind,
    pub text: String,
}

impl std::fmt::Display for LiveEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.tick {
            Some(t) => write!(f, "tick {t}: {}", self.text),
            None => write!(f, "start: {}", self.text),
        }
    }
}

/// One supervised process.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessView {
    pub name: String,
    pub state: ProcessState,
    pub restarts: u32,
    pub pid: Option<u32>,
    pub gave_up: bool,
    /// Why it last failed, if it did.
    pub last_failure: Option<String>,
}

/// Everything the live view shows: a pure function of the messages and supervisor snapshots
/// fed to it. Messages are expected to be validated (`ipc_types::Validate`) by the caller;
/// indices outside the team are ignored all the same, so no message can make it panic.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveState {
    pub setup: ViewSetup,
    /// Latest world tick.
    pub tick: Option<u64>,
    /// Simulated time of the latest world tick.
    pub time_s: f64,
    /// The world published its final tick.
    pub finished: bool,
    pub robots: Vec<RobotView>,
    pub graph: Option<GraphView>,
    events: VecDeque<LiveEvent>,
    /// In start order.
    pub processes: Vec<ProcessView>,
    pub shutting_down: bool,
    /// A critical process gave up.
    pub supervisor_failed: bool,
    /// Valid messages taken in.
    pub messages_received: u64,
    /// Messages dropped because validation failed.
    pub messages_invalid: u64,
    /// The user asked to stop the run ('q' / Ctrl-C in the view).
    pub stop_requested: bool,
}

fn bits(mask: u128) -> impl Iterator<Item = usize> {
    (0..128).filter(move |j| mask >> j & 1 == 1)
}

fn edge_list(edges: &[(usize, usize)]) -> String {
    edges.iter().map(|(i, j)| format!("{}–{}", i + 1, j + 1)).collect::<Vec<_>>().join(", ")
}

fn phase_name(p: Phase) -> &'static str {
    match p {
        Phase::Monitoring => "monitoring",
        Phase::Planning => "planning",
        Phase::Assembling => "assembling",
    }
}

fn state_name(s: ProcessState) -> &'static str {
    match s {
        ProcessState::NotStarted => "not started",
        ProcessState::Starting => "starting",
        ProcessState::Running => "running",
        ProcessState::BackingOff => "restarting",
        ProcessState::Exited => "exited",
        ProcessState::GaveUp => "gave up",
        ProcessState::Stopped => "stopped",
    }
}

impl LiveState {
    pub fn new(setup: ViewSetup) -> Self {
        let robots = (0..setup.robot_count)
            .map(|i| RobotView::new(i + 1, setup.initial_sensors.get(i).copied().unwrap_or(0)))
            .collect();
        Self {
            setup,
            tick: None,
            time_s: 0.0,
            finished: false,
            robots,
            graph: None,
            events: VecDeque::new(),
            processes: Vec::new(),
            shutting_down: false,
            supervisor_failed: false,
            messages_received: 0,
            messages_invalid: 0,
            stop_requested: false,
        }
    }

    /// The event log in tick order (at most [`EVENT_LOG_CAPACITY`]; events of one tick in arrival
    /// order).
    pub fn events(&self) -> impl DoubleEndedIterator<Item = &LiveEvent> + ExactSizeIterator {
        self.events.iter()
    }

    fn push_event(&mut self, tick: Option<u64>, kind: EventKind, text: String) {
        if self.events.len() == EVENT_LOG_CAPACITY {
            self.events.pop_front();
        }
        // One drain holds several ticks of each message type, so events can arrive out of tick
        // order; `None` (before tick 0) sorts first.
        let at = self.events.iter().rposition(|e| e.tick <= tick).map_or(0, |i| i + 1);
        self.events.insert(at, LiveEvent { tick, kind, text });
    }

    /// A world tick: time, bodies, which sensors produced data.
    pub fn on_world_tick(&mut self, t: &WorldTick) {
        if self.tick.is_some_and(|seen| t.tick < seen) {
            return;
        }
        self.tick = Some(t.tick);
        self.time_s = t.time_s;
        self.finished |= t.flags & WORLD_TICK_FINAL != 0;
        let n = self.robots.len().min(t.robot_count as usize).min(MAX_ROBOTS);
        for i in 0..n {
            let producing = t.readings[i].sensors_with_data;
            let alive = t.alive >> i & 1 == 1;
            let r = &mut self.robots[i];
            let stopped = match r.producing {
                // Only sensors it started with: a body that stops being commanded is no failure.
                Some(before) if alive => before & !producing & r.initial_sensors,
                _ => 0,
            };
            r.producing = Some(producing);
            r.body_alive = Some(alive);
            let id = r.id;
            for k in bits(stopped.into()) {
                self.push_event(Some(t.tick), EventKind::SensorSilent, format!("robot {id}: sensor {} stopped producing data", k + 1));
            }
        }
    }

    /// An agent's status: sensors it believes healthy, OHO, λ_min, neighbours heard, QP mode.
    pub fn on_agent_status(&mut self, s: &AgentStatus) {
        let Some(r) = self.robots.get_mut(s.robot as usize) else { return };
        let hello = s.tick == u64::MAX;
        if !hello && r.status_tick.is_some_and(|seen| s.tick < seen) {
            return;
        }
        let id = r.id;
        let at = if hello { self.tick } else { Some(s.tick) };
        let lost = r.believed_healthy.map_or(0, |before| before & !s.healthy_sensors);
        r.believed_healthy = Some(s.healthy_sensors);
        r.epoch = s.epoch;
        r.unacked_reports = s.unacked_reports;
        let mut oho_change = None;
        if hello {
            r.said_hello = true;
        } else {
            let oho = s.oho != 0;
            oho_change = match r.oho {
                Some(true) if !oho => Some("lost one-hop observability"),
                Some(false) if oho => Some("regained one-hop observability"),
                None if !oho => Some("is not one-hop observable"),
                _ => None,
            };
            r.lost_oho_ever |= !oho;
            r.oho = Some(oho);
            r.status_tick = Some(s.tick);
            r.lambda_min = Some(s.lambda_min);
            r.neighbours_heard = s.neighbours_heard;
            r.qp_fallback = s.qp_fallback != 0;
        }
        for k in bits(lost.into()) {
            self.push_event(at, EventKind::FaultDetected, format!("robot {id} reports sensor {} failed", k + 1));
        }
        if let Some(what) = oho_change {
            self.push_event(at, EventKind::Observability, format!("robot {id} {what}"));
        }
    }

    /// The base station's desired graph: epoch, phase, verdict, edges, Γ.
    pub fn on_desired_graph(&mut self, g: &DesiredGraph) {
        let Ok(phase) = g.phase() else { return };
        let verdict = g.last_verdict().unwrap_or_default();
        if self.graph.as_ref().is_some_and(|cur| g.epoch < cur.epoch) {
            return;
        }
        let n = self.robots.len().min(g.robot_count as usize).min(MAX_ROBOTS);
        let member = |i: usize| if i < n { 1u128 << i } else { 0 };
        let team: u128 = (0..n).map(member).fold(0, |a, b| a | b);
        let adjacency: Vec<u128> = (0..n).map(|i| g.adjacency[i] & team & !member(i)).collect();
        let resources: Vec<u32> = g.resources[..n].to_vec();
        let edges: Vec<(usize, usize)> = (0..n).flat_map(|i| bits(adjacency[i]).filter(move |&j| j > i).map(move |j| (i, j))).collect();
        let decided = (g.decided_tick != u64::MAX).then_some(g.decided_tick);
        for (i, r) in self.robots.iter_mut().enumerate().take(n) {
            r.desired_neighbours = adjacency[i];
            r.commanded_sensors = Some(resources[i]);
        }
        for r in self.robots.iter_mut().skip(n) {
            r.desired_neighbours = 0;
        }
        let previous = self.graph.take();
        let phase_since = match &previous {
            Some(cur) if cur.phase == phase => cur.phase_since,
            _ => decided,
        };
        match &previous {
            None => {
                let text = format!("epoch {} in force: {} desired edges, {}", g.epoch, edges.len(), phase_name(phase));
                self.push_event(decided, EventKind::Decision, text);
            }
            Some(cur) if cur.epoch == g.epoch => {
                if cur.phase == Phase::Assembling && phase == Phase::Monitoring {
                    self.push_event(decided, EventKind::Assembled, format!("epoch {} assembled: every desired edge is realised", g.epoch));
                } else if cur.phase != phase {
                    self.push_event(decided, EventKind::Decision, format!("phase {} → {}", phase_name(cur.phase), phase_name(phase)));
                }
            }
            Some(cur) => {
                let mut parts = Vec::new();
                for (i, &now) in resources.iter().enumerate() {
                    let before = cur.resources.get(i).copied().unwrap_or(0);
                    for k in bits((before & !now).into()) {
                        parts.push(format!("robot {} lost sensor {}", i + 1, k + 1));
                    }
                }
                let had = |i: usize, j: usize| cur.adjacency.get(i).is_some_and(|row| row >> j & 1 == 1);
                let added: Vec<(usize, usize)> = edges.iter().copied().filter(|&(i, j)| !had(i, j)).collect();
                let removed: Vec<(usize, usize)> = (0..cur.adjacency.len())
                    .flat_map(|i| bits(cur.adjacency[i]).filter(move |&j| j > i).map(move |j| (i, j)))
                    .filter(|&(i, j)| i >= n || j >= n || adjacency[i] >> j & 1 == 0)
                    .collect();
                let mut text = format!("epoch {}: {}", g.epoch, verdict.name());
                if !parts.is_empty() {
                    text = format!("{} ⇒ {text}", parts.join(", "));
                }
                if !added.is_empty() {
                    text += &format!("; new edges {}", edge_list(&added));
                }
                if !removed.is_empty() {
                    text += &format!("; dropped {}", edge_list(&removed));
                }
                self.push_event(decided, EventKind::Decision, text);
            }
        }
        self.graph = Some(GraphView {
            epoch: g.epoch,
            decided_tick: g.decided_tick,
            phase,
            phase_since,
            last_verdict: verdict,
            edges: edges.len(),
            adjacency,
            resources,
        });
    }

    /// A supervisor snapshot: per-process state and restarts; restarts and give-ups are logged.
    pub fn on_supervisor(&mut self, status: &SupervisorStatus) {
        let mut fresh = Vec::with_capacity(status.processes.len());
        let mut events = Vec::new();
        for p in &status.processes {
            let before = self.processes.iter().find(|q| q.name == p.name);
            let (restarts_before, gave_up_before) = before.map_or((0, false), |q| (q.restarts, q.gave_up));
            let failure = p.last_failure.as_ref().map(|f| format!("{f:?}"));
            if p.restarts > restarts_before {
                let why = failure.as_deref().map(|f| format!(" after {f}")).unwrap_or_default();
                events.push(format!("{} restarted (restart {}){why}", p.name, p.restarts));
            }
            if p.gave_up && !gave_up_before {
                events.push(format!("supervisor gave up on {} after {} restarts", p.name, p.restarts));
            }
            fresh.push(ProcessView { name: p.name.clone(), state: p.state, restarts: p.restarts, pid: p.pid, gave_up: p.gave_up, last_failure: failure });
        }
        self.processes = fresh;
        self.shutting_down = status.shutting_down;
        self.supervisor_failed = status.failed;
        for text in events {
            self.push_event(self.tick, EventKind::Process, text);
        }
    }

    /// The supervised process of robot `id` (named `agent-<id>` by the launch files).
    pub fn agent_process(&self, id: usize) -> Option<&ProcessView> {
        let name = agent_process(id);
        self.processes.iter().find(|p| p.name == name)
    }

    /// Processes that are not one robot's agent.
    pub fn other_processes(&self) -> impl Iterator<Item = &ProcessView> {
        let agents: Vec<String> = self.robots.iter().map(|r| agent_process(r.id)).collect();
        self.processes.iter().filter(move |p| !agents.contains(&p.name))
    }
}

// ---------------------------------------------------------------------------------------------
// Rendering

fn phase_style(p: Phase) -> Style {
    let color = match p {
        Phase::Monitoring => Color::Green,
        Phase::Planning => Color::Yellow,
        Phase::Assembling => Color::Magenta,
    };
    Style::new().fg(color).add_modifier(Modifier::BOLD)
}

fn process_style(p: &ProcessView) -> Style {
    match p.state {
        ProcessState::Running | ProcessState::Exited => Style::new().fg(Color::Green),
        ProcessState::Starting | ProcessState::BackingOff | ProcessState::NotStarted => Style::new().fg(Color::Yellow),
        ProcessState::GaveUp => Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
        ProcessState::Stopped => Style::new().fg(Color::Gray),
    }
}

fn process_label(p: &ProcessView) -> String {
    if p.restarts > 0 { format!("{} (r{})", state_name(p.state), p.restarts) } else { state_name(p.state).to_string() }
}

fn progress_bar(done: u64, total: u64, width: usize) -> String {
    let filled = if total == 0 { 0 } else { ((done.min(total) as f64 / total as f64) * width as f64).round() as usize };
    format!("[{}{}]", "█".repeat(filled), "·".repeat(width - filled.min(width)))
}

fn header_lines(s: &LiveState) -> Vec<Line<'static>> {
    let total = s.setup.ticks;
    let done = s.tick.map_or(0, |t| (t + 1).min(total));
    let status = if s.finished {
        Span::styled("finished", Style::new().fg(Color::Green).add_modifier(Modifier::BOLD))
    } else if s.shutting_down || s.stop_requested {
        Span::styled("shutting down", Style::new().fg(Color::Yellow).add_modifier(Modifier::BOLD))
    } else if s.tick.is_none() {
        Span::styled("starting", Style::new().fg(Color::Yellow))
    } else {
        Span::styled("running", Style::new().fg(Color::Green))
    };
    let tick = s.tick.map_or("–".to_string(), |t| t.to_string());
    let oho = s.robots.iter().filter(|r| r.oho == Some(true)).count();
    let first = Line::from(vec![
        Span::styled(format!("tick {tick}/{total}"), Style::new().add_modifier(Modifier::BOLD)),
        Span::raw(format!("  t = {:.2} s / {:.2} s  ", s.time_s, total as f64 * s.setup.time_step)),
        Span::styled(progress_bar(done, total, 24), Style::new().fg(Color::Cyan)),
        Span::raw(format!(" {:3.0}%  ", if total == 0 { 0.0 } else { 100.0 * done as f64 / total as f64 })),
        status,
        Span::raw(format!("   one-hop observable: {oho}/{} robots", s.robots.len())),
    ]);
    let second = match &s.graph {
        None => Line::from(Span::styled("desired graph: none received yet", Style::new().fg(Color::Yellow))),
        Some(g) => {
            let decided = if g.decided_tick == u64::MAX { "before tick 0".to_string() } else { format!("tick {}", g.decided_tick) };
            let since = g.phase_since.map(|t| format!(" since tick {t}")).unwrap_or_default();
            Line::from(vec![
                Span::raw("phase "),
                Span::styled(phase_name(g.phase).to_uppercase(), phase_style(g.phase)),
                Span::raw(format!("{since}   epoch {} ({} desired edges, decided {decided})   last verdict {}", g.epoch, g.edges, g.last_verdict.name())),
            ])
        }
    };
    vec![first, second]
}

fn sensor_spans(r: &RobotView, sensor_count: usize) -> (Line<'static>, Line<'static>) {
    let failed = r.failed_sensors();
    let silent = r.silent_sensors();
    let mut healthy = Vec::new();
    let mut lost = Vec::new();
    for k in 0..sensor_count.min(32) {
        let bit = 1u32 << k;
        if r.initial_sensors & bit == 0 {
            continue;
        }
        if failed & bit != 0 {
            lost.push(Span::styled(format!("{} ", k + 1), Style::new().fg(Color::Red).add_modifier(Modifier::BOLD)));
        } else if silent & bit != 0 {
            // No data from the world, not yet detected by the agent.
            healthy.push(Span::styled(format!("{}? ", k + 1), Style::new().fg(Color::Yellow)));
        } else {
            healthy.push(Span::styled(format!("{} ", k + 1), Style::new().fg(Color::Green)));
        }
    }
    (Line::from(healthy), Line::from(lost))
}

fn robot_row(s: &LiveState, r: &RobotView) -> Row<'static> {
    let (healthy, failed) = sensor_spans(r, s.setup.sensor_count);
    let oho = match r.oho {
        Some(true) => Cell::from(Span::styled("yes", Style::new().fg(Color::Green))),
        Some(false) => Cell::from(Span::styled("NO", Style::new().fg(Color::Red).add_modifier(Modifier::BOLD))),
        None => Cell::from("–"),
    };
    let lambda = r.lambda_min.map_or("–".to_string(), |l| format!("{l:.2e}"));
    let heard = Line::from(
        bits(r.neighbours_heard | r.desired_neighbours)
            .map(|j| {
                let style = if r.neighbours_heard >> j & 1 == 0 {
                    // Desired but not heard: the edge is not realised (yet).
                    Style::new().fg(Color::Yellow).add_modifier(Modifier::DIM)
                } else {
                    Style::new()
                };
                let mark = if r.neighbours_heard >> j & 1 == 0 { "?" } else { "" };
                Span::styled(format!("{}{mark} ", j + 1), style)
            })
            .collect::<Vec<_>>(),
    );
    let qp = if r.qp_fallback { Cell::from(Span::styled("FALLBACK", Style::new().fg(Color::Yellow).add_modifier(Modifier::BOLD))) } else { Cell::from("ok") };
    let lagging = matches!((s.tick, r.status_tick), (Some(w), Some(a)) if w > a + 1);
    let tick = match r.status_tick {
        Some(t) => Cell::from(Span::styled(t.to_string(), if lagging { Style::new().fg(Color::Yellow) } else { Style::new() })),
        None if r.said_hello => Cell::from("hello"),
        None => Cell::from("–"),
    };
    let agent = match s.agent_process(r.id) {
        Some(p) => Cell::from(Span::styled(process_label(p), process_style(p))),
        None => Cell::from("–"),
    };
    let id_style = if r.lost_oho_ever { Style::new().add_modifier(Modifier::BOLD) } else { Style::new() };
    Row::new(vec![
        Cell::from(Span::styled(r.id.to_string(), id_style)),
        Cell::from(healthy),
        Cell::from(failed),
        oho,
        Cell::from(lambda),
        Cell::from(heard),
        qp,
        tick,
        agent,
    ])
}

fn robots_table(s: &LiveState) -> Table<'static> {
    let sensors_width = (s.setup.sensor_count.min(32) * 2 + 2) as u16;
    let header = Row::new(["robot", "healthy", "failed", "OHO", "λmin", "neighbours heard", "QP", "tick", "agent"])
        .style(Style::new().add_modifier(Modifier::BOLD | Modifier::UNDERLINED));
    let widths = [
        Constraint::Length(5),
        Constraint::Length(sensors_width.max(7)),
        Constraint::Length((sensors_width - 2).max(6)),
        Constraint::Length(3),
        Constraint::Length(8),
        Constraint::Fill(1),
        Constraint::Length(8),
        Constraint::Length(5),
        Constraint::Length(15),
    ];
    Table::new(s.robots.iter().map(|r| robot_row(s, r)).collect::<Vec<_>>(), widths)
        .header(header)
        .block(Block::bordered().title(" robots ").title_bottom(" ?: sensor without data, fault not yet reported · neighbour desired, not heard "))
}

fn event_style(kind: EventKind) -> Style {
    match kind {
        EventKind::SensorSilent => Style::new().fg(Color::Yellow),
        EventKind::FaultDetected => Style::new().fg(Color::Red),
        EventKind::Decision => Style::new().fg(Color::Cyan),
        EventKind::Assembled => Style::new().fg(Color::Green),
        EventKind::Observability => Style::new().fg(Color::Magenta),
        EventKind::Process => Style::new().fg(Color::LightRed),
    }
}

fn events_panel(s: &LiveState, area: Rect) -> Paragraph<'static> {
    let rows = area.height.saturating_sub(2) as usize;
    let recent: Vec<Line<'static>> = s
        .events()
        .rev()
        .take(rows)
        .rev()
        .map(|e| {
            let tick = e.tick.map_or("start".to_string(), |t| format!("{t:>5}"));
            Line::from(vec![Span::styled(format!("{tick} "), Style::new().add_modifier(Modifier::DIM)), Span::styled(e.text.clone(), event_style(e.kind))])
        })
        .collect();
    Paragraph::new(recent).block(Block::bordered().title(" recent faults and decisions "))
}

fn processes_table(s: &LiveState) -> Table<'static> {
    let mut rows: Vec<Row<'static>> = s
        .other_processes()
        .map(|p| {
            Row::new(vec![
                Cell::from(p.name.clone()),
                Cell::from(Span::styled(state_name(p.state), process_style(p))),
                Cell::from(p.restarts.to_string()),
                Cell::from(p.last_failure.clone().unwrap_or_default()),
            ])
        })
        .collect();
    let agents: Vec<&ProcessView> = s.robots.iter().filter_map(|r| s.agent_process(r.id)).collect();
    if !agents.is_empty() {
        let running = agents.iter().filter(|p| p.state == ProcessState::Running).count();
        let restarts: u32 = agents.iter().map(|p| p.restarts).sum();
        let given_up = agents.iter().filter(|p| p.gave_up).count();
        let style = if given_up > 0 { Style::new().fg(Color::Red) } else if restarts > 0 { Style::new().fg(Color::Yellow) } else { Style::new() };
        rows.push(Row::new(vec![
            Cell::from("agents"),
            Cell::from(Span::styled(format!("{running}/{} running", agents.len()), style)),
            Cell::from(restarts.to_string()),
            Cell::from(if given_up > 0 { format!("{given_up} given up") } else { String::new() }),
        ]));
    }
    let title = if s.supervisor_failed { " processes — a critical process gave up " } else if s.shutting_down { " processes — shutting down " } else { " processes " };
    let header = Row::new(["process", "state", "restarts", "last failure"]).style(Style::new().add_modifier(Modifier::BOLD | Modifier::UNDERLINED));
    Table::new(rows, [Constraint::Length(13), Constraint::Length(13), Constraint::Length(8), Constraint::Fill(1)])
        .header(header)
        .block(Block::bordered().title(title))
}

fn footer_line(s: &LiveState) -> Line<'static> {
    let keys = if s.stop_requested { "stopping the run…".to_string() } else { "q or Ctrl-C: stop the run".to_string() };
    Line::from(vec![
        Span::styled(keys, Style::new().add_modifier(Modifier::BOLD)),
        Span::raw(format!("   {} messages, {} invalid   outputs in {}", s.messages_received, s.messages_invalid, s.setup.run_dir)),
    ])
}

/// Draws the whole view into `frame`; any size works (content that does not fit is clipped).
pub fn render(state: &LiveState, frame: &mut Frame) {
    let area = frame.area();
    let robot_rows = u16::try_from(state.robots.len()).unwrap_or(u16::MAX).saturating_add(3);
    let [header, robots, bottom, footer] = Layout::vertical([Constraint::Length(4), Constraint::Length(robot_rows), Constraint::Min(4), Constraint::Length(1)]).areas(area);
    let title = format!(" resmon run — {} — {} robots ", state.setup.mode, state.setup.robot_count);
    frame.render_widget(Paragraph::new(header_lines(state)).block(Block::bordered().title(title)), header);
    frame.render_widget(robots_table(state), robots);
    let [events, processes] = Layout::horizontal([Constraint::Percentage(62), Constraint::Percentage(38)]).areas(bottom);
    frame.render_widget(events_panel(state, events), events);
    frame.render_widget(processes_table(state), processes);
    frame.render_widget(Paragraph::new(footer_line(state)), footer);
}

// ---------------------------------------------------------------------------------------------
// The terminal

/// Whether this process has the terminal in raw mode / the alternate screen right now.
static TERMINAL_ACTIVE: AtomicBool = AtomicBool::new(false);
static PANIC_HOOK: Once = Once::new();

/// Leaves raw mode and the alternate screen and shows the cursor, once per entry.
fn restore_terminal() {
    if TERMINAL_ACTIVE.swap(false, Ordering::SeqCst) {
        let _ = terminal::disable_raw_mode();
        let _ = execute!(io::stdout(), terminal::LeaveAlternateScreen, cursor::Show);
    }
}

/// The terminal in raw mode on the alternate screen; dropping it restores the terminal.
struct TerminalGuard {
    terminal: Terminal<CrosstermBackend<Stdout>>,
}

impl TerminalGuard {
    fn enter() -> io::Result<Self> {
        PANIC_HOOK.call_once(|| {
            let previous = std::panic::take_hook();
            std::panic::set_hook(Box::new(move |info| {
                // Restore first, so the panic message lands on a usable terminal.
                restore_terminal();
                previous(info);
            }));
        });
        terminal::enable_raw_mode()?;
        TERMINAL_ACTIVE.store(true, Ordering::SeqCst);
        let entered = execute!(io::stdout(), terminal::EnterAlternateScreen, cursor::Hide).and_then(|()| Terminal::new(CrosstermBackend::new(io::stdout())));
        match entered {
            Ok(terminal) => Ok(Self { terminal }),
            Err(e) => {
                restore_terminal();
                Err(e)
            }
        }
    }
}

impl Drop for TerminalGuard {
    fn drop(&mut self) {
        restore_terminal();
    }
}

/// Keys that stop the run: q, and Ctrl-C (a key press in raw mode, not a signal).
fn is_stop_key(k: &KeyEvent) -> bool {
    k.kind == KeyEventKind::Press
        && match k.code {
            KeyCode::Char('q') | KeyCode::Char('Q') => true,
            KeyCode::Char('c') | KeyCode::Char('C') => k.modifiers.contains(KeyModifiers::CONTROL),
            _ => false,
        }
}

/// Whether SIGINT is caught by a handler (with the default action, SIGINT would kill this
/// process with the terminal still in raw mode).
fn sigint_is_handled() -> bool {
    // SAFETY: queries the current action only; `current` is a valid out-parameter.
    unsafe {
        let mut current: libc::sigaction = std::mem::zeroed();
        libc::sigaction(libc::SIGINT, std::ptr::null(), &mut current) == 0 && current.sa_sigaction != libc::SIG_DFL && current.sa_sigaction != libc::SIG_IGN
    }
}

/// Sends SIGINT to this process: the same path as Ctrl-C outside raw mode.
fn request_graceful_stop() -> io::Result<()> {
    // SAFETY: kill has no memory-safety preconditions.
    if unsafe { libc::kill(libc::getpid(), libc::SIGINT) } == 0 { Ok(()) } else { Err(io::Error::last_os_error()) }
}

// ---------------------------------------------------------------------------------------------
// The view thread

/// Why the live view could not start or stopped early.
#[derive(Debug, thiserror::Error)]
pub enum LiveViewError {
    #[error("SIGINT is not handled (call supervisor::install_signal_handlers first): 'q' could not stop the run gracefully")]
    NoSignalHandler,
    #[error("cannot subscribe to the run: {0}")]
    Subscribe(String),
    #[error("terminal: {0}")]
    Terminal(#[from] io::Error),
    #[error("the terminal was restored by a panic elsewhere")]
    TerminalLost,
    #[error("cannot start the view thread: {0}")]
    Thread(io::Error),
    #[error("the view thread did not start within {0:?}")]
    StartTimeout(Duration),
    #[error("the view thread panicked")]
    Panicked,
}

/// The run's messages the view follows: one passive iceoryx2 node with a subscriber each on
/// `WorldTick`, `AgentStatus` and `DesiredGraph`. Its ports are not `Send`: use it on the thread
/// that opened it.
pub struct LiveFeed {
    ctx: ValidationContext,
    ticks: Inbox<WorldTick>,
    statuses: Inbox<AgentStatus>,
    graphs: Inbox<DesiredGraph>,
    // Dropped last: the ports above belong to it.
    _node: Node<ipc::Service>,
}

impl LiveFeed {
    /// Subscribes to the run `prefix` (sized and validated by `ctx`, as every process of the run).
    pub fn open(prefix: &str, ctx: &ValidationContext) -> Result<Self, LiveViewError> {
        let fail = |e: &dyn std::fmt::Display| LiveViewError::Subscribe(e.to_string());
        let config = iceoryx2_config(prefix, ctx.robot_count()).map_err(|e| fail(&e))?;
        let names = ServiceNames::new(prefix).map_err(|e| fail(&e))?;
        let node = create_node(&config, NODE_NAME).map_err(|e| fail(&e))?;
        Ok(Self {
            ctx: *ctx,
            ticks: Inbox::create(&node, &names, ctx).map_err(|e| fail(&e))?,
            statuses: Inbox::create(&node, &names, ctx).map_err(|e| fail(&e))?,
            graphs: Inbox::create(&node, &names, ctx).map_err(|e| fail(&e))?,
            _node: node,
        })
    }

    /// Takes every queued message (each validated by the inbox; invalid ones are counted and
    /// dropped) into `state`.
    pub fn drain_into(&self, state: &mut LiveState) {
        // In the order of one tick of the protocol: world, agents, base station.
        self.ticks.drain(&self.ctx, |t| state.on_world_tick(t));
        self.statuses.drain(&self.ctx, |s| state.on_agent_status(s));
        self.graphs.drain(&self.ctx, |g| state.on_desired_graph(g));
        let (g, t, s) = (self.graphs.stats(), self.ticks.stats(), self.statuses.stats());
        state.messages_received = g.delivered + t.delivered + s.delivered;
        state.messages_invalid = g.invalid + t.invalid + s.invalid;
    }
}

/// What the owner hands to the view thread.
struct Shared {
    stop: AtomicBool,
    latest_status: Mutex<Option<SupervisorStatus>>,
}

/// What the view thread leaves behind.
struct Outcome {
    state: LiveState,
    error: Option<LiveViewError>,
}

fn run_view(state: &mut LiveState, sources: &LiveFeed, guard: &mut TerminalGuard, shared: &Shared) -> Result<(), LiveViewError> {
    let mut last_draw: Option<Instant> = None;
    loop {
        sources.drain_into(state);
        if let Some(status) = shared.latest_status.lock().unwrap_or_else(|p| p.into_inner()).take() {
            state.on_supervisor(&status);
        }
        if shared.stop.load(Ordering::SeqCst) {
            return Ok(());
        }
        if !TERMINAL_ACTIVE.load(Ordering::SeqCst) {
            return Err(LiveViewError::TerminalLost);
        }
        if last_draw.is_none_or(|t| t.elapsed() >= FRAME_INTERVAL) {
            guard.terminal.draw(|frame| render(state, frame))?;
            last_draw = Some(Instant::now());
        }
        if event::poll(INPUT_POLL)? {
            match event::read()? {
                Event::Key(k) if is_stop_key(&k) => {
                    // A second press skips the remaining grace periods, as a second Ctrl-C does.
                    state.stop_requested = true;
                    request_graceful_stop()?;
                    last_draw = None;
                }
                Event::Resize(..) => last_draw = None,
                _ => {}
            }
        }
    }
}

/// The live view of one run: a thread that subscribes to the run and owns the terminal.
pub struct LiveView {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<Outcome>>,
    last_sent: Option<SupervisorStatus>,
}

impl LiveView {
    /// Starts the view of the run `prefix` when `wanted` and stdout is a terminal; `None`
    /// otherwise, and (with a note on stderr) when it cannot start: the caller then shows its
    /// plain progress instead.
    pub fn start_if_terminal(wanted: bool, prefix: &str, scenario: &team_model::Scenario, mode: Mode, run_dir: &Path) -> Option<Self> {
        use std::io::IsTerminal;
        if !wanted || !io::stdout().is_terminal() {
            return None;
        }
        let ctx = match runtime::shell::validation_context(scenario) {
            Ok(ctx) => ctx,
            Err(e) => {
                eprintln!("resmon run: no live view: {e}");
                return None;
            }
        };
        match Self::start(ViewSetup::from_scenario(scenario, mode, run_dir), prefix, ctx) {
            Ok(view) => Some(view),
            Err(e) => {
                eprintln!("resmon run: no live view: {e}");
                None
            }
        }
    }

    /// Opens the subscriptions, then takes over the terminal; returns once both are done.
    /// Requires a SIGINT handler ([`supervisor::supervisor::install_signal_handlers`]).
    pub fn start(setup: ViewSetup, prefix: &str, ctx: ValidationContext) -> Result<Self, LiveViewError> {
        if !sigint_is_handled() {
            return Err(LiveViewError::NoSignalHandler);
        }
        let shared = Arc::new(Shared { stop: AtomicBool::new(false), latest_status: Mutex::new(None) });
        let (ready_tx, ready_rx) = crossbeam::channel::bounded::<Result<(), LiveViewError>>(1);
        let thread_shared = Arc::clone(&shared);
        let prefix = prefix.to_string();
        let thread = std::thread::Builder::new()
            .name("live-view".into())
            .spawn(move || {
                let mut state = LiveState::new(setup);
                // iceoryx2 ports are not Send: they live on this thread.
                let opened = LiveFeed::open(&prefix, &ctx).and_then(|sources| Ok((sources, TerminalGuard::enter()?)));
                let (sources, mut guard) = match opened {
                    Ok(v) => v,
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return Outcome { state, error: None };
                    }
                };
                let _ = ready_tx.send(Ok(()));
                let result = run_view(&mut state, &sources, &mut guard, &thread_shared);
                drop(guard);
                Outcome { state, error: result.err() }
            })
            .map_err(LiveViewError::Thread)?;
        let mut view = Self { shared, thread: Some(thread), last_sent: None };
        match ready_rx.recv_timeout(START_TIMEOUT) {
            Ok(Ok(())) => Ok(view),
            Ok(Err(e)) => {
                view.stop_thread();
                Err(e)
            }
            Err(_) => {
                view.stop_thread();
                Err(LiveViewError::StartTimeout(START_TIMEOUT))
            }
        }
    }

    /// Hands a supervisor snapshot to the view (only when it changed). Never blocks on the
    /// view: it may be called with the supervisor's status lock held.
    pub fn show(&mut self, status: &SupervisorStatus) {
        if self.last_sent.as_ref() == Some(status) {
            return;
        }
        if let Ok(mut slot) = self.shared.latest_status.try_lock() {
            *slot = Some(status.clone());
            self.last_sent = Some(status.clone());
        }
    }

    fn stop_thread(&mut self) -> Option<Outcome> {
        self.shared.stop.store(true, Ordering::SeqCst);
        let thread = self.thread.take()?;
        match thread.join() {
            Ok(outcome) => Some(outcome),
            Err(_) => {
                // The panic hook restored the terminal already; this only makes sure.
                restore_terminal();
                None
            }
        }
    }

    /// Stops the view, restores the terminal, and prints the event log (faults, decisions,
    /// restarts) so it stays in the scrollback. Returns the final state.
    pub fn finish(mut self, status: &SupervisorStatus) -> Result<LiveState, LiveViewError> {
        self.show(status);
        let outcome = self.stop_thread().ok_or(LiveViewError::Panicked)?;
        for event in outcome.state.events() {
            println!("  {event}");
        }
        match outcome.error {
            Some(e) => Err(e),
            None => Ok(outcome.state),
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.stop_thread();
    }
}
