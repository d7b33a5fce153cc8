//! The `exact` policy: the lexicographic optimum — first the fewest edge changes that make every
//! alive robot OHO with a connected graph, then, among those graphs, the minimum J.
//!
//! Structure used (and why it is exact):
//! - Some minimum-change solution, and in fact every one, only adds edges: a removal could be
//!   undone, keeping feasibility (OHO and connectivity are monotone in the edge set) with one
//!   change fewer.
//! - Every edge (u, v) of a minimum-change solution touches a robot that lost OHO, or joins two
//!   components of the previous graph: otherwise u and v are OHO already in the previous graph
//!   (so without the edge), and u, v are joined by a previous path, so dropping the edge keeps
//!   feasibility with one change fewer. Only those edges are candidates.
//! - Budgets k = 1, 2, … are searched in turn; the search for k either proves that no feasible
//!   set of ≤ k candidates exists or returns the minimum J among them — which, because every
//!   smaller budget was infeasible, is the minimum J among the minimum-change graphs. This ends:
//!   adding every candidate joins each lost robot to every alive robot (its neighbourhood then
//!   holds all alive sensors, observable since the alive team is collectively observable) and
//!   joins every pair of components.

use super::search::{Evaluator, Searcher};
use super::{edge_cost_fn, Decision, PlanRequest, Prepared, DEFAULT_NODE_LIMIT};
use team_model::{Graph, RobotSet};

pub(crate) fn decide(req: &PlanRequest, prep: &Prepared) -> Decision {
    if !prep.collectively_observable {
        return Decision::infeasible(prep, true, 0, 0.0);
    }
    if prep.lost.is_empty() && prep.connected {
        return Decision::keep(prep, req.previous);
    }
    let (component, _) = prep.base.components(&prep.alive);
    let lost: RobotSet = prep.lost.iter().copied().collect();
    let candidates: Vec<(usize, usize)> = prep
        .non_edges()
        .into_iter()
        .filter(|&(u, v)| lost.contains(u) || lost.contains(v) || component[u] != component[v])
        .collect();
    let cost = edge_cost_fn(req);
    let mut ev = Evaluator::new(req.model, req.resources, &prep.base, &prep.alive, &candidates, &cost);
    let limit = req.node_limit.unwrap_or(DEFAULT_NODE_LIMIT);
    let mut nodes = 0;
    let mut proved = true;
    for budget in 1..=candidates.len() {
        let result = Searcher::new(&mut ev, budget, limit.saturating_sub(nodes)).run();
        nodes += result.nodes;
        // An unproven "infeasible" leaves the minimum number of changes unknown.
        proved &= result.proved;
        if let Some((edges, _)) = result.best {
            let mut g: Graph = prep.base.clone();
            for (u, v) in edges {
                g.add_edge(u, v);
            }
            return Decision::reconfigured(g, proved, nodes, result.gap);
        }
        if nodes >= limit {
            break;
        }
    }
    Decision::infeasible(prep, false, nodes, f64::INFINITY)
}
