//! One SDP relaxation of the MISDP with some pairs fixed to 0/1, built for Clarabel 0.11:
//! min qᵀx s.t. Ax + s = b, s ∈ K. PSD cones hold the upper triangle column-major, off-diagonal
//! entries scaled by √2, so an LMI M(x) ⪰ 0 is b = svec(constant part), A = −svec(coefficients).
//! Fixed pairs are substituted into the constants, so only the free p_e are variables.

use super::SdpBnbError;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::DMatrix;
use std::sync::Once;
use std::time::Duration;
use team_model::{Graph, SensorSet, TeamModel};

const SQRT2: f64 = std::f64::consts::SQRT_2;

/// What one relaxation gave.
#[derive(Debug, Clone, PartialEq)]
pub enum RelaxationOutcome {
    /// Solved (or almost solved): `bound` = min(primal, dual objective), a lower bound on every
    /// binary completion up to the solver tolerance; `p[e]` per robot pair (fixed pairs at 0/1).
    Solved { bound: f64, p: Vec<f64>, status: SolverStatus },
    /// No completion can be feasible: proved combinatorially (budget exceeded; the graph of every
    /// pair not fixed to 0 is disconnected or leaves a robot without OHO) or by the solver.
    Infeasible,
    /// The solver stopped without a solution or certificate (iteration/time limit, numerics).
    Failed(SolverStatus),
}

/// The data of one MISDP instance shared by its nodes.
pub(crate) struct MisdpData<'a> {
    pub model: &'a TeamModel,
    pub gamma: &'a [SensorSet],
    pub previous: &'a Graph,
    pub budget: usize,
    /// Robot pairs (i, j), i < j, in lexicographic order: the variables p_e.
    pub pairs: Vec<(usize, usize)>,
    /// S_j = Σ_{k∈Γ_j} Θ_k.
    robot_gramians: Vec<DMatrix<f64>>,
    mu: f64,
}

impl<'a> MisdpData<'a> {
    pub fn new(model: &'a TeamModel, gamma: &'a [SensorSet], previous: &'a Graph, budget: usize) -> Result<Self, SdpBnbError> {
        let robots = previous.n();
        if gamma.len() != robots {
            return Err(SdpBnbError::RobotCount { gamma: gamma.len(), graph: robots });
        }
        if robots < 2 {
            return Err(SdpBnbError::TooFewRobots(robots));
        }
        let pairs = robot_pairs(robots);
        let robot_gramians = gamma.iter().map(|&s| model.robot_gramian(s)).collect();
        let mu = 4.0 / (robots * (robots - 1)) as f64;
        Ok(Self { model, gamma, previous, budget, pairs, robot_gramians, mu })
    }

    pub fn robots(&self) -> usize {
        self.previous.n()
    }

    /// a_e: whether pair e is an edge of the previous graph Ā.
    pub fn was_edge(&self, e: usize) -> bool {
        let (i, j) = self.pairs[e];
        self.previous.has_edge(i, j)
    }

    /// Changes the fixed pairs already spend: Σ over fixed e of |Π_e − a_e|.
    pub fn fixed_changes(&self, fixed: &[Option<bool>]) -> usize {
        fixed.iter().enumerate().filter(|&(e, f)| matches!(f, Some(v) if *v != self.was_edge(e))).count()
    }

    /// The graph with fixed pairs as fixed and every free pair set to `free_value(e)`.
    pub fn graph_with(&self, fixed: &[Option<bool>], free_value: impl Fn(usize) -> bool) -> Graph {
        let mut g = Graph::empty(self.robots()).expect("robot count checked against the previous graph");
        for (e, &(i, j)) in self.pairs.iter().enumerate() {
            if fixed[e].unwrap_or_else(|| free_value(e)) {
                g.add_edge(i, j);
            }
        }
        g
    }

    /// Number of pair changes from Ā to `g`.
    pub fn changes(&self, g: &Graph) -> usize {
        let (added, removed) = self.previous.difference(g);
        added.len() + removed.len()
    }

    /// Exact J of a binary graph if it is feasible for the MISDP (within budget, connected, team
    /// OHO with every O_i numerically positive definite), else `None`.
    pub fn evaluate(&self, g: &Graph) -> Option<f64> {
        if self.changes(g) > self.budget || !g.is_connected() || !self.model.team_oho(g, self.gamma) {
            return None;
        }
        self.model.objective(g, self.gamma)
    }

    /// Combinatorial infeasibility of a node: the budget is exceeded, or even with every free pair
    /// present (O_i(p) and L(p) are monotone in p) the graph is disconnected or some robot lacks OHO.
    pub fn node_is_infeasible(&self, fixed: &[Option<bool>]) -> bool {
        if self.fixed_changes(fixed) > self.budget {
            return true;
        }
        let widest = self.graph_with(fixed, |_| true);
        !widest.is_connected() || !self.model.team_oho(&widest, self.gamma)
    }

