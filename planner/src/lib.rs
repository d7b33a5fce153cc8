//! Reconfiguration planners: given Γ[k] after a failure, the previous graph Ā[k−1] and the
//! model (A_e, Θ_k), a policy returns the new communication graph or a clear verdict.
//!
//! Policies (`Policy`):
//! - `Exact` (default): the lexicographic optimum — fewest edge changes that make every alive
//!   robot OHO with a connected graph, then minimum J among those graphs (`exact`).
//! - `Paper`: Algorithm 1 of the paper, each e = 1 MISDP solved to proven optimality (`paper`).
//! - `Misdp { budget }`: the paper's MISDP for any e (`misdp::solve_misdp`).
//! - `Greedy`, `Random`: the paper's comparison strategies, one edge per fault (`baselines`);
//!   `BaselineTrigger` says whether every fault or only one that breaks OHO triggers it.
//!
//! Node loss: robots outside `PlanRequest::alive` are dead; their edges are removed (these
//! forced removals are reported in `removed` but are not counted as edge changes) and every
//! policy plans over the alive robots only. J is then the mean over alive robots.
//!
//! Optional distance weight λ ≥ 0 (default 0) with robot positions: the planners minimise
//! J + λ·Σ(length of new edges), so cheaper-to-assemble graphs win ties. `objective` in the
//! outcome is always the plain J.
//!
//! Indices are 0-based here; `instance` converts to the 1-based user format.

pub mod baselines;
mod cover;
pub mod bench;
pub mod exact;
pub mod instance;
pub mod instances;
pub mod misdp;
pub mod paper;
pub mod sdp_relaxation;
mod search;
pub mod study;

pub use misdp::{solve_misdp, MisdpOutcome};

use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};
use team_model::graph::distance;
use team_model::{Graph, RobotSet, SensorSet, TeamModel, MAX_PLANNER_ROBOTS};
use thiserror::Error;

/// Search nodes one decision may explore before it stops with the best graph found so far
/// (`proved_optimal = false`, `gap` > 0). Far above what the paper-sized and N = 100 cases need.
pub const DEFAULT_NODE_LIMIT: u64 = 5_000_000;

/// One planning problem.
#[derive(Debug, Clone)]
pub struct PlanRequest<'a> {
    pub model: &'a TeamModel,
    /// Γ[k]: one sensor set per robot.
    pub resources: &'a [SensorSet],
    /// Ā[k−1]: the graph before this decision.
    pub previous: &'a Graph,
    /// Alive robots; `None` = all alive.
    pub alive: Option<RobotSet>,
    /// The robot whose sensor failed (greedy connects it); `None` = the first robot that lost OHO.
    pub faulty_robot: Option<usize>,
    /// Robot positions, needed only when `distance_weight` > 0.
    pub positions: Option<&'a [[f64; 2]]>,
    /// λ ≥ 0.
    pub distance_weight: f64,
    /// Search node limit per decision; `None` = `DEFAULT_NODE_LIMIT`.
    pub node_limit: Option<u64>,
}

impl<'a> PlanRequest<'a> {
    /// A request with every robot alive, no faulty robot named and no distance weight.
    pub fn new(model: &'a TeamModel, resources: &'a [SensorSet], previous: &'a Graph) -> Self {
        Self { model, resources, previous, alive: None, faulty_robot: None, positions: None, distance_weight: 0.0, node_limit: None }
    }
}

/// Which planner decides.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Policy {
    #[default]
    Exact,
    /// `epsilon`: the regularisation εI added to every O_i when an e = 1 step is infeasible;
    /// `None` = `paper::default_epsilon` (1e-6 × mean trace of the Θ_k).
    Paper { epsilon: Option<f64> },
    Misdp { budget: usize },
    Greedy { trigger: BaselineTrigger },
    Random { seed: u64, trigger: BaselineTrigger },
}

/// When the baselines add their edge. The paper's rule is `EveryFault` ("upon occurrence of a
/// fault", Comparison with other strategies); `OhoLost` acts only when a fault breaks team OHO.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BaselineTrigger {
    #[default]
    EveryFault,
    OhoLost,
}

impl BaselineTrigger {
    pub const ALL: [BaselineTrigger; 2] = [BaselineTrigger::EveryFault, BaselineTrigger::OhoLost];

    pub fn name(&self) -> &'static str {
        match self {
            BaselineTrigger::EveryFault => "every-fault",
            BaselineTrigger::OhoLost => "oho-lost",
        }
    }
}

