//! The team as a 3D scene, in Foxglove's well-known schemas (protobuf), built from the messages a
//! recording holds: the same bytes go into `run.mcap` and, with `resmon run --foxglove`, to the
//! live server ([`crate::live`]). Free of IO: captures in, encoded scene messages out.
//!
//! A tick's scene is complete once the tick's truth, every alive robot's status of that tick
//! (they come after the world's tick) and, while the base station keeps up, its graph of the tick
//! are in; or once the world is [`SCENE_TICK_LAG`] ticks further on; or at the end.
//! It shows the state after the tick: poses and truth of the tick, each robot's status of the
//! tick, the desired graph the base station published with `decided_tick` at or before it.
//!
//! Channels (all stamped with simulated time, like the resmon topics):
//! - `/tf` (`foxglove.FrameTransforms`): `world` → `robot_<i>` (pose) and `world` → `drone_<k>`;
//! - `/scene/team` (`foxglove.SceneUpdate`): robots (body, heading, id), drones, the arena and the
//!   communication graph's edges by [`EdgeState`];
//! - `/scene/sensors` (`foxglove.SceneUpdate`): each robot's pie of the sensors it started with,
//!   greyed when failed, in the robot's own frame: sent when a robot's sensors change and with
//!   what changes rarely, not every tick (the pies are most of a scene's bytes);
//! - `/scene/robots`, `/scene/drones` (`foxglove.PosesInFrame`): the robots' poses, the drones'
//!   true positions; `/scene/robot_<i>/estimate`: robot i's estimate of the drones;
//! - `/scene/robot_<i>/delta_disk` (`foxglove.SceneUpdate`): robot i's Δ-disk, in its own frame;
//! - `/scene/metrics` (JSON): per robot λ_min(O_i), estimation error, OHO; the phase;
//! - `/scene/events` (`foxglove.Log`): fault reports and the base station's decisions.

use crate::json::{AgentStatusJson, DecisionJson, DesiredGraphJson, FaultReportJson, WorldTickJson};
use crate::recording::tick_time_ns;
use crate::{Captured, Payload};
use foxglove::messages::{
    ArrowPrimitive, Color, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive, Log, Point3, Pose, PosesInFrame, Quaternion,
    SceneEntity, SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, TriangleListPrimitive, Vector3, line_primitive, log,
};
use foxglove::{Encode, Schema};
use runtime::records::BaseRecord;
use serde::Serialize;
use std::collections::{BTreeMap, VecDeque};
use team_model::Scenario;
use team_model::exogenous::axis_errors;

/// How many ticks the world may be ahead of a tick whose statuses are not all in before its
/// scene goes out anyway (an agent dead or late): a second of the paper's run. The recorder
/// receives a few world ticks ahead of the statuses when it drains late, so this is well above
/// the lockstep world's lead on the recorder.
pub const SCENE_TICK_LAG: u64 = 30;
/// The fixed frame of the scene.
pub const WORLD_FRAME: &str = "world";
/// Metadata key of the scene channels naming the robot a per-robot channel belongs to.
const ROBOT_KEY: &str = "robot";

/// Ticks between two sends of what changes rarely (the arena, the Δ-disks, the pies), so that a viewer
/// that seeks or connects late still gets them within a second of the paper's run.
const STATIC_EVERY_TICKS: u64 = 30;

/// Robotarium GRITSbot-sized bodies and Crazyflie-sized drones, in metres.
const ROBOT_RADIUS: f64 = 0.055;
const ROBOT_HEIGHT: f64 = 0.04;
const DRONE_DIAMETER: f64 = 0.07;
/// Triangles per sector of a robot's pie.
const PIE_STEPS: usize = 12;
/// Height of the drawn edges above the floor, so that they are not hidden by it.
const EDGE_Z: f64 = 0.01;

/// The categorical palette of the scene and of the run's figures (matplotlib's tab10, its grey
/// darkened so that it is not taken for a failed sensor).
pub const PALETTE: [[u8; 3]; 10] = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75], [227, 119, 194], [35, 35, 35], [188, 189, 34], [23, 190, 207]];
/// The colour of a failed sensor (bluish, so that no anti-aliased black text in a figure makes it).
pub const FAILED_SENSOR_RGB: [u8; 3] = [198, 200, 210];
/// The colour of edges added by the latest reconfiguration, as in the paper's Fig. 5.
pub const ADDED_EDGE_RGB: [u8; 3] = PALETTE[3];

