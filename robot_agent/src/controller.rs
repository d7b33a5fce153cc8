//! The FCBF controller of eq. (minQP2): each robot picks the minimum-norm single-integrator
//! velocity of its projection point that assembles its edges of the commanded graph in finite
//! time (its half share of eq. (admissibleInputs)), subject to Robotarium-style safety
//! barriers (inter-robot distance, arena walls) and an octagonal speed limit. The 2-variable QP
//! is solved exactly (`min_norm_point`); when the rows admit no velocity, the relaxed QP with
//! slacks on the connectivity rows is solved with clarabel. The single-integrator velocity is
//! then mapped to unicycle commands.
//!
//! All positions used here are projection points `p + d [cos θ, sin θ]`, so `delta` and
//! `safety_radius` are distances between projection points.

use std::f64::consts::PI;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};

pub use team_model::scenario::{ROBOTARIUM_MAX_ANGULAR_VELOCITY, ROBOTARIUM_MAX_LINEAR_VELOCITY};

/// Weight of the Robotarium wall barrier relative to the inter-robot barrier gain
/// (`b = 0.4 κ (bound − D_s/2 − x)³` in `create_single_integrator_barrier_certificate_with_boundary`).
const WALL_GAIN_FACTOR: f64 = 0.4;
/// Relative excess over `v_max` tolerated from the solver before the output is rescaled.
const SPEED_TOLERANCE: f64 = 1e-9;

/// Rectangular arena `[x_min, x_max] × [y_min, y_max]` (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arena {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
}

impl Arena {
    /// The Robotarium testbed `[-1.6, 1.6] × [-1, 1]`.
    pub const ROBOTARIUM: Arena = Arena {
        x_min: -1.6,
        x_max: 1.6,
        y_min: -1.0,
        y_max: 1.0,
    };
}

/// Parameters of [`FcbfController`]. Lengths in metres, speeds in m/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FcbfParams {
    /// Δ of the Δ-disk graph: an edge (i, j) is assembled when ‖x_i − x_j‖ ≤ Δ.
    pub delta: f64,
    /// γ > 0 of ᾱ(h) = γ sign(h) |h|^ρ.
    pub gamma: f64,
    /// ρ ∈ [0, 1) of ᾱ.
    pub rho: f64,
    /// D_s: minimum distance between projection points.
    pub safety_radius: f64,
    /// κ of the safety barriers ḣ ≥ −κ h³.
    pub barrier_gain: f64,
    /// Speed limit of the projection point.
    pub v_max: f64,
    pub arena: Arena,
    /// d: distance of the projection point ahead of the wheel axle.
    pub projection_distance: f64,
    /// Only robots whose projection points are closer than this get a collision row
    /// (`f64::INFINITY`: all robots; rows that cannot bind under the speed limit are dropped anyway).
    pub sensing_radius: f64,
    /// Weight w of the penalty w s² on each FCBF slack in the fallback QP.
    pub slack_weight: f64,
}

impl Default for FcbfParams {
    /// Paper scenario and Robotarium defaults.
    fn default() -> Self {
        Self {
            delta: 0.8,
            gamma: 2.0,
            rho: 0.5,
            safety_radius: 0.17,
            barrier_gain: 100.0,
            v_max: ROBOTARIUM_MAX_LINEAR_VELOCITY,
            arena: Arena::ROBOTARIUM,
            projection_distance: team_model::graph::ROBOT_REFERENCE_OFFSET,
            sensing_radius: f64::INFINITY,
            slack_weight: 1e4,
        }
    }
}

/// Unicycle command limits (absolute values).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleLimits {
    pub max_linear_velocity: f64,
    pub max_angular_velocity: f64,
}

impl Default for UnicycleLimits {
    fn default() -> Self {
        Self {
            max_linear_velocity: ROBOTARIUM_MAX_LINEAR_VELOCITY,
            max_angular_velocity: ROBOTARIUM_MAX_ANGULAR_VELOCITY,
        }
    }
}

