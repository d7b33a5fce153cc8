//! The TOML scenario format: everything an experiment needs (process, sensor catalogue, Gramian
//! horizon, noise, time step, ticks, Δ, arena, robots, initial graph, failure schedule, seed).
//!
//! Ids are 1-based in the file, as in the paper. Loading validates the whole file and reports
//! every problem at once, each naming its field (`ScenarioError`).

use crate::graph::{Graph, MAX_ROBOTS};
use crate::exogenous::{circle_formation, ExogenousModel};
use crate::sensors::{per_drone_sensor, SensorSet, MAX_SENSOR_TYPES};
use crate::team::TeamModel;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

pub use capacities::{MAX_ROWS_PER_ROBOT, MAX_STATE_DIM};
/// The Robotarium arena [x_min, x_max, y_min, y_max] in metres.
pub const ROBOTARIUM_ARENA: [f64; 4] = [-1.6, 1.6, -1.0, 1.0];
/// Robotarium linear speed limit (m/s): the controller's bound and the simulated bodies' clamp.
pub const ROBOTARIUM_MAX_LINEAR_VELOCITY: f64 = 0.2;
/// Robotarium angular speed limit 2 v_max / wheel base (0.11 m) ≈ 3.64 rad/s.
pub const ROBOTARIUM_MAX_ANGULAR_VELOCITY: f64 = 2.0 * ROBOTARIUM_MAX_LINEAR_VELOCITY / 0.11;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// The `[process]` table: the exogenous process (the paper's word; `exogenous` in code, where
    /// a process is an OS process).
    #[serde(rename = "process")]
    pub exogenous: ExogenousSpec,
    pub sensors: SensorSpec,
    pub team: TeamSpec,
    #[serde(rename = "robot", default)]
    pub robots: Vec<RobotSpec>,
    #[serde(rename = "failure", default)]
    pub failures: Vec<FailureSpec>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExogenousSpec {
    /// Number of quadrotors of the cyclic-pursuit swarm (omit with explicit `a`).
    pub drones: Option<usize>,
    /// Pursuit rotation θ; default π / drones.
    pub theta: Option<f64>,
    #[serde(default = "default_radius")]
    pub circle_radius: f64,
    #[serde(default)]
    pub circle_center: [f64; 2],
    #[serde(default = "default_height")]
    pub height: f64,
    #[serde(default = "default_amplitude")]
    pub leader_input_amplitude: f64,
    #[serde(default = "default_frequency")]
    pub leader_input_frequency: f64,
    #[serde(default = "default_process_noise")]
    pub process_noise_std: f64,
    #[serde(default = "default_measurement_noise")]
    pub measurement_noise_std: f64,
    /// Explicit A_e (rows), instead of the swarm.
    pub a: Option<Vec<Vec<f64>>>,
    /// Explicit B_e (rows, one column: the scalar input u_e); default zero.
    pub b: Option<Vec<Vec<f64>>>,
    /// Initial state for an explicit process (the swarm starts on its circle).
    pub initial_state: Option<Vec<f64>>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Reduced rows ĥ_k applied to every drone (r_k = I ⊗ ĥ_k).
    pub h: Option<Vec<Vec<f64>>>,
    /// Arbitrary sensor matrices r_k, each a list of rows of the state dimension.
    pub matrices: Option<Vec<Vec<Vec<f64>>>>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TeamSpec {
    pub gramian_horizon: f64,
    #[serde(default = "default_time_step")]
    pub time_step: f64,
    pub ticks: u64,
    pub communication_range: f64,
    #[serde(default = "default_arena")]
    pub arena: [f64; 4],
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// σ₀ of every robot's Kalman prior: x̂₀ ~ N(x₀, σ₀² I) drawn from the seed and the robot id,
    /// P₀ = σ₀² I.
    #[serde(default = "default_initial_estimate_std")]
    pub initial_estimate_std: f64,
    /// 1-based edges; default: the Δ-disk graph of the initial poses.
    pub initial_edges: Option<Vec<[usize; 2]>>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    pub id: usize,
    /// x, y, heading.
    pub pose: [f64; 3],
    /// 1-based sensor ids.
    pub sensors: Vec<usize>,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct FailureSpec {
    pub tick: u64,
    pub robot: usize,
    pub sensor: usize,
}

fn default_radius() -> f64 { 0.85 }
fn default_height() -> f64 { 1.0 }
fn default_amplitude() -> f64 { 0.2 }
fn default_frequency() -> f64 { 1.0 }
fn default_process_noise() -> f64 { 0.01 }
fn default_measurement_noise() -> f64 { 0.05 }
fn default_time_step() -> f64 { 0.033 }
fn default_arena() -> [f64; 4] { ROBOTARIUM_ARENA }
fn default_seed() -> u64 { 1 }
fn default_initial_estimate_std() -> f64 { 0.1 }

/// One problem in a scenario, naming the field it is about.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub field: String,
    pub message: String,
}

/// Every problem found in a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    pub origin: String,
    pub problems: Vec<Problem>,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid scenario {}:", self.origin)?;
        for p in &self.problems {
            write!(f, "\n  {}: {}", p.field, p.message)?;
        }
        Ok(())
    }
}