/// The colour of sensor `k` (0-based), that of the paper's Fig. 5 pie charts: for the first
/// eight none is red (added edges) or grey (failed); beyond, the hue turns by the golden angle.
pub fn sensor_rgb(k: usize) -> [u8; 3] {
    const SENSORS: [usize; 8] = [0, 1, 2, 4, 9, 5, 6, 8];
    SENSORS.get(k).map(|&c| PALETTE[c]).unwrap_or_else(|| hsv_rgb((k as f64 * 137.508) % 360.0, 0.65, 0.85))
}

/// The colour of robot `i` (0-based), that of its time plots.
pub fn robot_rgb(i: usize) -> [u8; 3] {
    PALETTE.get(i).copied().unwrap_or_else(|| hsv_rgb((i as f64 * 137.508) % 360.0, 0.65, 0.8))
}

fn hsv_rgb(h: f64, s: f64, v: f64) -> [u8; 3] {
    let c = v * s;
    let x = c * (1.0 - ((h / 60.0) % 2.0 - 1.0).abs());
    let (r, g, b) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [((r + m) * 255.0).round() as u8, ((g + m) * 255.0).round() as u8, ((b + m) * 255.0).round() as u8]
}

/// How an edge of the desired graph is drawn at a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum EdgeState {
    /// Its robots heard each other at this tick (the edge is within Δ and used).
    InForce,
    /// Desired but not heard: out of range, the robots drive to it.
    Assembling,
    /// Added by the latest reconfiguration and not yet heard.
    Added,
}

impl EdgeState {
    pub const ALL: [EdgeState; 3] = [EdgeState::InForce, EdgeState::Assembling, EdgeState::Added];

    /// The id of the line entity drawing the edges in this state.
    pub fn entity_id(self) -> &'static str {
        match self {
            EdgeState::InForce => "edges/in_force",
            EdgeState::Assembling => "edges/assembling",
            EdgeState::Added => "edges/added",
        }
    }

    fn rgba(self) -> Color {
        match self {
            EdgeState::InForce => rgba([60, 60, 70], 1.0),
            EdgeState::Assembling => rgba([255, 160, 0], 1.0),
            EdgeState::Added => rgba(ADDED_EDGE_RGB, 1.0),
        }
    }
}

/// What a scene channel carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneTopic {
    Transforms,
    Team,
    Sensors,
    Robots,
    Drones,
    Estimate(usize),
    DeltaDisk(usize),
    Metrics,
    Events,
}

impl SceneTopic {
    /// The MCAP topic (robots 1-based).
    pub fn topic(self) -> String {
        match self {
            SceneTopic::Transforms => "/tf".into(),
            SceneTopic::Team => "/scene/team".into(),
            SceneTopic::Sensors => "/scene/sensors".into(),
            SceneTopic::Robots => "/scene/robots".into(),
            SceneTopic::Drones => "/scene/drones".into(),
            SceneTopic::Estimate(i) => format!("/scene/robot_{}/estimate", i + 1),
            SceneTopic::DeltaDisk(i) => format!("/scene/robot_{}/delta_disk", i + 1),
            SceneTopic::Metrics => "/scene/metrics".into(),
            SceneTopic::Events => "/scene/events".into(),
        }
    }

    fn schema(self) -> Schema {
        let s = match self {
            SceneTopic::Transforms => FrameTransforms::get_schema(),
            SceneTopic::Team | SceneTopic::Sensors | SceneTopic::DeltaDisk(_) => SceneUpdate::get_schema(),
            SceneTopic::Robots | SceneTopic::Drones | SceneTopic::Estimate(_) => PosesInFrame::get_schema(),
            SceneTopic::Metrics => Some(metrics_schema()),
            SceneTopic::Events => Log::get_schema(),
        };
        s.expect("Foxglove's well-known schemas have a schema")
    }

    fn encoding(self) -> &'static str {
        if self == SceneTopic::Metrics { "json" } else { "protobuf" }
    }

    fn robot(self) -> Option<usize> {
        match self {
            SceneTopic::Estimate(i) | SceneTopic::DeltaDisk(i) => Some(i),
            _ => None,
        }
    }
}

/// One channel of the scene: its topic, schema and message encoding.
#[derive(Debug, Clone)]
pub struct SceneChannel {
    pub topic: String,
    pub schema: Schema,
    pub message_encoding: &'static str,
    /// `robot` = the 1-based id, on per-robot channels.
    pub metadata: BTreeMap<String, String>,
}

/// One encoded scene message.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneMessage {
    /// Index into [`SceneBuilder::channels`].
    pub channel: usize,
    /// Its simulated time in ticks.
    pub tick: u64,
    pub data: Vec<u8>,
}