    /// Solves the relaxation of the node `fixed` (one entry per pair).
    pub fn solve(&self, fixed: &[Option<bool>], time_limit: Option<Duration>) -> Result<RelaxationOutcome, SdpBnbError> {
        if fixed.len() != self.pairs.len() {
            return Err(SdpBnbError::FixingCount { expected: self.pairs.len(), got: fixed.len() });
        }
        if self.node_is_infeasible(fixed) {
            return Ok(RelaxationOutcome::Infeasible);
        }
        let free: Vec<usize> = (0..self.pairs.len()).filter(|&e| fixed[e].is_none()).collect();
        let conic = self.build(fixed, &free);
        limit_blas_threads();
        let mut settings = DefaultSettings::<f64> { verbose: false, ..DefaultSettings::default() };
        if let Some(t) = time_limit {
            settings.time_limit = t.as_secs_f64().max(1e-3);
        }
        let p_mat = CscMatrix::<f64>::zeros((conic.vars, conic.vars));
        let a_mat = CscMatrix::new_from_triplets(conic.b.len(), conic.vars, conic.rows, conic.cols, conic.vals);
        let mut solver = DefaultSolver::new(&p_mat, &conic.q, &a_mat, &conic.b, &conic.cones, settings)
            .map_err(|e| SdpBnbError::Solver(e.to_string()))?;
        solver.solve();
        let sol = &solver.solution;
        Ok(match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved if sol.obj_val.is_finite() => {
                let dual = if sol.obj_val_dual.is_finite() { sol.obj_val_dual } else { sol.obj_val };
                let mut p: Vec<f64> = fixed.iter().map(|f| if *f == Some(true) { 1.0 } else { 0.0 }).collect();
                for (f, &e) in free.iter().enumerate() {
                    p[e] = sol.x[conic.p_offset + f].clamp(0.0, 1.0);
                }
                RelaxationOutcome::Solved { bound: sol.obj_val.min(dual), p, status: sol.status }
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => RelaxationOutcome::Infeasible,
            other => RelaxationOutcome::Failed(other),
        })
    }

    /// Assembles q, A, b and the cones. Variables: svec(Δ_0), …, svec(Δ_{N−1}), then the free p_e.
    fn build(&self, fixed: &[Option<bool>], free: &[usize]) -> Conic {
        let robots = self.robots();
        let n = self.model.state_dim();
        let tri = n * (n + 1) / 2;
        let p_offset = robots * tri;
        let mut c = Conic::new(p_offset + free.len(), p_offset);
        for i in 0..robots {
            for r in 0..n {
                c.q[i * tri + svec_index(r, r)] = 1.0 / robots as f64;
            }
        }
        if !free.is_empty() {
            self.box_and_budget_rows(&mut c, fixed, free);
            self.connectivity_cone(&mut c, fixed, free);
        }
        for i in 0..robots {
            self.schur_cone(&mut c, fixed, free, i, n, tri);
        }
        c
    }

    /// 0 ≤ p_e ≤ 1 and Σ_{a_e=0} p_e − Σ_{a_e=1} p_e ≤ remaining − #{free e : a_e = 1}.
    fn box_and_budget_rows(&self, c: &mut Conic, fixed: &[Option<bool>], free: &[usize]) {
        let start = c.begin_cone(2 * free.len() + 1);
        for f in 0..free.len() {
            c.entry(start + 2 * f, c.p_offset + f, -1.0);
            c.entry(start + 2 * f + 1, c.p_offset + f, 1.0);
            c.b[start + 2 * f + 1] = 1.0;
        }
        let budget_row = start + 2 * free.len();
        let mut free_edges = 0;
        for (f, &e) in free.iter().enumerate() {
            let was = self.was_edge(e);
            free_edges += was as usize;
            c.entry(budget_row, c.p_offset + f, if was { -1.0 } else { 1.0 });
        }
        let remaining = self.budget as f64 - self.fixed_changes(fixed) as f64;
        c.b[budget_row] = remaining - free_edges as f64;
        c.cones.push(SupportedConeT::NonnegativeConeT(2 * free.len() + 1));
    }

    /// L(p) + 11ᵀ/N − μI ⪰ 0 (only when some pair is free; otherwise connectivity is checked
    /// combinatorially in `node_is_infeasible`).
    fn connectivity_cone(&self, c: &mut Conic, fixed: &[Option<bool>], free: &[usize]) {
        let robots = self.robots();
        let start = c.begin_cone(robots * (robots + 1) / 2);
        let fixed_graph = self.graph_with(fixed, |_| false);
        let constant = fixed_graph.laplacian() + DMatrix::from_element(robots, robots, 1.0 / robots as f64) - DMatrix::identity(robots, robots) * self.mu;
        set_svec_constant(c, start, &constant);
        for (f, &e) in free.iter().enumerate() {
            let (i, j) = self.pairs[e];
            let col = c.p_offset + f;
            c.entry(start + svec_index(i, i), col, -1.0);
            c.entry(start + svec_index(j, j), col, -1.0);
            c.entry(start + svec_index(i, j), col, SQRT2); // −√2 · (L_e)_ij with (L_e)_ij = −1
        }
        c.cones.push(SupportedConeT::PSDTriangleConeT(robots));
    }