impl std::error::Error for ScenarioError {}

impl ScenarioError {
    pub fn single(origin: &str, field: &str, message: impl Into<String>) -> Self {
        Self { origin: origin.into(), problems: vec![Problem { field: field.into(), message: message.into() }] }
    }
}

/// A validated scenario with its derived models.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub file: ScenarioFile,
    pub exogenous: ExogenousModel,
    pub team: TeamModel,
    /// Initial process state e(0).
    pub initial_state: Vec<f64>,
    /// Initial Γ, robots in id order (index = id − 1).
    pub initial_resources: Vec<SensorSet>,
    pub initial_graph: Graph,
    /// Number of drones (state blocks of 3) when the process is the swarm, else `None`.
    pub drones: Option<usize>,
}

/// The leader's vertical speed u_e(t) = a·sin(ωt): the world drives the swarm with it and every
/// robot's filter predicts with it (it is known to the team, as in the paper's experiment).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderInput {
    pub amplitude: f64,
    pub frequency: f64,
}

impl LeaderInput {
    pub fn at(&self, t: f64) -> f64 {
        self.amplitude * (self.frequency * t).sin()
    }
}

impl Scenario {
    pub fn leader_input(&self) -> LeaderInput {
        LeaderInput { amplitude: self.file.exogenous.leader_input_amplitude, frequency: self.file.exogenous.leader_input_frequency }
    }

    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::single(&origin, "file", format!("cannot read: {e}")))?;
        Self::from_toml_str(&text, &origin)
    }

    /// Parses and validates; `origin` names the source in error messages.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let file: ScenarioFile = toml::from_str(text).map_err(|e| ScenarioError::single(origin, &toml_error_field(&e, text), e.message().to_string()))?;
        Self::from_file(file, origin)
    }

    pub fn from_file(file: ScenarioFile, origin: &str) -> Result<Self, ScenarioError> {
        let mut v = Validator::default();
        let built = v.build(&file);
        match built {
            Some((exogenous, team, initial_state, drones)) if v.problems.is_empty() => {
                let n = file.robots.len();
                let mut initial_resources = vec![0; n];
                for r in &file.robots {
                    initial_resources[r.id - 1] = r.sensors.iter().fold(0, |s, k| s | (1 << (k - 1)));
                }
                let initial_graph = initial_graph(&file);
                if !team.collectively_observable(&initial_resources) {
                    v.problem("robot", "the initial team is not collectively observable: (A_e, H) with every robot's sensors stacked has an unobservable mode");
                }
                if !v.problems.is_empty() {
                    return Err(ScenarioError { origin: origin.into(), problems: v.problems });
                }
                Ok(Self { file, exogenous, team, initial_state, initial_resources, initial_graph, drones })
            }
            _ => Err(ScenarioError { origin: origin.into(), problems: v.problems }),
        }
    }

    pub fn robot_count(&self) -> usize {
        self.file.robots.len()
    }

    /// Initial robot poses in id order.
    pub fn initial_poses(&self) -> Vec<[f64; 3]> {
        let mut poses = vec![[0.0; 3]; self.robot_count()];
        for r in &self.file.robots {
            poses[r.id - 1] = r.pose;
        }
        poses
    }

    /// Failures in schedule order, as 0-based (tick, robot, sensor).
    pub fn failures(&self) -> Vec<(u64, usize, usize)> {
        self.file.failures.iter().map(|f| (f.tick, f.robot - 1, f.sensor - 1)).collect()
    }

    /// Γ after the first `k` scheduled failures.
    pub fn resources_after_failures(&self, k: usize) -> Vec<SensorSet> {
        let mut gamma = self.initial_resources.clone();
        for &(_, robot, sensor) in self.failures().iter().take(k) {
            gamma[robot] &= !(1 << sensor);
        }
        gamma
    }

    /// Serialises the scenario back to TOML (what a run writes beside its outputs).
    pub fn to_toml(&self) -> String {
        toml::to_string(&self.file).unwrap_or_default()
    }
}

