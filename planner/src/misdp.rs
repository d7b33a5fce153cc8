//! The paper's MISDP (eqs. MISDP_obj … topology_near) for any edge budget e: minimum
//! J = (1/N) Σ trace(O_i⁻¹) subject to ‖Π − Ā[k−1]‖²_F ≤ 2e (at most e edge changes), a
//! connected graph and every O_i ≻ 0, solved to proven optimality by the structured search.
//!
//! Why adding edges only suffices: removing edge (i, j) replaces O_i by O_i − S_j and O_j by
//! O_j − S_i (PSD decreases), which can only raise trace(O⁻¹) (operator monotonicity of X⁻¹),
//! only shrink the neighbourhood sensor sets (so O_i ≻ 0 can only be lost) and can only lower
//! λ₂(L). So for any feasible Π with removals, keeping the removed edges instead gives a
//! feasible Π' with fewer changes and J(Π') ≤ J(Π): some optimum adds edges only (≤ e of them).
//! With the distance weight the same holds (it charges new edges only).

use super::search::{Evaluator, Searcher};
use super::{edge_cost_fn, Decision, PlanRequest, Prepared, DEFAULT_NODE_LIMIT};
use team_model::{Graph, SensorSet, TeamModel};

/// Result of `solve_misdp`.
#[derive(Debug, Clone, PartialEq)]
pub struct MisdpOutcome {
    /// The optimal graph; `None` = infeasible within the budget.
    pub graph: Option<Graph>,
    /// Its J; `None` when infeasible.
    pub objective: Option<f64>,
    /// The optimum (or the infeasibility) is proven (false only when the node limit stopped it).
    pub proved_optimal: bool,
    /// Search nodes explored.
    pub nodes: u64,
}

/// Solves the MISDP with budget e over all robots of `previous` (0-based, `gamma[i]` = Γ row i).
/// Solves it even when `previous` is already feasible (then J can still improve).
pub fn solve_misdp(model: &TeamModel, gamma: &[SensorSet], previous: &Graph, budget: usize) -> MisdpOutcome {
    if gamma.len() != previous.n() || previous.n() == 0 {
        return MisdpOutcome { graph: None, objective: None, proved_optimal: true, nodes: 0 };
    }
    let req = PlanRequest::new(model, gamma, previous);
    let prep = Prepared::new(&req);
    let run = search_misdp(&req, &prep, budget);
    let objective = run.graph.as_ref().and_then(|g| model.objective(g, gamma));
    MisdpOutcome { graph: run.graph, objective, proved_optimal: run.proved, nodes: run.nodes }
}

pub(crate) struct MisdpRun {
    pub graph: Option<Graph>,
    pub proved: bool,
    pub nodes: u64,
    pub gap: f64,
}

/// The MISDP over the alive robots of `prep.base`, candidates = every alive non-edge.
pub(crate) fn search_misdp(req: &PlanRequest, prep: &Prepared, budget: usize) -> MisdpRun {
    let candidates = prep.non_edges();
    let cost = edge_cost_fn(req);
    let mut ev = Evaluator::new(req.model, req.resources, &prep.base, &prep.alive, &candidates, &cost);
    let result = Searcher::new(&mut ev, budget, req.node_limit.unwrap_or(DEFAULT_NODE_LIMIT)).run();
    let graph = result.best.map(|(edges, _)| {
        let mut g = prep.base.clone();
        for (u, v) in edges {
            g.add_edge(u, v);
        }
        g
    });
    MisdpRun { graph, proved: result.proved, nodes: result.nodes, gap: result.gap }
}

/// The `misdp` policy: unchanged when the team is still OHO and connected, otherwise the MISDP.
pub(crate) fn decide(req: &PlanRequest, prep: &Prepared, budget: usize) -> Decision {
    if !prep.collectively_observable {
        return Decision::infeasible(prep, true, 0, 0.0);
    }
    if prep.lost.is_empty() && prep.connected {
        return Decision::keep(prep, req.previous);
    }
    let run = search_misdp(req, prep, budget);
    match run.graph {
        Some(g) => Decision::reconfigured(g, run.proved, run.nodes, run.gap),
        None => Decision::infeasible(prep, run.proved, run.nodes, run.gap),
    }
}