impl fmt::Display for BaselineTrigger {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Error, PartialEq)]
#[error("unknown baseline trigger `{0}`: expected every-fault or oho-lost")]
pub struct BaselineTriggerParseError(pub String);

impl FromStr for BaselineTrigger {
    type Err = BaselineTriggerParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let name = s.trim().to_ascii_lowercase();
        BaselineTrigger::ALL.into_iter().find(|t| t.name() == name).ok_or_else(|| BaselineTriggerParseError(s.to_string()))
    }
}

impl Policy {
    pub fn name(&self) -> &'static str {
        match self {
            Policy::Exact => "exact",
            Policy::Paper { .. } => "paper",
            Policy::Misdp { .. } => "misdp",
            Policy::Greedy { .. } => "greedy",
            Policy::Random { .. } => "random",
        }
    }
}

#[derive(Debug, Error, PartialEq)]
#[error("unknown policy `{0}`: expected exact, paper, misdp[:BUDGET], greedy[:TRIGGER] or random[:SEED][:TRIGGER] (TRIGGER every-fault or oho-lost)")]
pub struct PolicyParseError(pub String);

/// `exact`, `paper`, `misdp` (budget 1) or `misdp:E`, `greedy` or `greedy:oho-lost`, `random`
/// (seed 0), `random:S`, `random:S:oho-lost` or `random:oho-lost`.
impl FromStr for Policy {
    type Err = PolicyParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || PolicyParseError(s.to_string());
        let mut parts = s.split(':').map(str::trim);
        let name = parts.next().unwrap_or_default().to_ascii_lowercase();
        let params: Vec<&str> = parts.collect();
        match (name.as_str(), params.as_slice()) {
            ("exact", []) => Ok(Policy::Exact),
            ("paper", []) => Ok(Policy::Paper { epsilon: None }),
            ("greedy", []) => Ok(Policy::Greedy { trigger: BaselineTrigger::default() }),
            ("greedy", [t]) => t.parse().map(|trigger| Policy::Greedy { trigger }).map_err(|_| err()),
            ("misdp", []) => Ok(Policy::Misdp { budget: 1 }),
            ("misdp", [p]) => p.parse().map(|budget| Policy::Misdp { budget }).map_err(|_| err()),
            ("random", []) => Ok(Policy::Random { seed: 0, trigger: BaselineTrigger::default() }),
            ("random", [p]) => match p.parse() {
                Ok(seed) => Ok(Policy::Random { seed, trigger: BaselineTrigger::default() }),
                Err(_) => p.parse().map(|trigger| Policy::Random { seed: 0, trigger }).map_err(|_| err()),
            },
            ("random", [p, t]) => match (p.parse(), t.parse()) {
                (Ok(seed), Ok(trigger)) => Ok(Policy::Random { seed, trigger }),
                _ => Err(err()),
            },
            _ => Err(err()),
        }
    }
}

impl fmt::Display for Policy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Policy::Misdp { budget } => write!(f, "misdp:{budget}"),
            Policy::Greedy { trigger: BaselineTrigger::EveryFault } => f.write_str("greedy"),
            Policy::Greedy { trigger } => write!(f, "greedy:{trigger}"),
            Policy::Random { seed, trigger: BaselineTrigger::EveryFault } => write!(f, "random:{seed}"),
            Policy::Random { seed, trigger } => write!(f, "random:{seed}:{trigger}"),
            other => f.write_str(other.name()),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanStatus {
    /// The previous graph is kept.
    Unchanged,
    /// Edges were added (or dead robots' edges removed).
    Reconfigured,
    /// No graph satisfies the policy's constraints (not collectively observable; for `misdp`,
    /// no graph within the budget).
    Infeasible,
}

impl PlanStatus {
    pub fn as_str(&self) -> &'static str {
        match self {
            PlanStatus::Unchanged => "unchanged",
            PlanStatus::Reconfigured => "reconfigured",
            PlanStatus::Infeasible => "infeasible",
        }
    }
}