/// `/scene/metrics`: one tick's plot-friendly figures.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct MetricsJson {
    pub tick: u64,
    pub time_s: f64,
    /// The base station's phase ("monitoring", "planning", "assembling").
    pub phase: String,
    /// In id order, every robot of the team.
    pub robots: Vec<RobotMetricsJson>,
}

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct RobotMetricsJson {
    pub robot: usize,
    pub alive: bool,
    /// From the robot's status of this tick; `null` without one.
    pub oho: Option<bool>,
    pub lambda_min: Option<f64>,
    /// Mean absolute error of its estimate, over the axes (and the x, y, z errors over the drones).
    pub error: Option<f64>,
    pub error_xyz: Option<[f64; 3]>,
}

fn metrics_schema() -> Schema {
    let opt_number = serde_json::json!({ "type": ["number", "null"] });
    let schema = serde_json::json!({
        "type": "object",
        "description": "One tick's plot-friendly figures of the team",
        "properties": {
            "tick": { "type": "integer", "minimum": 0 },
            "time_s": { "type": "number" },
            "phase": { "type": "string", "enum": crate::json::PHASES },
            "robots": { "type": "array", "items": {
                "type": "object",
                "properties": {
                    "robot": { "type": "integer", "minimum": 1 },
                    "alive": { "type": "boolean" },
                    "oho": { "type": ["boolean", "null"] },
                    "lambda_min": opt_number,
                    "error": opt_number,
                    "error_xyz": { "type": ["array", "null"], "items": { "type": "number" }, "minItems": 3, "maxItems": 3 }
                },
                "required": ["robot", "alive", "oho", "lambda_min", "error", "error_xyz"]
            }}
        },
        "required": ["tick", "time_s", "phase", "robots"]
    });
    Schema::new("resmon.SceneMetrics", "jsonschema", serde_json::to_vec(&schema).expect("a JSON value serialises"))
}

/// What the scene keeps of the team's layout.
#[derive(Debug, Clone)]
struct Layout {
    robots: usize,
    drones: usize,
    delta: f64,
    arena: [f64; 4],
    time_step: f64,
    drone_state: Option<usize>,
    initial_sensors: Vec<Vec<usize>>,
    initial_edges: Vec<[usize; 2]>,
}

/// A tick waiting for its messages: a robot's status or the truth may come before the world's
/// tick (the recorder drains the ticks first, and the tick may be sent meanwhile).
#[derive(Debug, Clone)]
struct Frame {
    world: Option<WorldTickJson>,
    truth: Option<Vec<f64>>,
    statuses: Vec<Option<AgentStatusJson>>,
}

/// A desired graph as it was published, and the edges its epoch added to the previous one's.
#[derive(Debug, Clone)]
struct GraphState {
    graph: DesiredGraphJson,
    added: Vec<[usize; 2]>,
}

/// Turns captures into scene messages; see the module documentation.
pub struct SceneBuilder {
    layout: Layout,
    channels: Vec<SceneChannel>,
    index: BTreeMap<String, usize>,
    frames: BTreeMap<u64, Frame>,
    /// Graphs by decided tick (`None` = before tick 0 sorts first), newest epoch last.
    graphs: Vec<GraphState>,
    /// Each robot's newest status, for what a tick without one shows.
    latest: Vec<Option<AgentStatusJson>>,
    newest_world_tick: Option<u64>,
    last_static: Option<u64>,
    /// The healthy sensors each robot's pie last showed (`None`: not drawn).
    last_pies: Vec<Option<Vec<usize>>>,
    out: VecDeque<SceneMessage>,
}

impl SceneBuilder {
    pub fn new(s: &Scenario) -> Self {
        let robots = s.robot_count();
        let layout = Layout {
            robots,
            drones: s.drones.unwrap_or(0),
            delta: s.file.team.communication_range,
            arena: s.file.team.arena,
            time_step: s.file.team.time_step,
            drone_state: s.drones,
            initial_sensors: s.initial_resources.iter().map(|g| team_model::sensors::set_members(*g).map(|k| k + 1).collect()).collect(),
            initial_edges: s.initial_graph.edges().into_iter().map(|(i, j)| [i + 1, j + 1]).collect(),
        };
        let mut topics = vec![SceneTopic::Transforms, SceneTopic::Team, SceneTopic::Sensors, SceneTopic::Robots, SceneTopic::Drones, SceneTopic::Metrics, SceneTopic::Events];
        topics.extend((0..robots).map(SceneTopic::Estimate));
        topics.extend((0..robots).map(SceneTopic::DeltaDisk));
        let channels: Vec<SceneChannel> = topics
            .iter()
            .map(|t| SceneChannel {
                topic: t.topic(),
                schema: t.schema(),
                message_encoding: t.encoding(),
                metadata: t.robot().map(|i| BTreeMap::from([(ROBOT_KEY.to_string(), (i + 1).to_string())])).unwrap_or_default(),
            })
            .collect();
        let index = channels.iter().enumerate().map(|(k, c)| (c.topic.clone(), k)).collect();
        Self { layout, channels, index, frames: BTreeMap::new(), graphs: Vec::new(), latest: vec![None; robots], newest_world_tick: None, last_static: None, last_pies: vec![None; robots], out: VecDeque::new() }
    }