/// Bad parameters or inputs.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    #[error("parameter {name} = {value} is invalid: {requirement}")]
    BadParameter {
        name: &'static str,
        value: f64,
        requirement: &'static str,
    },
    #[error("robot index {index} is out of range for {robots} poses")]
    RobotOutOfRange { index: usize, robots: usize },
    #[error("robot {robot} lists itself as a desired neighbour")]
    SelfNeighbour { robot: usize },
    #[error("pose of robot {robot} is not finite: {pose:?}")]
    NonFinitePose { robot: usize, pose: [f64; 3] },
    #[error("{name} is not finite")]
    NonFiniteInput { name: &'static str },
}

/// Which QP produced the command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlMode {
    /// All FCBF, safety, wall and speed rows hold.
    Nominal,
    /// The FCBF rows needed slack (typically while the speed limit binds); safety rows hold.
    FcbfSlack,
    /// Even the relaxed QP failed (e.g. safety already violated): zero velocity.
    Stopped,
}

/// Result of one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutcome {
    /// Projection-point velocity (m/s), finite, ‖u‖ ≤ v_max.
    pub u: [f64; 2],
    pub mode: ControlMode,
    /// Largest FCBF slack used (0 unless `mode == FcbfSlack`).
    pub max_slack: f64,
}

impl ControlOutcome {
    fn stopped() -> Self {
        Self {
            u: [0.0, 0.0],
            mode: ControlMode::Stopped,
            max_slack: 0.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RowKind {
    /// Connectivity (FCBF) row: may be relaxed by a slack.
    Fcbf,
    /// Safety, wall or speed row: never relaxed.
    Hard,
}

/// One inequality `aᵀ u ≤ b`.
#[derive(Debug, Clone, Copy)]
struct Row {
    a: [f64; 2],
    b: f64,
    kind: RowKind,
}

/// Per-robot FCBF controller; holds reusable buffers.
#[derive(Debug, Clone)]
pub struct FcbfController {
    params: FcbfParams,
    rows: Vec<Row>,
}

impl FcbfController {
    pub fn new(params: FcbfParams) -> Result<Self, ControllerError> {
        validate(&params)?;
        Ok(Self {
            params,
            rows: Vec::new(),
        })
    }

    pub fn params(&self) -> &FcbfParams {
        &self.params
    }

    /// Projection-point velocity for robot `me` (0-based index into `poses`, which holds the
    /// `[x, y, θ]` pose of every robot) given its neighbours in the commanded graph.
    /// Errors name bad input; solver failures give `ControlMode::Stopped`.
    pub fn compute(
        &mut self,
        me: usize,
        poses: &[[f64; 3]],
        desired_neighbours: &[usize],
    ) -> Result<ControlOutcome, ControllerError> {
        check_inputs(me, poses, desired_neighbours)?;
        let d = self.params.projection_distance;
        let x_me = projection_point(poses[me], d);
        let others: Vec<[f64; 2]> = poses.iter().map(|&p| projection_point(p, d)).collect();

        self.rows.clear();
        for &j in desired_neighbours {
            self.rows.push(fcbf_row(&self.params, x_me, others[j]));
        }
        for (j, &x_j) in others.iter().enumerate() {
            if j != me && distance(x_me, x_j) < self.params.sensing_radius {
                self.rows.extend(collision_row(&self.params, x_me, x_j));
            }
        }
        self.rows.extend(wall_rows(&self.params, x_me));
        self.rows.extend(speed_rows(self.params.v_max));

        let outcome = match min_norm_point(&self.rows) {
            Some(u) => ControlOutcome {
                u,
                mode: ControlMode::Nominal,
                max_slack: 0.0,
            },
            None if self.rows.iter().any(|r| r.kind == RowKind::Fcbf) => {
                match solve_qp(&self.rows, Some(self.params.slack_weight)) {
                    Some((u, max_slack)) => ControlOutcome {
                        u,
                        mode: ControlMode::FcbfSlack,
                        max_slack,
                    },
                    None => ControlOutcome::stopped(),
                }
            }
            None => ControlOutcome::stopped(),
        };
        Ok(within_speed_limit(outcome, self.params.v_max))
    }
}

/// ᾱ_{ρ,γ}(h) = γ sign(h) |h|^ρ of eq. (alpha), with sign(0) = 0.
pub fn alpha_bar(h: f64, gamma: f64, rho: f64) -> f64 {
    if h == 0.0 {
        0.0
    } else {
        gamma * h.signum() * h.abs().powf(rho)
    }
}

/// Projection point `p + d [cos θ, sin θ]` of the pose `[x, y, θ]`.
pub fn projection_point(pose: [f64; 3], d: f64) -> [f64; 2] {
    [pose[0] + d * pose[2].cos(), pose[1] + d * pose[2].sin()]
}

/// Maps a projection-point velocity to unicycle `(v, ω)`:
/// v = cos θ u_x + sin θ u_y, ω = (−sin θ u_x + cos θ u_y)/d, both scaled by one factor when
/// either exceeds its limit, so the projection point still moves along u (clipping each alone
/// would turn the command, and the barrier rows hold only for commands along u).
pub fn si_to_unicycle(
    u: [f64; 2],
    heading: f64,
    d: f64,
    limits: UnicycleLimits,
) -> Result<(f64, f64), ControllerError> {
    if !(u[0].is_finite() && u[1].is_finite()) {
        return Err(ControllerError::NonFiniteInput {
            name: "single-integrator velocity",
        });
    }
    if !heading.is_finite() {
        return Err(ControllerError::NonFiniteInput { name: "heading" });
    }
    positive("projection distance", d)?;
    positive("max linear velocity", limits.max_linear_velocity)?;
    positive("max angular velocity", limits.max_angular_velocity)?;
    let (sin, cos) = heading.sin_cos();
    let v = cos * u[0] + sin * u[1];
    let omega = (-sin * u[0] + cos * u[1]) / d;
    let (v_max, omega_max) = (limits.max_linear_velocity, limits.max_angular_velocity);
    let scale = (v.abs() / v_max).max(omega.abs() / omega_max).max(1.0);
    // The clamp only removes the division's rounding on the binding component.
    Ok(((v / scale).clamp(-v_max, v_max), (omega / scale).clamp(-omega_max, omega_max)))
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Robot i's half of the FCBF for edge (i, j), x_j static:
/// −2(x_i − x_j)ᵀ u + ᾱ(h)/2 ≥ 0, h = Δ² − ‖x_i − x_j‖².
fn fcbf_row(params: &FcbfParams, x_i: [f64; 2], x_j: [f64; 2]) -> Row {
    let diff = [x_i[0] - x_j[0], x_i[1] - x_j[1]];
    let h = params.delta * params.delta - (diff[0] * diff[0] + diff[1] * diff[1]);
    Row {
        a: [2.0 * diff[0], 2.0 * diff[1]],
        b: alpha_bar(h, params.gamma, params.rho) / 2.0,
        kind: RowKind::Fcbf,
    }
}

/// Robot i's half of the collision barrier: 2(x_i − x_j)ᵀ u + (κ/2) h³ ≥ 0,
/// h = ‖x_i − x_j‖² − D_s². `None` when the row cannot bind inside the speed limit.
fn collision_row(params: &FcbfParams, x_i: [f64; 2], x_j: [f64; 2]) -> Option<Row> {
    let diff = [x_i[0] - x_j[0], x_i[1] - x_j[1]];
    let h = diff[0] * diff[0] + diff[1] * diff[1] - params.safety_radius * params.safety_radius;
    let a = [-2.0 * diff[0], -2.0 * diff[1]];
    let b = params.barrier_gain / 2.0 * h.powi(3);
    binding_row(a, b, params.v_max)
}

/// Robotarium wall barriers: ±u ≤ 0.4 κ (distance to the wall shrunk by D_s/2)³.
fn wall_rows(params: &FcbfParams, x: [f64; 2]) -> impl Iterator<Item = Row> {
    let margin = params.safety_radius / 2.0;
    let gain = WALL_GAIN_FACTOR * params.barrier_gain;
    let arena = params.arena;
    let walls = [
        ([1.0, 0.0], arena.x_max - margin - x[0]),
        ([-1.0, 0.0], x[0] - arena.x_min - margin),
        ([0.0, 1.0], arena.y_max - margin - x[1]),
        ([0.0, -1.0], x[1] - arena.y_min - margin),
    ];
    let v_max = params.v_max;
    walls
        .into_iter()
        .filter_map(move |(a, clearance)| binding_row(a, gain * clearance.powi(3), v_max))
}

/// Keeps `aᵀu ≤ b` only if some u with ‖u‖ ≤ v_max could violate it; dropping the others
/// leaves the feasible set unchanged and keeps huge cubic right-hand sides out of the QP.
fn binding_row(a: [f64; 2], b: f64, v_max: f64) -> Option<Row> {
    (b < a[0].hypot(a[1]) * v_max).then_some(Row {
        a,
        b,
        kind: RowKind::Hard,
    })
}

/// Regular octagon inscribed in the disc of radius v_max (facet normals at kπ/4, facet
/// distance v_max cos(π/8)), so every feasible u satisfies ‖u‖ ≤ v_max.
fn speed_rows(v_max: f64) -> impl Iterator<Item = Row> {
    let offset = v_max * (PI / 8.0).cos();
    (0..8).map(move |k| {
        let angle = k as f64 * PI / 4.0;
        Row {
            a: [angle.cos(), angle.sin()],
            b: offset,
            kind: RowKind::Hard,
        }
    })
}

/// Relative tolerance of the feasibility test in [`min_norm_point`]:
/// `aᵀu − b ≤ tol · max(‖a‖‖u‖, |b|, 1)`.
const FEASIBILITY_TOLERANCE: f64 = 1e-9;

/// The nominal QP, min ‖u‖² subject to the rows, solved exactly in the plane: the optimum is
/// the origin, the projection of the origin onto one row's line, or the meeting point of two
/// rows' lines (the face of the polygon it lies on has dimension 2, 1 or 0), so the feasible
/// candidate of least norm is the optimum. `None` when no candidate is feasible (the rows
/// admit no u). Profiling showed clarabel's interior-point solve, set up afresh every tick, was
/// a third of an agent's CPU time for this 2-variable problem; clarabel still solves the
/// slack problem and checks this one in the tests.
fn min_norm_point(rows: &[Row]) -> Option<[f64; 2]> {
    // ‖a‖ of each row, once (not once per candidate).
    let row_norms: Vec<f64> = rows.iter().map(|r| r.a[0].hypot(r.a[1])).collect();
    let feasible = |u: [f64; 2], u_norm: f64| {
        rows.iter().zip(&row_norms).all(|(r, &a_norm)| {
            let scale = (a_norm * u_norm).max(r.b.abs()).max(1.0);
            r.a[0] * u[0] + r.a[1] * u[1] - r.b <= FEASIBILITY_TOLERANCE * scale
        })
    };
    let mut candidates: Vec<Candidate> = Vec::with_capacity(1 + rows.len() * (rows.len() + 1) / 2);
    let mut push = |u: [f64; 2]| {
        if u[0].is_finite() && u[1].is_finite() {
            let order = candidates.len();
            candidates.push(Candidate { norm2: u[0] * u[0] + u[1] * u[1], order, u });
        }
    };
    push([0.0, 0.0]);
    for (i, r) in rows.iter().enumerate() {
        let norm2 = r.a[0] * r.a[0] + r.a[1] * r.a[1];
        if norm2 > f64::MIN_POSITIVE {
            push([r.a[0] * r.b / norm2, r.a[1] * r.b / norm2]);
        }
        for (q, &q_norm) in rows[i + 1..].iter().zip(&row_norms[i + 1..]) {
            let det = r.a[0] * q.a[1] - r.a[1] * q.a[0];
            // Parallel lines meet nowhere (or everywhere: then a projection covers them).
            if det.abs() > 1e-12 * row_norms[i] * q_norm {
                push([(r.b * q.a[1] - q.b * r.a[1]) / det, (r.a[0] * q.b - q.a[0] * r.b) / det]);
            }
        }
    }
    // Candidates by increasing norm, popped until one is feasible: building the heap is linear,
    // and the optimum is usually among the first few (a full sort of the O(rows²) candidates
    // was most of this function at N = 64).
    let mut heap = std::collections::BinaryHeap::from(candidates);
    while let Some(c) = heap.pop() {
        if feasible(c.u, c.norm2.sqrt()) {
            return Some(c.u);
        }
    }
    None
}

/// A candidate optimum of [`min_norm_point`], ordered so that a max-heap pops the least norm
/// first, and of equal norms the one found first (the same result as a stable sort).
#[derive(Debug, Clone, Copy)]
struct Candidate {
    norm2: f64,
    order: usize,
    u: [f64; 2],
}

impl PartialEq for Candidate {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == std::cmp::Ordering::Equal
    }
}

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        other.norm2.total_cmp(&self.norm2).then(other.order.cmp(&self.order))
    }
}

/// Solves min ‖u‖² (+ w Σ s² when `slack_weight` is given, one s ≥ 0 per FCBF row) subject
/// to the rows. Returns u and the largest slack, or `None` unless clarabel reports
/// Solved/AlmostSolved with a finite solution.
fn solve_qp(rows: &[Row], slack_weight: Option<f64>) -> Option<([f64; 2], f64)> {
    // Astronomically distant poses overflow the cubic barriers; do not feed inf/NaN to the solver.
    if rows
        .iter()
        .any(|r| !(r.a[0].is_finite() && r.a[1].is_finite() && r.b.is_finite()))
    {
        return None;
    }
    let fcbf_count = rows.iter().filter(|r| r.kind == RowKind::Fcbf).count();
    let slacks = if slack_weight.is_some() {
        fcbf_count
    } else {
        0
    };
    let n = 2 + slacks;
    let m = rows.len() + slacks;

    // Objective ½ zᵀ P z with P = diag(2, 2, 2w, ...) (diagonal, hence upper triangular).
    let weight = slack_weight.unwrap_or(0.0);
    let p_diag: Vec<f64> = (0..n)
        .map(|k| if k < 2 { 2.0 } else { 2.0 * weight })
        .collect();
    let p = CscMatrix::new(n, n, (0..=n).collect(), (0..n).collect(), p_diag);
    let q = vec![0.0; n];

    // Rows A z ≤ b: the given rows (FCBF row k gets −s_k), then −s_k ≤ 0.
    let mut tri_rows = Vec::with_capacity(2 * m + slacks);
    let mut tri_cols = Vec::with_capacity(2 * m + slacks);
    let mut tri_vals = Vec::with_capacity(2 * m + slacks);
    let mut b = Vec::with_capacity(m);
    let mut slack_index = 0;
    for (r, row) in rows.iter().enumerate() {
        for (c, &value) in row.a.iter().enumerate() {
            if value != 0.0 {
                tri_rows.push(r);
                tri_cols.push(c);
                tri_vals.push(value);
            }
        }
        if slacks > 0 && row.kind == RowKind::Fcbf {
            tri_rows.push(r);
            tri_cols.push(2 + slack_index);
            tri_vals.push(-1.0);
            slack_index += 1;
        }
        b.push(row.b);
    }
    for k in 0..slacks {
        tri_rows.push(rows.len() + k);
        tri_cols.push(2 + k);
        tri_vals.push(-1.0);
        b.push(0.0);
    }
    let a = CscMatrix::new_from_triplets(m, n, tri_rows, tri_cols, tri_vals);
    let cones = [NonnegativeConeT(m)];

    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, solver_settings()).ok()?;
    solver.solve();
    let solution = &solver.solution;
    if !matches!(
        solution.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ) {
        return None;
    }
    let x = &solution.x;
    if x.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let max_slack = x[2..].iter().fold(0.0_f64, |acc, &s| acc.max(s));
    Some(([x[0], x[1]], max_slack))
}

