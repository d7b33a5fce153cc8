//! Teams beyond the runtime's 128 robots: the planners against an independent enumeration where
//! it is feasible (one or two robots lost OHO, so every feasible minimum-change graph adds edges
//! at them), a 1,000-robot JSON instance, and clear errors for oversized input.
//!
//! The enumeration uses only `team_model`: OHO and trace(O_i⁻¹) are properties of a robot's
//! closed neighbourhood, so a new edge changes them at its two endpoints only and J of a
//! candidate graph is J of the base graph with the endpoints' terms replaced. Tolerance:
//! objectives equal to 1e-9 relative.

use planner::instance::Instance;
use planner::instances::generated_instance;
use planner::{plan, solve_misdp, PlanRequest, PlanStatus, Policy};
use serde_json::json;
use team_model::{Graph, SensorSet, TeamModel, MAX_PLANNER_ROBOTS};

const REL_TOL: f64 = 1e-9;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= REL_TOL * b.abs()
}

/// trace(O_i⁻¹) of every robot (∞ when not OHO).
fn values(model: &TeamModel, gamma: &[SensorSet], g: &Graph) -> Vec<f64> {
    (0..g.n()).map(|i| model.robot_trace_inverse(g, gamma, i).unwrap_or(f64::INFINITY)).collect()
}

/// J of `base` plus `edges`, from the base values and the endpoints' new values; `None` when a
/// robot is not OHO. `base` must be connected (adding edges keeps it so).
fn j_with(model: &TeamModel, gamma: &[SensorSet], base: &Graph, base_values: &[f64], edges: &[(usize, usize)]) -> Option<f64> {
    let mut g = base.clone();
    for &(u, v) in edges {
        g.add_edge(u, v);
    }
    let mut touched: Vec<usize> = edges.iter().flat_map(|&(u, v)| [u, v]).collect();
    touched.sort_unstable();
    touched.dedup();
    let mut sum = 0.0;
    for i in 0..g.n() {
        let v = if touched.contains(&i) { model.robot_trace_inverse(&g, gamma, i)? } else { base_values[i] };
        if !v.is_finite() {
            return None;
        }
        sum += v;
    }
    Some(sum / g.n() as f64)
}

fn non_edges_at(g: &Graph, i: usize) -> Vec<(usize, usize)> {
    (0..g.n()).filter(|&j| j != i && !g.has_edge(i, j)).map(|j| (i.min(j), i.max(j))).collect()
}

/// The least J over one added edge (any non-edge), if one makes every robot OHO.
fn best_single_edge(model: &TeamModel, gamma: &[SensorSet], g: &Graph) -> Option<f64> {
    let base_values = values(model, gamma, g);
    let mut best: Option<f64> = None;
    for u in 0..g.n() {
        for v in u + 1..g.n() {
            if g.has_edge(u, v) {
                continue;
            }
            // Only u and v change: a graph with another robot not OHO stays infeasible.
            if base_values.iter().enumerate().any(|(i, x)| i != u && i != v && x.is_infinite()) {
                continue;
            }
            if let Some(j) = j_with(model, gamma, g, &base_values, &[(u, v)]) {
                best = Some(best.map_or(j, |b: f64| b.min(j)));
            }
        }
    }
    best
}

#[test]
fn one_robot_losing_oho_in_a_team_of_150_matches_the_enumeration() {
    let mut checked = 0;
    for seed in 1..=3 {
        let inst = generated_instance(150, 1, seed).expect("instance");
        let want = best_single_edge(&inst.model, &inst.resources, &inst.graph).expect("some single edge restores OHO");
        let req = PlanRequest { faulty_robot: Some(inst.faulty_robot), ..PlanRequest::new(&inst.model, &inst.resources, &inst.graph) };
        for policy in [Policy::Exact, Policy::Paper { epsilon: None }, Policy::Misdp { budget: 1 }] {
            let got = plan(&req, &policy).expect("valid request");
            assert_eq!(got.status, PlanStatus::Reconfigured, "seed {seed} {policy}");
            assert!(got.proved_optimal, "seed {seed} {policy}");
            assert_eq!(got.added.len(), 1, "seed {seed} {policy}: one edge suffices");
            let j = got.objective.expect("feasible");
            assert!(close(j, want), "seed {seed} {policy}: J {j} vs enumeration {want}");
        }
        let misdp = solve_misdp(&inst.model, &inst.resources, &inst.graph, 1);
        assert!(close(misdp.objective.expect("feasible"), want), "seed {seed}: solve_misdp");
        checked += 1;
    }
    assert_eq!(checked, 3);
}