    /// The scene's channels, in the order [`SceneMessage::channel`] indexes.
    pub fn channels(&self) -> &[SceneChannel] {
        &self.channels
    }

    /// Takes one capture of the recording.
    pub fn handle(&mut self, c: &Captured) {
        match &c.payload {
            Payload::WorldTick(w) => {
                let tick = w.tick;
                self.frame(tick).world = Some(w.clone());
                self.newest_world_tick = Some(self.newest_world_tick.map_or(tick, |t| t.max(tick)));
            }
            Payload::WorldTruth(t) => self.frame(t.tick).truth = Some(t.state.clone()),
            Payload::Status(st) => {
                let Some(i) = st.robot.checked_sub(1).filter(|&i| i < self.layout.robots) else { return };
                if let Some(t) = st.tick {
                    self.frame(t).statuses[i] = Some(st.clone());
                }
                self.latest[i] = Some(st.clone());
            }
            Payload::DesiredGraph(g) => self.handle_graph(g),
            Payload::FaultReport(r) => self.event(c.tick, log::Level::Warning, fault_report_line(r)),
            Payload::Decision(d) => self.handle_decision(c.tick, d),
            Payload::FaultAck(_) | Payload::Command(_) | Payload::Measurement(_) => {}
        }
        self.emit_ready(false);
    }

    fn frame(&mut self, tick: u64) -> &mut Frame {
        let robots = self.layout.robots;
        self.frames.entry(tick).or_insert_with(|| Frame { world: None, truth: None, statuses: vec![None; robots] })
    }

    /// The end of the recording: every tick still waiting goes out as it is.
    pub fn finish(&mut self) {
        self.emit_ready(true);
    }

    /// The next scene message, in time order per channel.
    pub fn poll_message(&mut self) -> Option<SceneMessage> {
        self.out.pop_front()
    }

    fn handle_graph(&mut self, g: &DesiredGraphJson) {
        // Repeats of an epoch (start-up, a restarted station) change nothing.
        if self.graphs.iter().any(|s| s.graph.epoch == g.epoch && s.graph.decided_tick == g.decided_tick) {
            return;
        }
        // The base station republishes its graph every tick: a repeat of an epoch added what the
        // epoch's first graph added (whose predecessor may have been pruned since).
        let added = if let Some(same) = self.graphs.iter().rev().find(|s| s.graph.epoch == g.epoch) {
            same.added.clone()
        } else {
            let previous = self.graphs.iter().rev().find(|s| s.graph.epoch < g.epoch).map(|s| &s.graph.edges).unwrap_or(&self.layout.initial_edges);
            g.edges.iter().filter(|e| !previous.contains(e)).copied().collect()
        };
        let state = GraphState { graph: g.clone(), added };
        let at = self.graphs.partition_point(|s| (s.graph.decided_tick, s.graph.epoch) <= (g.decided_tick, g.epoch));
        self.graphs.insert(at, state);
    }

    fn handle_decision(&mut self, tick: u64, d: &DecisionJson) {
        let (level, line) = match &d.record {
            BaseRecord::Fault { tick: detected, robot, sensor, verdict, lost_oho, added, removed, epoch, decided_tick, .. } => (
                if *verdict == ipc_types::Verdict::Catastrophic { log::Level::Error } else { log::Level::Info },
                format!("fault: sensor {sensor} of robot {robot} (detected at tick {detected}) decided at tick {decided_tick}: {verdict}; lost OHO {}; added {}; removed {}; epoch {epoch}", ids(lost_oho), edges(added), edges(removed)),
            ),
            BaseRecord::TeamChanged { tick, lost, rejoined, added, removed, epoch, .. } => (
                log::Level::Warning,
                format!("team change at tick {tick}: lost {}; rejoined {}; added {}; removed {}; epoch {epoch}", ids(lost), ids(rejoined), edges(added), edges(removed)),
            ),
            BaseRecord::Assembled { epoch, tick } => (log::Level::Info, format!("assembled: every desired edge of epoch {epoch} within Δ at tick {tick}")),
        };
        self.event(tick, level, line);
    }