/// Clarabel's default tolerances (tol_gap_abs = tol_gap_rel = tol_feas = 1e-8,
/// tol_infeas_abs/rel = 1e-8; the "almost" variants 5e-5/5e-5/1e-4) suit this tiny,
/// well-scaled QP, which converges in ~10–20 interior-point iterations.
fn solver_settings() -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        max_iter: 100,
        ..DefaultSettings::default()
    }
}

/// Guards against solver round-off: a speed above v_max (by more than the relative
/// tolerance) is scaled back onto the limit.
fn within_speed_limit(mut outcome: ControlOutcome, v_max: f64) -> ControlOutcome {
    let speed = outcome.u[0].hypot(outcome.u[1]);
    if speed > v_max * (1.0 + SPEED_TOLERANCE) {
        let scale = v_max / speed;
        outcome.u = [outcome.u[0] * scale, outcome.u[1] * scale];
    }
    outcome
}

fn check_inputs(
    me: usize,
    poses: &[[f64; 3]],
    desired_neighbours: &[usize],
) -> Result<(), ControllerError> {
    let robots = poses.len();
    if me >= robots {
        return Err(ControllerError::RobotOutOfRange { index: me, robots });
    }
    for &j in desired_neighbours {
        if j >= robots {
            return Err(ControllerError::RobotOutOfRange { index: j, robots });
        }
        if j == me {
            return Err(ControllerError::SelfNeighbour { robot: me });
        }
    }
    for (robot, pose) in poses.iter().enumerate() {
        if pose.iter().any(|v| !v.is_finite()) {
            return Err(ControllerError::NonFinitePose { robot, pose: *pose });
        }
    }
    Ok(())
}

