//! The `paper` policy: Algorithm 1 (Comm_graph_gen) as written.
//!
//! 1. Infeasible if the alive team is not collectively observable.
//! 2. Unchanged if the previous graph is still team-OHO (and connected).
//! 3. Otherwise repeat: solve the MISDP with e = 1 on the current graph (to proven optimality,
//!    `misdp::search_misdp`) and take Π, until the graph is team-OHO.
//!
//! When two or more robots lost OHO and no single edge makes every O_i non-singular, the e = 1
//! MISDP is infeasible as written and Algorithm 1 would have no Π to take. We then solve the
//! same e = 1 problem on the regularised Gramians O_i + εI (every one positive definite):
//! minimise (1/N) Σ trace((O_i + εI)⁻¹) (+ distance cost) over the single added edge, by
//! enumerating every alive non-edge (removals never help, see `misdp`), and report
//! `regularised = true`. A robot that is not OHO contributes about (dim ker O_i)/ε, so the step
//! prefers the edge that removes the most unobservable directions. If the graph is disconnected
//! (node loss) the regularised step only considers edges that join two components, so that the
//! connectivity constraint is approached as well. The step always adds an edge, even when "no
//! change" would tie (e.g. a partner without sensors), so that the loop progresses.
//!
//! Termination: every iteration either returns (the e = 1 MISDP is feasible, so its Π is
//! team-OHO and connected) or adds one edge that was absent. There are finitely many alive
//! pairs; after all are added the alive graph is complete, which is OHO (every neighbourhood
//! holds every alive sensor, observable by step 1) and connected. So the loop runs at most
//! N(N−1)/2 times.

use super::misdp::search_misdp;
use super::{edge_cost_fn, is_healthy, Decision, PlanRequest, PlanStatus, Prepared};
use std::collections::HashMap;
use team_model::linalg::trace_of_inverse;
use team_model::{Graph, SensorSet, TeamModel};

/// ε relative to the sensors' scale: 1e-6 × the mean of trace(Θ_k) over the catalogue.
pub const EPSILON_RELATIVE_TO_MEAN_SENSOR_TRACE: f64 = 1e-6;

/// The default ε of the regularised step.
pub fn default_epsilon(model: &TeamModel) -> f64 {
    let r = model.sensor_count();
    let mean = (0..r).map(|k| model.sensor_gramian(k).trace()).sum::<f64>() / r as f64;
    let eps = EPSILON_RELATIVE_TO_MEAN_SENSOR_TRACE * mean;
    if eps.is_finite() && eps > 0.0 { eps } else { EPSILON_RELATIVE_TO_MEAN_SENSOR_TRACE }
}

fn with_base(prep: &Prepared, req: &PlanRequest, base: Graph) -> Prepared {
    let lost = prep.alive.iter().filter(|&i| !req.model.robot_oho(&base, req.resources, i)).collect();
    let connected = base.components(&prep.alive).1 <= 1;
    Prepared { alive: prep.alive.clone(), base, lost, collectively_observable: prep.collectively_observable, connected }
}

pub(crate) fn decide(req: &PlanRequest, prep: &Prepared, epsilon: f64) -> Decision {
    if !prep.collectively_observable {
        return Decision::infeasible(prep, true, 0, 0.0);
    }
    if prep.lost.is_empty() && prep.connected {
        return Decision::keep(prep, req.previous);
    }
    let mut current = prep.base.clone();
    let mut nodes = 0;
    let mut proved = true;
    let mut regularised = false;
    loop {
        let step = with_base(prep, req, current.clone());
        let run = search_misdp(req, &step, 1);
        nodes += run.nodes;
        proved &= run.proved;
        if let Some(g) = run.graph {
            return Decision { status: PlanStatus::Reconfigured, graph: g, proved_optimal: proved, nodes, gap: run.gap, regularised };
        }
        let Some((u, v)) = regularised_step(req, &step, epsilon) else {
            // No alive non-edge is left: unreachable for a collectively observable team.
            return Decision { regularised, ..Decision::infeasible(prep, proved, nodes, f64::INFINITY) };
        };
        current.add_edge(u, v);
        regularised = true;
        nodes += 1;
        if is_healthy(req.model, &current, req.resources, prep.alive.clone()) {
            return Decision { status: PlanStatus::Reconfigured, graph: current, proved_optimal: proved, nodes, gap: 0.0, regularised };
        }
    }
}

/// The single added edge minimising Σ trace((O_i + εI)⁻¹) + N·cost (ties: smallest pair).
fn regularised_step(req: &PlanRequest, step: &Prepared, epsilon: f64) -> Option<(usize, usize)> {
    let model = req.model;
    let gamma = req.resources;
    let n_state = model.state_dim();
    let alive_count = step.alive.len() as f64;
    let cost = edge_cost_fn(req);
    let base_gramians: HashMap<usize, nalgebra::DMatrix<f64>> = step
        .alive
        .iter()
        .map(|i| (i, model.one_hop_gramian(&step.base, gamma, i) + nalgebra::DMatrix::identity(n_state, n_state) * epsilon))
        .collect();
    let mut robot_gramians: HashMap<SensorSet, nalgebra::DMatrix<f64>> = HashMap::new();
    let mut values: HashMap<(usize, SensorSet), f64> = HashMap::new();
    let mut value = |i: usize, partner: Option<SensorSet>| -> f64 {
        let key = (i, partner.map_or(u32::MAX, |p| p));
        if let Some(&v) = values.get(&key) {
            return v;
        }
        let mut m = base_gramians[&i].clone();
        if let Some(p) = partner {
            m += &*robot_gramians.entry(p).or_insert_with(|| model.robot_gramian(p));
        }
        let v = trace_of_inverse(&m).unwrap_or(f64::INFINITY);
        values.insert(key, v);
        v
    };
    let (component, _) = step.base.components(&step.alive);
    let mut best: Option<(f64, (usize, usize))> = None;
    for (u, v) in step.non_edges() {
        if !step.connected && component[u] == component[v] {
            continue;
        }
        let change = value(u, Some(gamma[v])) - value(u, None) + value(v, Some(gamma[u])) - value(v, None) + alive_count * cost(u, v);
        if best.is_none_or(|(b, _)| change < b) {
            best = Some((change, (u, v)));
        }
    }
    best.map(|(_, e)| e)
}