    fn event(&mut self, tick: u64, level: log::Level, message: String) {
        let msg = Log { timestamp: Some(self.timestamp(tick)), level: level as i32, message, name: "resmon".into(), file: String::new(), line: 0 };
        self.push(SceneTopic::Events, tick, &msg);
    }

    fn emit_ready(&mut self, all: bool) {
        while let Some((&tick, f)) = self.frames.iter().next() {
            let overtaken = self.newest_world_tick.is_some_and(|n| n >= tick + SCENE_TICK_LAG);
            // The world publishes a tick's truth before the tick, but the recorder may take it
            // after the statuses.
            let truth_in = f.truth.is_some() || self.layout.drone_state.is_none();
            // The station publishes a graph once it has a tick's statuses: while it keeps up (its
            // newest graph is of the tick before), a tick waits for its own, so that a decision
            // taken at the tick shows in it whatever the order the recorder took them in.
            let graph_in = self.graphs.last().and_then(|g| g.graph.decided_tick).is_none_or(|d| d + 1 != tick);
            let complete = truth_in && graph_in && f.world.as_ref().is_some_and(|w| f.statuses.iter().enumerate().all(|(i, s)| s.is_some() || !w.alive.contains(&(i + 1))));
            if !(all || complete || overtaken) {
                break;
            }
            let f = self.frames.remove(&tick).expect("the first frame exists");
            // A tick the world never sent (a lost sample) has no scene.
            if let Some(world) = &f.world {
                self.emit_frame(world, &f);
            }
            self.prune_graphs(tick.saturating_sub(SCENE_TICK_LAG));
        }
    }

    /// Forgets the graphs no tick from `tick` on can show: all decided at or before it but the
    /// newest of them. Without this a long run would keep one graph per tick, and scan them all
    /// for each new one.
    fn prune_graphs(&mut self, tick: u64) {
        let decided_by_then = self.graphs.partition_point(|s| s.graph.decided_tick.is_none_or(|d| d <= tick));
        if decided_by_then > 1 {
            self.graphs.drain(..decided_by_then - 1);
        }
    }

    fn timestamp(&self, tick: u64) -> Timestamp {
        let ns = tick_time_ns(tick, self.layout.time_step);
        Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
    }

    fn graph_at(&self, tick: u64) -> Option<&GraphState> {
        self.graphs.iter().rev().find(|s| s.graph.decided_tick.is_none_or(|d| d <= tick))
    }

    fn emit_frame(&mut self, world: &WorldTickJson, f: &Frame) {
        // The world's closing message is no tick of the run.
        if world.is_final {
            return;
        }
        let tick = world.tick;
        let ts = self.timestamp(tick);
        let n = self.layout.robots;
        let poses: Vec<Option<[f64; 3]>> = (0..n).map(|i| world.poses.iter().find(|p| p.robot == i + 1).map(|p| [p.x, p.y, p.heading])).collect();
        let drones: Vec<[f64; 3]> = match (&f.truth, self.layout.drone_state) {
            (Some(t), Some(d)) if t.len() == 3 * d => t.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
            _ => vec![],
        };

        // Frames.
        let mut transforms: Vec<FrameTransform> = poses
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.map(|[x, y, h]| frame_transform(ts, &format!("robot_{}", i + 1), [x, y, 0.0], h)))
            .collect();
        transforms.extend(drones.iter().enumerate().map(|(k, &p)| frame_transform(ts, &format!("drone_{}", k + 1), p, 0.0)));
        self.push(SceneTopic::Transforms, tick, &FrameTransforms { transforms });
        let robot_poses = poses.iter().flatten().map(|&[x, y, h]| pose([x, y, 0.0], h)).collect();
        self.push(SceneTopic::Robots, tick, &PosesInFrame { timestamp: Some(ts), frame_id: WORLD_FRAME.into(), poses: robot_poses });
        let drone_poses = drones.iter().map(|&p| pose(p, 0.0)).collect();
        self.push(SceneTopic::Drones, tick, &PosesInFrame { timestamp: Some(ts), frame_id: WORLD_FRAME.into(), poses: drone_poses });