#[test]
fn two_robots_losing_oho_in_a_team_of_150_match_the_enumeration() {
    for seed in 1..=2 {
        let inst = generated_instance(150, 2, seed).expect("instance");
        let (model, gamma, g) = (&inst.model, &inst.resources[..], &inst.graph);
        let [a, b] = inst.losing_oho[..] else { panic!("two robots lost OHO") };
        let base_values = values(model, gamma, g);
        // Fewest changes first: one edge can only be (a, b); otherwise two edges, one at each
        // (every feasible graph touches both, and a third robot's OHO is never at stake).
        let single = (!g.has_edge(a, b)).then(|| j_with(model, gamma, g, &base_values, &[(a.min(b), a.max(b))])).flatten();
        let (changes, want) = match single {
            Some(j) => (1, j),
            None => {
                let mut best = f64::INFINITY;
                for ea in non_edges_at(g, a) {
                    for eb in non_edges_at(g, b) {
                        if ea != eb
                            && let Some(j) = j_with(model, gamma, g, &base_values, &[ea, eb])
                        {
                            best = best.min(j);
                        }
                    }
                }
                (2, best)
            }
        };
        assert!(want.is_finite(), "seed {seed}: the enumeration found a feasible graph");
        let req = PlanRequest::new(model, gamma, g);
        let got = plan(&req, &Policy::Exact).expect("valid request");
        assert!(got.proved_optimal, "seed {seed}");
        assert_eq!(got.added.len(), changes, "seed {seed}: number of changes");
        let j = got.objective.expect("feasible");
        assert!(close(j, want), "seed {seed}: J {j} vs enumeration {want}");
    }
}

/// A ring of `n` robots (n even) on a 2-state process with A_e = 0: sensor 1 sees state 1,
/// sensor 2 state 2, and a robot is OHO iff its closed neighbourhood holds both. Robots alternate
/// sensors 1 and 2 (even robots sensor 1); around robot `blind` (even) the robots at ring
/// distance 1 hold sensor 1 and those at distance 2 sensor 2, so `blind` is the one robot
/// without OHO.
/// The least J' = J + λ·Σ length over every set of at most `budget` added edges that makes every
/// robot OHO, by enumeration (`base` connected).
fn best_edge_set(inst: &planner::instances::Instance, budget: usize, weight: f64) -> Option<f64> {
    let (model, gamma, g) = (&inst.model, &inst.resources[..], &inst.graph);
    let base_values = values(model, gamma, g);
    let pairs: Vec<(usize, usize)> = (0..g.n()).flat_map(|u| (u + 1..g.n()).map(move |v| (u, v))).filter(|&(u, v)| !g.has_edge(u, v)).collect();
    let length = |&(u, v): &(usize, usize)| team_model::graph::distance(inst.positions[u], inst.positions[v]);
    let mut best: Option<f64> = None;
    let mut chosen = Vec::new();
    type Edges = [(usize, usize)];
    fn visit(pairs: &Edges, from: usize, left: usize, chosen: &mut Vec<(usize, usize)>, each: &mut dyn FnMut(&Edges)) {
        each(chosen);
        if left == 0 {
            return;
        }
        for k in from..pairs.len() {
            chosen.push(pairs[k]);
            visit(pairs, k + 1, left - 1, chosen, each);
            chosen.pop();
        }
    }
    visit(&pairs, 0, budget, &mut chosen, &mut |edges| {
        // Only the endpoints change: a set leaving another robot not OHO is infeasible.
        if base_values.iter().enumerate().any(|(i, x)| x.is_infinite() && !edges.iter().any(|&(u, v)| u == i || v == i)) {
            return;
        }
        if let Some(j) = j_with(model, gamma, g, &base_values, edges) {
            let j = j + weight * edges.iter().map(length).sum::<f64>();
            best = Some(best.map_or(j, |b: f64| b.min(j)));
        }
    });
    best
}