/// A decision.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanOutcome {
    pub status: PlanStatus,
    /// The new graph (the previous one minus dead robots' edges when infeasible).
    pub graph: Graph,
    /// Edges (i < j, sorted) of `graph` not in the previous graph.
    pub added: Vec<(usize, usize)>,
    /// Edges (i < j, sorted) of the previous graph not in `graph` (only dead robots' edges).
    pub removed: Vec<(usize, usize)>,
    /// J of `graph` over the alive robots; `None` when some alive robot is not OHO.
    pub objective: Option<f64>,
    /// OHO of every robot in `graph` (dead robots: false).
    pub oho: Vec<bool>,
    /// Every optimisation in the decision was proven optimal (baselines: true, nothing to prove).
    pub proved_optimal: bool,
    pub nodes: u64,
    /// Incumbent minus best open bound of J' (0 when proven).
    pub gap: f64,
    pub solve_time: Duration,
    /// `paper` only: some step solved the regularised MISDP (O_i + εI).
    pub regularised: bool,
    /// Alive robots that are not OHO in the previous graph with Γ[k].
    pub lost_oho: Vec<usize>,
}

#[derive(Debug, Error, PartialEq)]
pub enum PlanError {
    #[error("resources has {got} rows, the previous graph has {expected} robots")]
    ResourceCount { expected: usize, got: usize },
    #[error("positions has {got} entries, the previous graph has {expected} robots")]
    PositionCount { expected: usize, got: usize },
    #[error("position {0} is not finite")]
    BadPosition(usize),
    #[error("distance_weight must be finite and non-negative, got {0}")]
    BadDistanceWeight(f64),
    #[error("distance_weight > 0 needs robot positions")]
    MissingPositions,
    #[error("faulty robot {0} is outside 1..={1}")]
    FaultyRobot(usize, usize),
    #[error("resources of robot {robot} name sensors beyond the catalogue of {sensors}")]
    UnknownSensor { robot: usize, sensors: usize },
    #[error("the paper policy's epsilon must be finite and positive, got {0}")]
    BadEpsilon(f64),
    #[error("the previous graph has {0} robots; planning needs 1..={MAX_PLANNER_ROBOTS}")]
    TeamSize(usize),
}

/// What every policy starts from: the alive robots, the previous graph without dead robots'
/// edges, and which alive robots lost OHO.
#[derive(Debug, Clone)]
pub(crate) struct Prepared {
    pub alive: RobotSet,
    pub base: Graph,
    pub lost: Vec<usize>,
    pub collectively_observable: bool,
    pub connected: bool,
}

impl Prepared {
    pub(crate) fn new(req: &PlanRequest) -> Self {
        let n = req.previous.n();
        let everyone = RobotSet::all(n);
        let alive = req.alive.as_ref().map_or_else(|| everyone.clone(), |a| a.intersection(&everyone));
        let mut base = req.previous.clone();
        for (u, v) in req.previous.edges() {
            if !alive.contains(u) || !alive.contains(v) {
                base.remove_edge(u, v);
            }
        }
        let lost = alive.iter().filter(|&i| !req.model.robot_oho(&base, req.resources, i)).collect();
        let collectively_observable = req.model.is_set_observable(alive.iter().fold(0, |s, i| s | req.resources[i]));
        let connected = base.components(&alive).1 <= 1;
        Self { alive, base, lost, collectively_observable, connected }
    }

    pub(crate) fn is_alive(&self, i: usize) -> bool {
        self.alive.contains(i)
    }

    /// Alive pairs that are not edges of the base graph (i < j).
    pub(crate) fn non_edges(&self) -> Vec<(usize, usize)> {
        let alive: Vec<usize> = self.alive.iter().collect();
        let mut out = Vec::new();
        for (a, &i) in alive.iter().enumerate() {
            for &j in &alive[a + 1..] {
                if !self.base.has_edge(i, j) {
                    out.push((i, j));
                }
            }
        }
        out
    }
}

/// The distance cost λ·‖x_u − x_v‖ of a new edge (0 without a weight).
pub(crate) fn edge_cost_fn<'a>(req: &'a PlanRequest<'a>) -> impl Fn(usize, usize) -> f64 + 'a {
    move |u, v| match req.positions {
        Some(p) if req.distance_weight > 0.0 => req.distance_weight * distance(p[u], p[v]),
        _ => 0.0,
    }
}

/// What a policy decided, before the common bookkeeping.
pub(crate) struct Decision {
    pub status: PlanStatus,
    pub graph: Graph,
    pub proved_optimal: bool,
    pub nodes: u64,
    pub gap: f64,
    pub regularised: bool,
}