        // The team.
        let graph = self.graph_at(tick).cloned();
        let mut entities = Vec::new();
        let mut pies: Vec<Option<Vec<usize>>> = vec![None; n];
        for i in 0..n {
            let Some(p) = poses[i] else { continue };
            let status = f.statuses[i].as_ref().or(self.latest[i].as_ref());
            let alive = world.alive.contains(&(i + 1));
            // Without a status yet, the sensors it started with.
            let healthy = status.map_or_else(|| self.layout.initial_sensors[i].clone(), |s| s.healthy_sensors.clone());
            entities.push(self.robot_entity(ts, i, p, status, &healthy, alive));
            pies[i] = Some(healthy);
        }
        for (k, &p) in drones.iter().enumerate() {
            let sphere = SpherePrimitive { pose: Some(pose(p, 0.0)), size: Some(Vector3 { x: DRONE_DIAMETER, y: DRONE_DIAMETER, z: DRONE_DIAMETER }), color: Some(rgba([20, 20, 20], 0.9)) };
            entities.push(SceneEntity { timestamp: Some(ts), frame_id: WORLD_FRAME.into(), id: format!("drone/{}", k + 1), spheres: vec![sphere], ..Default::default() });
        }
        let desired = graph.as_ref().map(|g| g.graph.edges.clone()).unwrap_or_else(|| self.layout.initial_edges.clone());
        let added = graph.as_ref().map(|g| g.added.clone()).unwrap_or_default();
        let states = edge_states(&desired, &added, &f.statuses);
        for state in EdgeState::ALL {
            let mut points = Vec::new();
            for (&[i, j], _) in states.iter().filter(|(_, s)| **s == state) {
                if let (Some(Some(a)), Some(Some(b))) = (poses.get(i - 1), poses.get(j - 1)) {
                    points.push(Point3 { x: a[0], y: a[1], z: EDGE_Z });
                    points.push(Point3 { x: b[0], y: b[1], z: EDGE_Z });
                }
            }
            let line = LinePrimitive { r#type: line_primitive::Type::LineList as i32, thickness: 0.012, points, color: Some(state.rgba()), pose: Some(pose([0.0; 3], 0.0)), ..Default::default() };
            let meta = vec![foxglove::messages::KeyValuePair { key: "edges".into(), value: edge_list(states.iter().filter(|(_, s)| **s == state).map(|(e, _)| *e)) }];
            entities.push(SceneEntity { timestamp: Some(ts), frame_id: WORLD_FRAME.into(), id: state.entity_id().into(), lines: vec![line], metadata: meta, ..Default::default() });
        }
        let send_static = self.last_static.is_none_or(|t| tick >= t + STATIC_EVERY_TICKS || tick < t);
        if send_static {
            let [x0, x1, y0, y1] = self.layout.arena;
            let corners = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].map(|[x, y]| Point3 { x, y, z: 0.0 }).to_vec();
            let line = LinePrimitive { r#type: line_primitive::Type::LineLoop as i32, thickness: 0.01, points: corners, color: Some(rgba([90, 90, 90], 1.0)), pose: Some(pose([0.0; 3], 0.0)), ..Default::default() };
            entities.push(SceneEntity { timestamp: Some(ts), frame_id: WORLD_FRAME.into(), id: "arena".into(), lines: vec![line], ..Default::default() });
        }
        self.push(SceneTopic::Team, tick, &SceneUpdate { deletions: vec![], entities });
        if send_static || pies != self.last_pies {
            let entities = pies.iter().enumerate().filter_map(|(i, h)| h.as_ref().map(|h| self.sensor_pie(ts, i, h))).collect();
            self.push(SceneTopic::Sensors, tick, &SceneUpdate { deletions: vec![], entities });
            self.last_pies = pies;
        }

        // Per robot: its estimate, and its Δ-disk.
        for i in 0..n {
            if let Some(st) = f.statuses[i].as_ref().filter(|s| s.estimate.len() == 3 * self.layout.drones && self.layout.drones > 0) {
                let est = st.estimate.chunks(3).map(|c| pose([c[0], c[1], c[2]], 0.0)).collect();
                self.push(SceneTopic::Estimate(i), tick, &PosesInFrame { timestamp: Some(ts), frame_id: WORLD_FRAME.into(), poses: est });
            }
            if send_static {
                let disk = self.delta_disk(ts, i);
                self.push(SceneTopic::DeltaDisk(i), tick, &disk);
            }
        }
        if send_static {
            self.last_static = Some(tick);
        }

        // Figures to plot.
        let robots = (0..n)
            .map(|i| {
                let st = f.statuses[i].as_ref();
                let error_xyz = match (st, &f.truth) {
                    (Some(s), Some(t)) if !s.estimate.is_empty() => Some(axis_errors(&s.estimate, t, self.layout.drone_state)),
                    _ => None,
                };
                RobotMetricsJson {
                    robot: i + 1,
                    alive: world.alive.contains(&(i + 1)),
                    oho: st.map(|s| s.oho),
                    lambda_min: st.map(|s| s.lambda_min),
                    error: error_xyz.map(|e| e.iter().sum::<f64>() / 3.0),
                    error_xyz,
                }
            })
            .collect();
        let phase = graph.as_ref().map(|g| g.graph.phase.clone()).unwrap_or_else(|| crate::json::PHASES[0].into());
        let metrics = MetricsJson { tick, time_s: world.time_s, phase, robots };
        let data = serde_json::to_vec(&metrics).expect("metrics serialise");
        self.push_raw(SceneTopic::Metrics, tick, data);
    }