#[test]
fn misdp_with_up_to_three_new_edges_matches_the_enumeration_of_every_edge_set() {
    // Generated teams of 9 to 16: every set of ≤ 3 of their non-edges, with and without a
    // distance weight, for the budgets whose children the search screens and prunes by the
    // best single further edge (one and two edges left).
    for (robots, losing, seed) in [(9, 2, 1), (9, 2, 2), (12, 2, 1), (12, 1, 2), (16, 1, 1), (16, 2, 3)] {
        let inst = generated_instance(robots, losing, seed).expect("instance");
        for weight in [0.0, 0.05] {
            let want = best_edge_set(&inst, 3, weight).expect("three edges restore OHO");
            let req = PlanRequest { positions: Some(&inst.positions), distance_weight: weight, ..PlanRequest::new(&inst.model, &inst.resources, &inst.graph) };
            let got = plan(&req, &Policy::Misdp { budget: 3 }).expect("valid request");
            assert!(got.proved_optimal, "N {robots} seed {seed} λ {weight}");
            assert!(got.added.len() <= 3 && got.removed.is_empty(), "N {robots} seed {seed} λ {weight}");
            let length: f64 = got.added.iter().map(|&(u, v)| team_model::graph::distance(inst.positions[u], inst.positions[v])).sum();
            let j = got.objective.expect("feasible") + weight * length;
            assert!(close(j, want), "N {robots} seed {seed} λ {weight}: J' {j} vs enumeration {want}");
        }
        if losing == 1 {
            let misdp = solve_misdp(&inst.model, &inst.resources, &inst.graph, 3);
            assert!(misdp.proved_optimal && close(misdp.objective.expect("feasible"), best_edge_set(&inst, 3, 0.0).expect("feasible")), "N {robots} seed {seed}: solve_misdp");
        }
    }
}

/// The least J over every choice of one new edge at each robot without OHO (to any robot it is
/// not joined to; two of them may pick the same partner), by enumeration.
fn best_one_edge_each(inst: &planner::instances::Instance) -> Option<f64> {
    let (model, gamma, g) = (&inst.model, &inst.resources[..], &inst.graph);
    let base_values = values(model, gamma, g);
    let choices: Vec<Vec<(usize, usize)>> = inst.losing_oho.iter().map(|&i| non_edges_at(g, i)).collect();
    let mut best: Option<f64> = None;
    let mut pick = vec![0usize; choices.len()];
    loop {
        let mut edges: Vec<(usize, usize)> = pick.iter().zip(&choices).map(|(&k, c)| c[k]).collect();
        edges.sort_unstable();
        edges.dedup();
        if let Some(j) = j_with(model, gamma, g, &base_values, &edges) {
            best = Some(best.map_or(j, |b: f64| b.min(j)));
        }
        let mut k = 0;
        loop {
            if k == pick.len() {
                return best;
            }
            pick[k] += 1;
            if pick[k] < choices[k].len() {
                break;
            }
            pick[k] = 0;
            k += 1;
        }
    }
}

#[test]
fn robots_without_oho_sharing_a_partner_match_the_enumeration_of_one_edge_each() {
    // Teams where one failure takes OHO from 3–4 robots and the best graph gives two or more of
    // them the same new partner, whose joint gain differs from the sum of its single gains. In
    // the two teams of 20 the cover of those robots by partners applies (the others of them
    // cannot make one OHO together), and the search does not reach the optimum within its first
    // nodes, so the cover decides; in the other two the search alone decides.
    for (robots, losing, seed, cover) in [(16, 4, 1, false), (20, 4, 4, true), (20, 4, 5, true), (24, 3, 5, false)] {
        let inst = generated_instance(robots, losing, seed).expect("instance");
        let want = best_one_edge_each(&inst).expect("one edge each restores OHO");
        let got = plan(&PlanRequest::new(&inst.model, &inst.resources, &inst.graph), &Policy::Exact).expect("valid request");
        assert!(got.proved_optimal, "N {robots} seed {seed}");
        assert_eq!(got.added.len(), losing, "N {robots} seed {seed}: the fewest changes");
        let j = got.objective.expect("feasible");
        assert!(close(j, want), "N {robots} seed {seed}: J {j} vs enumeration {want}");
        // A budget of exactly one edge each and a node limit of 1: the search stops before any
        // graph is feasible, and only the cover can answer (and prove) it.
        let req = PlanRequest { node_limit: Some(1), ..PlanRequest::new(&inst.model, &inst.resources, &inst.graph) };
        let got = plan(&req, &Policy::Misdp { budget: losing }).expect("valid request");
        assert_eq!(got.proved_optimal, cover, "N {robots} seed {seed}: misdp after {} node", got.nodes);
        if cover {
            assert!(close(got.objective.expect("feasible"), want), "N {robots} seed {seed}: misdp with the cover alone");
        }
    }
}