    /// [[Δ_i, I], [I, O_i(p)]] ⪰ 0 with O_i(p) = S_i + Σ_{fixed j} S_j + Σ_{free e=(i,j)} p_e S_j.
    fn schur_cone(&self, c: &mut Conic, fixed: &[Option<bool>], free: &[usize], i: usize, n: usize, tri: usize) {
        let start = c.begin_cone(2 * n * (2 * n + 1) / 2);
        for col in 0..n {
            for row in 0..=col {
                c.entry(start + svec_index(row, col), i * tri + svec_index(row, col), -svec_scale(row, col));
            }
            c.b[start + svec_index(col, n + col)] = SQRT2;
        }
        let mut constant = self.robot_gramians[i].clone();
        for (e, &(a, b)) in self.pairs.iter().enumerate() {
            if fixed[e] == Some(true) && (a == i || b == i) {
                constant += &self.robot_gramians[a + b - i];
            }
        }
        for col in 0..n {
            for row in 0..=col {
                c.b[start + svec_index(n + row, n + col)] = svec_scale(row, col) * constant[(row, col)];
            }
        }
        for (f, &e) in free.iter().enumerate() {
            let (a, b) = self.pairs[e];
            if a != i && b != i {
                continue;
            }
            let s = &self.robot_gramians[a + b - i];
            for col in 0..n {
                for row in 0..=col {
                    let v = s[(row, col)];
                    if v != 0.0 {
                        c.entry(start + svec_index(n + row, n + col), c.p_offset + f, -svec_scale(row, col) * v);
                    }
                }
            }
        }
        c.cones.push(SupportedConeT::PSDTriangleConeT(2 * n));
    }
}

/// Conic problem data in triplet form.
struct Conic {
    vars: usize,
    p_offset: usize,
    q: Vec<f64>,
    rows: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

impl Conic {
    fn new(vars: usize, p_offset: usize) -> Self {
        Self { vars, p_offset, q: vec![0.0; vars], rows: vec![], cols: vec![], vals: vec![], b: vec![], cones: vec![] }
    }

    /// Appends `len` rows (b = 0) and returns the first row's index.
    fn begin_cone(&mut self, len: usize) -> usize {
        let start = self.b.len();
        self.b.resize(start + len, 0.0);
        start
    }

    fn entry(&mut self, row: usize, col: usize, v: f64) {
        self.rows.push(row);
        self.cols.push(col);
        self.vals.push(v);
    }
}

fn set_svec_constant(c: &mut Conic, start: usize, m: &DMatrix<f64>) {
    for col in 0..m.ncols() {
        for row in 0..=col {
            c.b[start + svec_index(row, col)] = svec_scale(row, col) * m[(row, col)];
        }
    }
}

/// Position of entry (row, col), row ≤ col, in the column-major upper-triangle vector.
fn svec_index(row: usize, col: usize) -> usize {
    debug_assert!(row <= col);
    col * (col + 1) / 2 + row
}

fn svec_scale(row: usize, col: usize) -> f64 {
    if row == col { 1.0 } else { SQRT2 }
}

/// Limits OpenBLAS (used by Clarabel's PSD cones) to one thread, once per process.
pub(crate) fn limit_blas_threads() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        unsafe extern "C" {
            fn openblas_set_num_threads(threads: std::os::raw::c_int);
        }
        // SAFETY: a plain setter of OpenBLAS's thread count (linked by build.rs), called before
        // this process's first BLAS call from the SDP solver.
        unsafe { openblas_set_num_threads(1) }
    });
}

/// One relaxation of the MISDP on (model, Γ, Ā, budget) with pairs fixed as in `fixed` (one entry
/// per pair (i, j), i < j, lexicographic: `None` free, `Some(b)` fixed to b).
pub fn solve_relaxation(
    model: &TeamModel,
    gamma: &[SensorSet],
    previous: &Graph,
    budget: usize,
    fixed: &[Option<bool>],
) -> Result<RelaxationOutcome, SdpBnbError> {
    MisdpData::new(model, gamma, previous, budget)?.solve(fixed, None)
}

/// Robot pairs (i, j), i < j, in the order `solve_relaxation` expects its fixings.
pub fn robot_pairs(robots: usize) -> Vec<(usize, usize)> {
    (0..robots).flat_map(|i| (i + 1..robots).map(move |j| (i, j))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svec_order_is_column_major_upper_triangle() {
        let order: Vec<(usize, usize)> = (0..3).flat_map(|c| (0..=c).map(move |r| (r, c))).collect();
        for (k, &(r, c)) in order.iter().enumerate() {
            assert_eq!(svec_index(r, c), k);
        }
    }
}
