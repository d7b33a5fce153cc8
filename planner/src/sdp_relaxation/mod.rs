//! The authors' generic method, kept as a reference and a benchmark baseline: the MISDP of eqs.
//! (MISDP_obj)–(topology_near) solved by branch and bound over its SDP relaxation (Clarabel).
//!
//! Formulation (per node, see `relaxation`): Π is relaxed to p_e ∈ [0, 1] for every robot pair e;
//! each robot i has a symmetric Δ_i with [[Δ_i, I], [I, O_i(p)]] ⪰ 0, O_i(p) = S_i + Σ_j p_ij S_j;
//! connectivity is L(p) + 11ᵀ/N ⪰ μI with μ = 4/(N(N−1)) (λ₂ ≥ 4/(N·diam) for every connected
//! graph, so on binary p the LMI is exactly connectivity); the Frobenius budget ‖Π − Ā‖²_F ≤ 2e is
//! the linear Σ_{a_e=0} p_e + Σ_{a_e=1} (1 − p_e) ≤ e, equal to ‖Π − Ā‖²_F / 2 on binary Π.
//! The objective is (1/N) Σ_i tr(Δ_i).
//!
//! Branch and bound (see `branch_and_bound`): best-first on the relaxation bound, branching on the
//! most fractional p_e; every relaxation is rounded and the binary graphs are evaluated exactly with
//! `TeamModel::objective`.
//!
//! Threads: OpenBLAS is limited to one thread before the first solve (`limit_blas_threads`): the
//! 2n×2n blocks are too small to gain from threading and threaded BLAS was ≈6× slower under load
//! (shared/notes/misdp.md). Setting `OPENBLAS_NUM_THREADS` from `main` would be too late, since
//! OpenBLAS reads it in its library constructor.

mod branch_and_bound;
mod enumeration;
mod relaxation;

pub use branch_and_bound::{plan_by_sdp_branch_and_bound, solve_misdp_by_sdp_branch_and_bound, SdpPlanOutcome};
pub use enumeration::{enumerate_misdp, EnumerationOutcome};
pub use relaxation::{robot_pairs, solve_relaxation, RelaxationOutcome};

use std::time::Duration;
use team_model::Graph;
use thiserror::Error;

/// Default relative optimality gap: a node is pruned when its bound ≥ incumbent·(1 − 1e-7). The
/// interior-point solver's own relative accuracy (≈1e-8, Clarabel's default gap tolerances) sits
/// below it.
pub const DEFAULT_REL_GAP: f64 = 1e-7;

/// Limits and tolerances of the SDP branch and bound.
#[derive(Debug, Clone, PartialEq)]
pub struct SdpBnbOptions {
    /// Relative optimality gap for pruning (`DEFAULT_REL_GAP`).
    pub rel_gap: f64,
    /// Most branch-and-bound nodes to process; reaching it ends the search unproved.
    pub max_nodes: u64,
    /// Wall-time limit; reaching it ends the search unproved.
    pub time_limit: Option<Duration>,
}

impl Default for SdpBnbOptions {
    fn default() -> Self {
        Self { rel_gap: DEFAULT_REL_GAP, max_nodes: 100_000, time_limit: None }
    }
}

/// Result of one MISDP solve by SDP branch and bound.
#[derive(Debug, Clone, PartialEq)]
pub struct SdpBnbOutcome {
    /// Best binary graph found (within budget, connected, team OHO), if any.
    pub graph: Option<Graph>,
    /// Exact J of `graph` (`TeamModel::objective`).
    pub objective: Option<f64>,
    /// Valid lower bound on the optimum (+∞ when infeasibility was proved).
    pub lower_bound: f64,
    /// The search finished: `graph` is optimal within `rel_gap` (or `None` is proved infeasible).
    pub proved_optimal: bool,
    /// Branch-and-bound nodes processed.
    pub nodes: u64,
    /// SDP relaxations solved.
    pub relaxations: u64,
    /// Relaxations the solver could not finish (neither solved nor infeasible); such a node was
    /// branched on with its parent's bound, so the result stays exact.
    pub solver_failures: u64,
    pub solve_time: Duration,
}

/// Problems with the input of a MISDP solve.
#[derive(Debug, Error, PartialEq)]
pub enum SdpBnbError {
    #[error("Γ has {gamma} robots but the previous graph has {graph}")]
    RobotCount { gamma: usize, graph: usize },
    #[error("the MISDP needs at least 2 robots, got {0}")]
    TooFewRobots(usize),
    #[error("{got} fixings given, the instance has {expected} robot pairs")]
    FixingCount { expected: usize, got: usize },
    #[error("the relative gap must be finite and in [0, 1), got {0}")]
    BadGap(f64),
    #[error("the SDP solver rejected the relaxation: {0}")]
    Solver(String),
}