fn ring_instance(n: usize, blind: usize) -> serde_json::Value {
    let sensors_of = |i: usize| {
        let d = (i + n - blind) % n;
        let d = d.min(n - d);
        match d {
            0 | 1 => [1, 0],
            2 => [0, 1],
            _ if i % 2 == 0 => [1, 0],
            _ => [0, 1],
        }
    };
    let adjacency: Vec<Vec<u8>> = (0..n).map(|i| (0..n).map(|j| ((i + 1) % n == j || (j + 1) % n == i) as u8).collect()).collect();
    json!({
        "a": [[0.0, 0.0], [0.0, 0.0]],
        "sensors": [[[1.0, 0.0]], [[0.0, 1.0]]],
        "horizon": 1.0,
        "resources": (0..n).map(|i| sensors_of(i).to_vec()).collect::<Vec<_>>(),
        "adjacency": adjacency,
    })
}

#[test]
fn a_thousand_robot_json_instance_is_planned() {
    let n = 1000;
    let inst = Instance::from_json_str(&ring_instance(n, 500).to_string()).expect("a 1000-robot instance parses");
    assert_eq!(inst.adjacency.n(), n);
    assert_eq!(inst.adjacency.edge_count(), n);
    let out = plan(&inst.request(), &Policy::Exact).expect("plan");
    assert_eq!(out.lost_oho, vec![500]);
    assert_eq!(out.status, PlanStatus::Reconfigured);
    assert!(out.proved_optimal);
    assert_eq!(out.added.len(), 1);
    assert!(out.added[0].0 == 500 || out.added[0].1 == 500, "the new edge is at the blind robot: {:?}", out.added);
    assert!(out.oho.iter().all(|&o| o));
}

#[test]
fn oversized_or_inconsistent_instances_are_refused_with_the_field() {
    // More robots than the planner takes: refused by the size of `resources`, before the
    // adjacency matrix is read.
    let mut too_many = ring_instance(4, 1);
    too_many["resources"] = json!(vec![[1, 0]; MAX_PLANNER_ROBOTS + 1]);
    let err = Instance::from_json_str(&too_many.to_string()).expect_err("too many robots").to_string();
    assert!(err.contains("`resources`") && err.contains(&format!("at most {MAX_PLANNER_ROBOTS} robots")), "{err}");
    // A dead robot beyond the team.
    let mut bad_dead = ring_instance(200, 8);
    bad_dead["dead_robots"] = json!([201]);
    let err = Instance::from_json_str(&bad_dead.to_string()).expect_err("bad dead robot").to_string();
    assert!(err.contains("`dead_robots[1]`") && err.contains("1..=200"), "{err}");
    // An adjacency matrix one row short.
    let mut short = ring_instance(300, 8);
    short["adjacency"].as_array_mut().expect("rows").pop();
    let err = Instance::from_json_str(&short.to_string()).expect_err("short adjacency").to_string();
    assert!(err.contains("`adjacency`") && err.contains("expected 300"), "{err}");
}

#[test]
fn dead_robots_beyond_128_are_node_loss() {
    let mut v = ring_instance(300, 8);
    // Robot 250 (1-based) dies: the ring opens into a path, still connected, and its
    // neighbours stay OHO; the blind robot still needs a partner.
    v["dead_robots"] = json!([250]);
    let inst = Instance::from_json_str(&v.to_string()).expect("valid");
    let out = plan(&inst.request(), &Policy::Exact).expect("plan");
    assert_eq!(out.removed, vec![(248, 249), (249, 250)]);
    assert!(!out.oho[249], "the dead robot is not OHO");
    assert!(out.proved_optimal);
    assert!(out.added.iter().all(|&(u, v)| u != 249 && v != 249), "no edge at the dead robot: {:?}", out.added);
    assert!(planner::is_healthy(&inst.model, &out.graph, &inst.resources, inst.request().alive.expect("a dead robot")));
}