/// Where a TOML error is: `line N (in team.time_step)`, with the key path when the deserialiser
/// knows it (a line alone does not name the key of a multi-line array or a reordered file).
fn toml_error_field(e: &toml::de::Error, text: &str) -> String {
    // toml prints the key path only for an error without its input attached.
    let mut bare = e.clone();
    bare.set_input(None);
    let shown = bare.to_string();
    let keys = shown.lines().find_map(|l| l.strip_prefix("in `")?.strip_suffix('`').map(str::to_string)).filter(|k| !k.is_empty());
    // Counted on bytes: the span need not fall on a char boundary of damaged text.
    let line = e.span().map(|s| 1 + text.as_bytes()[..s.start.min(text.len())].iter().filter(|&&b| b == b'\n').count());
    match (line, keys) {
        (Some(line), Some(keys)) => format!("line {line} (in {keys})"),
        (Some(line), None) => format!("line {line}"),
        (None, Some(keys)) => keys,
        (None, None) => "toml".into(),
    }
}

fn initial_graph(file: &ScenarioFile) -> Graph {
    let n = file.robots.len();
    match &file.team.initial_edges {
        Some(edges) => {
            let e: Vec<(usize, usize)> = edges.iter().map(|[i, j]| (i - 1, j - 1)).collect();
            Graph::from_edges(n, &e).unwrap_or_else(|_| Graph::empty(n).unwrap_or(Graph::empty(0).expect("empty graph")))
        }
        None => {
            let mut pos = vec![[0.0; 2]; n];
            for r in &file.robots {
                pos[r.id - 1] = [r.pose[0], r.pose[1]];
            }
            Graph::disk(&pos, file.team.communication_range).unwrap_or(Graph::empty(0).expect("empty graph"))
        }
    }
}

#[derive(Default)]
struct Validator {
    problems: Vec<Problem>,
}