fn positive(name: &'static str, value: f64) -> Result<(), ControllerError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ControllerError::BadParameter {
            name,
            value,
            requirement: "must be finite and > 0",
        })
    }
}

fn validate(params: &FcbfParams) -> Result<(), ControllerError> {
    positive("delta", params.delta)?;
    positive("gamma", params.gamma)?;
    if !(params.rho >= 0.0 && params.rho < 1.0) {
        return Err(ControllerError::BadParameter {
            name: "rho",
            value: params.rho,
            requirement: "must be in [0, 1)",
        });
    }
    positive("safety_radius", params.safety_radius)?;
    if params.delta <= params.safety_radius {
        return Err(ControllerError::BadParameter {
            name: "delta",
            value: params.delta,
            requirement: "must exceed safety_radius, or no edge can form safely",
        });
    }
    positive("barrier_gain", params.barrier_gain)?;
    positive("v_max", params.v_max)?;
    positive("projection_distance", params.projection_distance)?;
    if params.sensing_radius.is_nan() || params.sensing_radius <= 0.0 {
        return Err(ControllerError::BadParameter {
            name: "sensing_radius",
            value: params.sensing_radius,
            requirement: "must be > 0 (infinity: all robots)",
        });
    }
    positive("slack_weight", params.slack_weight)?;
    let arena = params.arena;
    for (name, value) in [
        ("arena.x_min", arena.x_min),
        ("arena.x_max", arena.x_max),
        ("arena.y_min", arena.y_min),
        ("arena.y_max", arena.y_max),
    ] {
        if !value.is_finite() {
            return Err(ControllerError::BadParameter {
                name,
                value,
                requirement: "must be finite",
            });
        }
    }
    let requirement = "arena must be wider than safety_radius in x and y";
    if arena.x_max - arena.x_min <= params.safety_radius {
        return Err(ControllerError::BadParameter {
            name: "arena.x_max",
            value: arena.x_max,
            requirement,
        });
    }
    if arena.y_max - arena.y_min <= params.safety_radius {
        return Err(ControllerError::BadParameter {
            name: "arena.y_max",
            value: arena.y_max,
            requirement,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests;