impl Decision {
    /// The base graph kept: `Unchanged`, or `Reconfigured` when dead robots' edges went.
    pub(crate) fn keep(prep: &Prepared, previous: &Graph) -> Self {
        let status = if prep.base == *previous { PlanStatus::Unchanged } else { PlanStatus::Reconfigured };
        Self { status, graph: prep.base.clone(), proved_optimal: true, nodes: 0, gap: 0.0, regularised: false }
    }

    pub(crate) fn infeasible(prep: &Prepared, proved_optimal: bool, nodes: u64, gap: f64) -> Self {
        Self { status: PlanStatus::Infeasible, graph: prep.base.clone(), proved_optimal, nodes, gap, regularised: false }
    }

    pub(crate) fn reconfigured(graph: Graph, proved_optimal: bool, nodes: u64, gap: f64) -> Self {
        Self { status: PlanStatus::Reconfigured, graph, proved_optimal, nodes, gap, regularised: false }
    }
}

/// Whether every alive robot is OHO in `graph` and the alive robots are connected. `alive` is a
/// `RobotSet` or the runtime's `u128` mask.
pub fn is_healthy(model: &TeamModel, graph: &Graph, gamma: &[SensorSet], alive: impl Into<RobotSet>) -> bool {
    let alive = alive.into().intersection(&RobotSet::all(graph.n()));
    alive.iter().all(|i| model.robot_oho(graph, gamma, i)) && graph.components(&alive).1 <= 1
}

fn validate(req: &PlanRequest, policy: &Policy) -> Result<(), PlanError> {
    let n = req.previous.n();
    if n == 0 || n > MAX_PLANNER_ROBOTS {
        return Err(PlanError::TeamSize(n));
    }
    if req.resources.len() != n {
        return Err(PlanError::ResourceCount { expected: n, got: req.resources.len() });
    }
    let all = req.model.all_sensors();
    if let Some(robot) = req.resources.iter().position(|&g| g & !all != 0) {
        return Err(PlanError::UnknownSensor { robot: robot + 1, sensors: req.model.sensor_count() });
    }
    if !(req.distance_weight.is_finite() && req.distance_weight >= 0.0) {
        return Err(PlanError::BadDistanceWeight(req.distance_weight));
    }
    if let Some(p) = req.positions {
        if p.len() != n {
            return Err(PlanError::PositionCount { expected: n, got: p.len() });
        }
        if let Some(i) = p.iter().position(|x| !(x[0].is_finite() && x[1].is_finite())) {
            return Err(PlanError::BadPosition(i + 1));
        }
    } else if req.distance_weight > 0.0 {
        return Err(PlanError::MissingPositions);
    }
    if let Some(f) = req.faulty_robot
        && f >= n
    {
        return Err(PlanError::FaultyRobot(f + 1, n));
    }
    if let Policy::Paper { epsilon: Some(e) } = policy
        && !(e.is_finite() && *e > 0.0)
    {
        return Err(PlanError::BadEpsilon(*e));
    }
    Ok(())
}

/// Decides the new graph for one failure (or node loss) under `policy`.
pub fn plan(req: &PlanRequest, policy: &Policy) -> Result<PlanOutcome, PlanError> {
    validate(req, policy)?;
    let started = Instant::now();
    let prep = Prepared::new(req);
    let decision = match policy {
        Policy::Exact => exact::decide(req, &prep),
        Policy::Paper { epsilon } => paper::decide(req, &prep, epsilon.unwrap_or_else(|| paper::default_epsilon(req.model))),
        Policy::Misdp { budget } => misdp::decide(req, &prep, *budget),
        Policy::Greedy { trigger } => baselines::greedy(req, &prep, *trigger),
        Policy::Random { seed, trigger } => baselines::random(req, &prep, *seed, *trigger),
    };
    let solve_time = started.elapsed();
    let (added, removed) = req.previous.difference(&decision.graph);
    let graph = decision.graph;
    let oho = (0..graph.n()).map(|i| prep.is_alive(i) && req.model.robot_oho(&graph, req.resources, i)).collect();
    Ok(PlanOutcome {
        status: decision.status,
        objective: req.model.objective_over(&graph, req.resources, &prep.alive),
        oho,
        added,
        removed,
        graph,
        proved_optimal: decision.proved_optimal,
        nodes: decision.nodes,
        gap: decision.gap,
        solve_time,
        regularised: decision.regularised,
        lost_oho: prep.lost,
    })
}