impl Validator {
    fn problem(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem { field: field.into(), message: message.into() });
    }

    fn finite(&mut self, field: &str, v: f64) -> bool {
        if !v.is_finite() {
            self.problem(field, format!("must be finite, got {v}"));
            return false;
        }
        true
    }

    fn positive(&mut self, field: &str, v: f64) {
        if self.finite(field, v) && v <= 0.0 {
            self.problem(field, format!("must be positive, got {v}"));
        }
    }

    fn non_negative(&mut self, field: &str, v: f64) {
        if self.finite(field, v) && v < 0.0 {
            self.problem(field, format!("must not be negative, got {v}"));
        }
    }

    fn matrix(&mut self, field: &str, rows: &[Vec<f64>], ncols: Option<usize>) -> Option<DMatrix<f64>> {
        if rows.is_empty() {
            self.problem(field, "must have at least one row");
            return None;
        }
        let w = ncols.unwrap_or(rows[0].len());
        for (r, row) in rows.iter().enumerate() {
            if row.len() != w {
                self.problem(format!("{field}[{}]", r + 1), format!("has {} entries, expected {w}", row.len()));
                return None;
            }
            if let Some(c) = row.iter().position(|v| !v.is_finite()) {
                self.problem(format!("{field}[{}][{}]", r + 1, c + 1), "must be finite");
                return None;
            }
        }
        Some(DMatrix::from_fn(rows.len(), w, |i, j| rows[i][j]))
    }

    /// Validates everything; returns the derived models when the process and sensors are sound.
    fn build(&mut self, f: &ScenarioFile) -> Option<(ExogenousModel, TeamModel, Vec<f64>, Option<usize>)> {
        let p = &f.exogenous;
        self.non_negative("process.process_noise_std", p.process_noise_std);
        self.non_negative("process.measurement_noise_std", p.measurement_noise_std);
        self.finite("process.leader_input_amplitude", p.leader_input_amplitude);
        self.finite("process.leader_input_frequency", p.leader_input_frequency);
        let t = &f.team;
        self.positive("team.gramian_horizon", t.gramian_horizon);
        self.positive("team.time_step", t.time_step);
        self.positive("team.communication_range", t.communication_range);
        self.non_negative("team.initial_estimate_std", t.initial_estimate_std);
        if t.ticks == 0 {
            self.problem("team.ticks", "must be at least 1");
        }
        // A scenario is written back as TOML (beside a run's outputs), whose integers are i64.
        for (field, value) in [("team.ticks", t.ticks), ("team.seed", t.seed)] {
            if value > i64::MAX as u64 {
                self.problem(field, format!("must be at most {} (a TOML integer), got {value}", i64::MAX));
            }
        }
        let [x0, x1, y0, y1] = t.arena;
        if !(t.arena.iter().all(|v| v.is_finite()) && x0 < x1 && y0 < y1) {
            self.problem("team.arena", format!("must be [x_min, x_max, y_min, y_max] with x_min < x_max and y_min < y_max, got {:?}", t.arena));
        }

        let (exogenous, initial_state, drones) = self.exogenous(p)?;
        // Where an overflowing exponential may come from besides the horizon or the step.
        let explicit_a = if p.a.is_some() { "process.a, " } else { "" };
        if t.time_step.is_finite() && t.time_step > 0.0 {
            // What the world and every agent do first: refuse a step whose exp(A_e·dt) overflows.
            if let Err(e) = exogenous.discretise(t.time_step) {
                self.problem("team.time_step", format!("{e}; check {explicit_a}team.time_step"));
            }
        }
        let n = exogenous.state_dim();
        let sensors = self.sensors(&f.sensors, n, drones)?;
        let r = sensors.len();
        let rows: Vec<usize> = sensors.iter().map(|s| s.nrows()).collect();
        self.robots(f, r, &rows);
        self.failures(f);
        if !self.problems.is_empty() {
            return None;
        }
        match TeamModel::new(exogenous.a.clone(), sensors, t.gramian_horizon) {
            Ok(team) => Some((exogenous, team, initial_state, drones)),
            Err(e) => {
                match e {
                    crate::team::TeamError::GramianOverflow { sensor, .. } => {
                        self.problem(format!("sensors (sensor {sensor})"), format!("{e}; check {}sensors and team.gramian_horizon", explicit_a))
                    }
                    _ => self.problem("sensors", e.to_string()),
                }
                None
            }
        }
    }

    fn exogenous(&mut self, p: &ExogenousSpec) -> Option<(ExogenousModel, Vec<f64>, Option<usize>)> {
        if let Some(a_rows) = &p.a {
            if p.drones.is_some() || p.theta.is_some() {
                self.problem("process.a", "give either an explicit `a` or the swarm's `drones`/`theta`, not both");
            }
            let a = self.matrix("process.a", a_rows, None)?;
            let n = a.nrows();
            if a.ncols() != n {
                self.problem("process.a", format!("must be square, got {}×{}", a.nrows(), a.ncols()));
                return None;
            }
            if n > MAX_STATE_DIM {
                self.problem("process.a", format!("state dimension {n} exceeds the runtime's limit {MAX_STATE_DIM}"));
                return None;
            }
            let b = match &p.b {
                Some(b_rows) => {
                    let b = self.matrix("process.b", b_rows, Some(1))?;
                    if b.nrows() != n {
                        self.problem("process.b", format!("must have {n} rows (one column), got {}", b.nrows()));
                        return None;
                    }
                    b
                }
                None => DMatrix::zeros(n, 1),
            };
            let e0 = match &p.initial_state {
                Some(e) if e.len() == n && e.iter().all(|v| v.is_finite()) => e.clone(),
                Some(e) => {
                    self.problem("process.initial_state", format!("must be {n} finite numbers, got {} entries", e.len()));
                    return None;
                }
                None => {
                    self.problem("process.initial_state", "is required with an explicit `a`");
                    return None;
                }
            };
            let model = ExogenousModel::explicit(a, b).map_err(|e| self.problem("process.a", e.to_string())).ok()?;
            Some((model, e0, None))
        } else {
            if p.b.is_some() || p.initial_state.is_some() {
                self.problem("process.b", "`b` and `initial_state` go with an explicit `a`");
            }
            let Some(drones) = p.drones else {
                self.problem("process.drones", "is required (or give an explicit `a`)");
                return None;
            };
            if !(2..=MAX_STATE_DIM / 3).contains(&drones) {
                self.problem("process.drones", format!("must be between 2 and {}, got {drones}", MAX_STATE_DIM / 3));
                return None;
            }
            let theta = p.theta.unwrap_or(std::f64::consts::PI / drones as f64);
            if !self.finite("process.theta", theta) {
                return None;
            }
            self.positive("process.circle_radius", p.circle_radius);
            self.finite("process.height", p.height);
            if !(p.circle_center.iter().all(|v| v.is_finite())) {
                self.problem("process.circle_center", "must be finite");
            }
            let model = ExogenousModel::cyclic_pursuit(drones, theta).map_err(|e| self.problem("process.drones", e.to_string())).ok()?;
            Some((model, circle_formation(drones, p.circle_radius, p.circle_center, p.height), Some(drones)))
        }
    }

    fn sensors(&mut self, s: &SensorSpec, n: usize, drones: Option<usize>) -> Option<Vec<DMatrix<f64>>> {
        let list: Vec<DMatrix<f64>> = match (&s.h, &s.matrices) {
            (Some(_), Some(_)) => {
                self.problem("sensors", "give either `h` (per-drone rows) or `matrices`, not both");
                return None;
            }
            (None, None) => {
                self.problem("sensors", "give `h` (per-drone rows) or `matrices`");
                return None;
            }
            (Some(h), None) => {
                let per = match drones {
                    Some(d) => d,
                    None => {
                        let w = h.first().map(|r| r.len()).unwrap_or(0);
                        if w == 0 || n % w != 0 {
                            self.problem("sensors.h", format!("rows of length {w} do not tile the state dimension {n}"));
                            return None;
                        }
                        n / w
                    }
                };
                let m = self.matrix("sensors.h", h, Some(n / per))?;
                (0..m.nrows()).map(|k| per_drone_sensor(&m.row(k).iter().cloned().collect::<Vec<_>>(), per)).collect()
            }
            (None, Some(ms)) => {
                let mut out = Vec::new();
                for (k, rows) in ms.iter().enumerate() {
                    out.push(self.matrix(&format!("sensors.matrices[{}]", k + 1), rows, Some(n))?);
                }
                out
            }
        };
        if list.is_empty() || list.len() > MAX_SENSOR_TYPES {
            self.problem("sensors", format!("must define 1..={MAX_SENSOR_TYPES} sensors, got {}", list.len()));
            return None;
        }
        Some(list)
    }

    fn robots(&mut self, f: &ScenarioFile, sensor_count: usize, rows: &[usize]) {
        let n = f.robots.len();
        if n == 0 {
            self.problem("robot", "at least one [[robot]] is required");
            return;
        }
        if n > MAX_ROBOTS {
            self.problem("robot", format!("at most {MAX_ROBOTS} robots, got {n}"));
            return;
        }
        let mut seen = vec![false; n];
        let [x0, x1, y0, y1] = f.team.arena;
        for (k, r) in f.robots.iter().enumerate() {
            let field = format!("robot[{}]", k + 1);
            if r.id == 0 || r.id > n {
                self.problem(format!("{field}.id"), format!("robot ids must be 1..={n} (one per robot), got {}", r.id));
            } else if std::mem::replace(&mut seen[r.id - 1], true) {
                self.problem(format!("{field}.id"), format!("robot id {} appears twice", r.id));
            }
            if r.pose.iter().any(|v| !v.is_finite()) {
                self.problem(format!("{field}.pose"), "must be finite");
            } else if !(x0..=x1).contains(&r.pose[0]) || !(y0..=y1).contains(&r.pose[1]) {
                self.problem(format!("{field}.pose"), format!("({}, {}) is outside the arena {:?}", r.pose[0], r.pose[1], f.team.arena));
            }
            let mut mine = 0u64;
            let mut row_total = 0;
            for &s in &r.sensors {
                if s == 0 || s > sensor_count {
                    self.problem(format!("{field}.sensors"), format!("sensor id {s} is out of range 1..={sensor_count}"));
                } else if mine & (1 << s) != 0 {
                    self.problem(format!("{field}.sensors"), format!("sensor {s} is listed twice"));
                } else {
                    mine |= 1 << s;
                    row_total += rows[s - 1];
                }
            }
            if row_total > MAX_ROWS_PER_ROBOT {
                self.problem(format!("{field}.sensors"), format!("{row_total} measurement rows exceed the per-robot limit {MAX_ROWS_PER_ROBOT}"));
            }
        }
        if let Some(edges) = &f.team.initial_edges {
            let mut set = std::collections::BTreeSet::new();
            for (k, [i, j]) in edges.iter().enumerate() {
                let field = format!("team.initial_edges[{}]", k + 1);
                if *i == 0 || *i > n || *j == 0 || *j > n {
                    self.problem(field, format!("edge [{i}, {j}] names a robot outside 1..={n}"));
                } else if i == j {
                    self.problem(field, format!("edge [{i}, {j}] is a self-loop"));
                } else if !set.insert((*i.min(j), *i.max(j))) {
                    self.problem(field, format!("edge [{i}, {j}] is listed twice"));
                }
            }
        }
    }

    fn failures(&mut self, f: &ScenarioFile) {
        let n = f.robots.len();
        let mut has: std::collections::BTreeMap<usize, Vec<usize>> = f.robots.iter().map(|r| (r.id, r.sensors.clone())).collect();
        let mut last_tick = 0;
        for (k, fl) in f.failures.iter().enumerate() {
            let field = format!("failure[{}]", k + 1);
            if fl.tick == 0 || fl.tick >= f.team.ticks {
                self.problem(format!("{field}.tick"), format!("tick {} is outside 1..{}", fl.tick, f.team.ticks));
            }
            if k > 0 && fl.tick <= last_tick {
                self.problem(format!("{field}.tick"), format!("failures must have strictly increasing ticks (no two at once, the paper's Assumption 2); tick {} follows {last_tick}", fl.tick));
            }
            last_tick = fl.tick;
            if fl.robot == 0 || fl.robot > n {
                self.problem(format!("{field}.robot"), format!("unknown robot {} (robots are 1..={n})", fl.robot));
                continue;
            }
            let Some(sensors) = has.get_mut(&fl.robot) else { continue };
            match sensors.iter().position(|&s| s == fl.sensor) {
                Some(p) => {
                    sensors.remove(p);
                }
                None => self.problem(format!("{field}.sensor"), format!("robot {} has no working sensor {} at tick {}", fl.robot, fl.sensor, fl.tick)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: &str = crate::embedded::PAPER.toml;

    fn with(edit: impl Fn(&mut ScenarioFile)) -> Result<Scenario, ScenarioError> {
        let mut f: ScenarioFile = toml::from_str(PAPER).unwrap();
        edit(&mut f);
        Scenario::from_file(f, "test")
    }

    fn fields(e: &ScenarioError) -> Vec<&str> {
        e.problems.iter().map(|p| p.field.as_str()).collect()
    }

    #[test]
    fn paper_scenario_loads_and_matches_the_paper() {
        let s = Scenario::from_toml_str(PAPER, "paper").unwrap();
        assert_eq!(s.robot_count(), 9);
        assert_eq!(s.team.state_dim(), 15);
        assert_eq!(s.team.sensor_count(), 5);
        assert_eq!(s.initial_graph.edge_count(), 16);
        assert_eq!(s.failures(), vec![(150, 6, 3), (300, 8, 0), (450, 1, 2), (600, 0, 0), (750, 4, 4), (900, 3, 3)]);
        assert!(s.team.team_oho(&s.initial_graph, &s.initial_resources));
        // The listed edges are exactly the Δ-disk graph of the initial poses.
        let pos: Vec<[f64; 2]> = s.initial_poses().iter().map(|p| [p[0], p[1]]).collect();
        assert_eq!(Graph::disk(&pos, 0.8).unwrap(), s.initial_graph);
        // The paper's narrative: at ξ1 robot 7 keeps OHO and robot 8 loses it; ξ2 is benign.
        let g1 = s.resources_after_failures(1);
        assert_eq!(s.team.robots_without_oho(&s.initial_graph, &g1), vec![7]);
        assert_eq!(s.team.robots_without_oho(&s.initial_graph, &s.resources_after_failures(2)), vec![7]);
        for k in 1..=6 {
            assert!(s.team.collectively_observable(&s.resources_after_failures(k)), "failure {k}");
        }
    }

    #[test]
    fn default_graph_is_the_disk_graph() {
        let s = with(|f| f.team.initial_edges = None).unwrap();
        let pos: Vec<[f64; 2]> = s.initial_poses().iter().map(|p| [p[0], p[1]]).collect();
        assert_eq!(s.initial_graph, Graph::disk(&pos, 0.8).unwrap());
    }

    #[test]
    fn reports_every_problem_with_its_field() {
        let e = with(|f| {
            f.failures[0].robot = 12;
            f.failures[1].sensor = 9;
            f.team.initial_edges.as_mut().unwrap().push([3, 10]);
            f.robots[2].sensors.push(6);
            f.team.time_step = -1.0;
        })
        .unwrap_err();
        let fs = fields(&e);
        assert!(fs.contains(&"failure[1].robot"), "{e}");
        assert!(fs.contains(&"failure[2].sensor"), "{e}");
        assert!(fs.contains(&"team.initial_edges[17]"), "{e}");
        assert!(fs.contains(&"robot[3].sensors"), "{e}");
        assert!(fs.contains(&"team.time_step"), "{e}");
        assert!(e.to_string().contains("unknown robot 12"));
    }

    #[test]
    fn rejects_a_team_that_is_not_collectively_observable() {
        let e = with(|f| {
            for r in &mut f.robots {
                r.sensors.retain(|&s| s == 2 || s == 3);
            }
            f.failures.clear();
        })
        .unwrap_err();
        assert!(e.to_string().contains("not collectively observable"), "{e}");
    }

    #[test]
    fn rejects_failures_of_missing_sensors_and_unordered_ticks() {
        let e = with(|f| {
            f.failures[1] = FailureSpec { tick: 100, robot: 7, sensor: 4 };
        })
        .unwrap_err();
        let text = e.to_string();
        assert!(text.contains("failure[2].tick"), "{text}");
        assert!(text.contains("robot 7 has no working sensor 4"), "{text}");
    }

    #[test]
    fn rejects_duplicate_ids_and_out_of_arena_poses() {
        let e = with(|f| {
            f.robots[1].id = 1;
            f.robots[4].pose[0] = 5.0;
        })
        .unwrap_err();
        let fs = fields(&e);
        assert!(fs.contains(&"robot[2].id") && fs.contains(&"robot[5].pose"), "{e}");
    }

    #[test]
    fn toml_errors_name_the_line_and_unknown_fields() {
        let bad = PAPER.replace("ticks = 1050", "ticks = 1050\ntick_rate = 3");
        let e = Scenario::from_toml_str(&bad, "x.toml").unwrap_err();
        assert!(e.to_string().contains("tick_rate"), "{e}");
        assert!(e.problems[0].field.starts_with("line "), "{e}");
        let e = Scenario::from_toml_str("[process]\ndrones = \"five\"", "y.toml").unwrap_err();
        assert!(e.to_string().contains("y.toml"));
    }

    #[test]
    fn explicit_matrices_work() {
        let text = r#"
[process]
a = [[0.0, 1.0], [0.0, 0.0]]
b = [[0.0], [1.0]]
initial_state = [0.0, 0.0]
[sensors]
matrices = [[[1.0, 0.0]], [[0.0, 1.0]]]
[team]
gramian_horizon = 1.0
ticks = 10
communication_range = 0.8
[[robot]]
id = 1
pose = [0.0, 0.0, 0.0]
sensors = [2]
[[robot]]
id = 2
pose = [0.5, 0.0, 0.0]
sensors = [1]
"#;
        let s = Scenario::from_toml_str(text, "explicit").unwrap();
        assert_eq!(s.team.state_dim(), 2);
        assert!(s.team.is_set_observable(0b01));
        assert!(!s.team.is_set_observable(0b10));
        assert_eq!(s.initial_graph.edges(), vec![(0, 1)]);
        let e = Scenario::from_toml_str(&text.replace("[[1.0, 0.0]]", "[[1.0, 0.0, 3.0]]"), "explicit").unwrap_err();
        assert!(e.problems[0].field.starts_with("sensors.matrices[1]"), "{e}");
    }

    #[test]
    fn round_trips_through_toml() {
        let s = Scenario::from_toml_str(PAPER, "paper").unwrap();
        let again = Scenario::from_toml_str(&s.to_toml(), "again").unwrap();
        assert_eq!(again.file, s.file);
    }
}