    fn robot_entity(&self, ts: Timestamp, i: usize, [x, y, heading]: [f64; 3], status: Option<&AgentStatusJson>, healthy: &[usize], alive: bool) -> SceneEntity {
        let body_rgb = if alive { robot_rgb(i) } else { FAILED_SENSOR_RGB };
        let body = CylinderPrimitive {
            pose: Some(pose([x, y, ROBOT_HEIGHT / 2.0], heading)),
            size: Some(Vector3 { x: 2.0 * ROBOT_RADIUS, y: 2.0 * ROBOT_RADIUS, z: ROBOT_HEIGHT }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(rgba(body_rgb, if alive { 0.9 } else { 0.4 })),
        };
        let arrow = ArrowPrimitive { pose: Some(pose([x, y, ROBOT_HEIGHT], heading)), shaft_length: 0.08, shaft_diameter: 0.012, head_length: 0.03, head_diameter: 0.03, color: Some(rgba([30, 30, 30], 1.0)) };
        let sensors = &self.layout.initial_sensors[i];
        let label = TextPrimitive { pose: Some(pose([x, y, ROBOT_HEIGHT + 0.06], 0.0)), billboard: true, font_size: 14.0, scale_invariant: true, color: Some(rgba([0, 0, 0], 1.0)), text: (i + 1).to_string() };
        let meta = [
            ("robot", (i + 1).to_string()),
            ("alive", alive.to_string()),
            ("sensors", ids(sensors)),
            ("healthy_sensors", ids(healthy)),
            ("oho", status.map(|s| s.oho.to_string()).unwrap_or_default()),
            ("lambda_min", status.map(|s| format!("{:.4e}", s.lambda_min)).unwrap_or_default()),
        ]
        .map(|(key, value)| foxglove::messages::KeyValuePair { key: key.into(), value })
        .to_vec();
        SceneEntity { timestamp: Some(ts), frame_id: WORLD_FRAME.into(), id: format!("robot/{}", i + 1), cylinders: vec![body], arrows: vec![arrow], texts: vec![label], metadata: meta, ..Default::default() }
    }

    /// The pie of Fig. 5 on top of robot i, in its own frame: one sector per sensor it started
    /// with, in the sensor's colour, grey once failed (not in `healthy`). A sector is a fan of
    /// [`PIE_STEPS`] triangles over shared points (indexed).
    fn sensor_pie(&self, ts: Timestamp, i: usize, healthy: &[usize]) -> SceneEntity {
        let sensors = &self.layout.initial_sensors[i];
        let sector = 2.0 * std::f64::consts::PI / sensors.len().max(1) as f64;
        let triangles = sensors
            .iter()
            .enumerate()
            .map(|(k, &sensor)| {
                let rgb = if healthy.contains(&sensor) { sensor_rgb(sensor - 1) } else { FAILED_SENSOR_RGB };
                let rim = (0..=PIE_STEPS).map(|s| k as f64 * sector + s as f64 * sector / PIE_STEPS as f64).map(|a| Point3 { x: ROBOT_RADIUS * a.cos(), y: ROBOT_RADIUS * a.sin(), z: 0.0 });
                let points = std::iter::once(Point3 { x: 0.0, y: 0.0, z: 0.0 }).chain(rim).collect();
                let indices = (1..=PIE_STEPS as u32).flat_map(|s| [0, s, s + 1]).collect();
                TriangleListPrimitive { pose: Some(pose([0.0, 0.0, ROBOT_HEIGHT + 0.002], 0.0)), points, color: Some(rgba(rgb, 1.0)), indices, ..Default::default() }
            })
            .collect();
        let meta = vec![foxglove::messages::KeyValuePair { key: "healthy_sensors".into(), value: ids(healthy) }];
        SceneEntity { timestamp: Some(ts), frame_id: format!("robot_{}", i + 1), id: format!("sensors/{}", i + 1), frame_locked: true, triangles, metadata: meta, ..Default::default() }
    }

    fn delta_disk(&self, ts: Timestamp, i: usize) -> SceneUpdate {
        let steps = 72;
        let r = self.layout.delta;
        let points = (0..steps).map(|s| 2.0 * std::f64::consts::PI * s as f64 / steps as f64).map(|a| Point3 { x: r * a.cos(), y: r * a.sin(), z: EDGE_Z }).collect();
        let rim = LinePrimitive { r#type: line_primitive::Type::LineLoop as i32, thickness: 0.008, points, color: Some(rgba(robot_rgb(i), 0.9)), pose: Some(pose([0.0; 3], 0.0)), ..Default::default() };
        let disk = CylinderPrimitive { pose: Some(pose([0.0, 0.0, 0.001], 0.0)), size: Some(Vector3 { x: 2.0 * r, y: 2.0 * r, z: 0.002 }), bottom_scale: 1.0, top_scale: 1.0, color: Some(rgba(robot_rgb(i), 0.12)) };
        // In the robot's own frame, so it follows `/tf` between sends.
        let entity = SceneEntity { timestamp: Some(ts), frame_id: format!("robot_{}", i + 1), id: format!("delta_disk/{}", i + 1), frame_locked: true, lines: vec![rim], cylinders: vec![disk], ..Default::default() };
        SceneUpdate { deletions: vec![], entities: vec![entity] }
    }

    fn push<T: Encode>(&mut self, topic: SceneTopic, tick: u64, msg: &T) {
        let mut data = Vec::with_capacity(msg.encoded_len().unwrap_or(256));
        // Encoding into a growable buffer cannot run out of space.
        if msg.encode(&mut data).is_ok() {
            self.push_raw(topic, tick, data);
        }
    }

    fn push_raw(&mut self, topic: SceneTopic, tick: u64, data: Vec<u8>) {
        let channel = self.index[&topic.topic()];
        self.out.push_back(SceneMessage { channel, tick, data });
    }
}

/// How each desired edge (1-based, i < j) is drawn: heard at this tick by either end → in force;
/// else added by the latest reconfiguration → added; else assembling.
pub fn edge_states(desired: &[[usize; 2]], added: &[[usize; 2]], statuses: &[Option<AgentStatusJson>]) -> BTreeMap<[usize; 2], EdgeState> {
    let heard = |a: usize, b: usize| statuses.get(a - 1).and_then(|s| s.as_ref()).is_some_and(|s| s.neighbours_heard.contains(&b));
    desired
        .iter()
        .filter(|[i, j]| *i >= 1 && *j >= 1 && i != j)
        .map(|&[i, j]| {
            let state = if heard(i, j) || heard(j, i) {
                EdgeState::InForce
            } else if added.contains(&[i, j]) {
                EdgeState::Added
            } else {
                EdgeState::Assembling
            };
            ([i, j], state)
        })
        .collect()
}

fn rgba([r, g, b]: [u8; 3], a: f64) -> Color {
    Color { r: r as f64 / 255.0, g: g as f64 / 255.0, b: b as f64 / 255.0, a }
}

fn yaw(heading: f64) -> Quaternion {
    Quaternion { x: 0.0, y: 0.0, z: (heading / 2.0).sin(), w: (heading / 2.0).cos() }
}

fn pose([x, y, z]: [f64; 3], heading: f64) -> Pose {
    Pose { position: Some(Vector3 { x, y, z }), orientation: Some(yaw(heading)) }
}

fn frame_transform(ts: Timestamp, child: &str, [x, y, z]: [f64; 3], heading: f64) -> FrameTransform {
    FrameTransform { timestamp: Some(ts), parent_frame_id: WORLD_FRAME.into(), child_frame_id: child.into(), translation: Some(Vector3 { x, y, z }), rotation: Some(yaw(heading)) }
}

fn fault_report_line(r: &FaultReportJson) -> String {
    format!("robot {} reports sensor {} failed (detected at tick {}, report {})", r.robot, r.sensor, r.detected_tick, r.report_id)
}

fn ids(v: &[usize]) -> String {
    if v.is_empty() { "none".into() } else { v.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(",") }
}

fn edges(e: &[[usize; 2]]) -> String {
    edge_list(e.iter().copied())
}

fn edge_list(e: impl Iterator<Item = [usize; 2]>) -> String {
    let s: Vec<String> = e.map(|[i, j]| format!("({i},{j})")).collect();
    if s.is_empty() { "none".into() } else { s.join(" ") }
}

#[cfg(test)]
mod tests;
