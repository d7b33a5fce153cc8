//! The SDP-relaxation branch and bound (the authors' generic method) against independent exact
//! computations: J by Cholesky (`TeamModel::objective`) and brute-force enumeration.
//!
//! Tolerances: Clarabel's default gap/feasibility tolerances are 1e-8, so relaxation values are
//! compared to exact J at 1e-6 relative; B&B optima use rel_gap 1e-7 and are compared at 1e-6.

use planner::{plan, solve_misdp, PlanRequest, PlanStatus, Policy};
use planner::sdp_relaxation::{
    enumerate_misdp, plan_by_sdp_branch_and_bound, robot_pairs, solve_misdp_by_sdp_branch_and_bound, solve_relaxation, RelaxationOutcome, SdpBnbError,
    SdpBnbOptions,
};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use team_model::sensors::{per_drone_sensor, PAPER_REDUCED_ROWS};
use team_model::{Graph, ExogenousModel, Scenario, SensorSet, TeamModel};

const PAPER: &str = team_model::embedded::PAPER.toml;
const RELATIVE: f64 = 1e-6;

fn rel_diff(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-12)
}

/// The paper's process reduced to 2 drones (n = 6) with the paper's five sensors.
fn two_drone_model() -> TeamModel {
    let p = ExogenousModel::cyclic_pursuit(2, std::f64::consts::FRAC_PI_2).unwrap();
    let sensors = PAPER_REDUCED_ROWS.iter().map(|h| per_drone_sensor(h, 2)).collect();
    TeamModel::new(p.a, sensors, 1.0).unwrap()
}

/// A random block-diagonal process (n = 2·blocks) whose four sensors each see one or two blocks
/// through random rows, so observability needs sensors that cover every block.
fn random_block_model(rng: &mut ChaCha8Rng, blocks: usize) -> TeamModel {
    let n = 2 * blocks;
    let mut a = DMatrix::zeros(n, n);
    for b in 0..blocks {
        for r in 0..2 {
            for c in 0..2 {
                a[(2 * b + r, 2 * b + c)] = rng.gen_range(-1.0..1.0);
            }
        }
    }
    let sensors = (0..4)
        .map(|k| {
            let seen = [k % blocks, (k + 1 + rng.gen_range(0..blocks)) % blocks];
            DMatrix::from_fn(1, n, |_, c| if seen.contains(&(c / 2)) { rng.gen_range(0.2..1.0) } else { 0.0 })
        })
        .collect();
    TeamModel::new(a, sensors, 1.0).unwrap()
}

/// A random connected graph: a random spanning tree plus `extra` random edges.
fn random_connected_graph(rng: &mut ChaCha8Rng, robots: usize, extra: usize) -> Graph {
    let mut g = Graph::empty(robots).unwrap();
    for i in 1..robots {
        g.add_edge(i, rng.gen_range(0..i));
    }
    for _ in 0..extra {
        let (i, j) = (rng.gen_range(0..robots), rng.gen_range(0..robots));
        g.add_edge(i, j);
    }
    g
}

/// Random one- or two-sensor robots, redrawn until the team is collectively observable.
fn random_resources(rng: &mut ChaCha8Rng, model: &TeamModel, robots: usize) -> Vec<SensorSet> {
    loop {
        let gamma: Vec<SensorSet> = (0..robots)
            .map(|_| {
                let s = 1 << rng.gen_range(0..model.sensor_count());
                if rng.gen_bool(0.3) { s | 1 << rng.gen_range(0..model.sensor_count()) } else { s }
            })
            .collect();
        if model.collectively_observable(&gamma) {
            return gamma;
        }
    }
}

fn paper() -> Scenario {
    Scenario::from_toml_str(PAPER, "paper.toml").unwrap()
}

fn fix_to(graph: &Graph) -> Vec<Option<bool>> {
    robot_pairs(graph.n()).iter().map(|&(i, j)| Some(graph.has_edge(i, j))).collect()
}

#[test]
fn relaxation_fixed_to_a_binary_graph_reproduces_its_objective() {
    let s = paper();
    let exact = s.team.objective(&s.initial_graph, &s.initial_resources).unwrap();
    let out = solve_relaxation(&s.team, &s.initial_resources, &s.initial_graph, 0, &fix_to(&s.initial_graph)).unwrap();
    let RelaxationOutcome::Solved { bound, .. } = out else { panic!("relaxation not solved: {out:?}") };
    assert!(rel_diff(bound, exact) < RELATIVE, "SDP {bound} vs exact J {exact}");

    // A different graph of the 2-drone process (one extra edge; still within a budget of 1).
    let model = two_drone_model();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let gamma = random_resources(&mut rng, &model, 4);
    let previous = Graph::complete(4).unwrap();
    let mut g = previous.clone();
    g.remove_edge(0, 1);
    let exact = model.objective(&g, &gamma).unwrap();
    let RelaxationOutcome::Solved { bound, .. } = solve_relaxation(&model, &gamma, &previous, 1, &fix_to(&g)).unwrap() else {
        panic!("not solved")
    };
    assert!(rel_diff(bound, exact) < RELATIVE, "SDP {bound} vs exact J {exact}");
}

#[test]
fn relaxation_of_an_infeasible_fixing_is_infeasible() {
    let s = paper();
    // The complete graph is 17 changes from the initial graph: over a budget of 1.
    let complete = Graph::complete(9).unwrap();
    let out = solve_relaxation(&s.team, &s.initial_resources, &s.initial_graph, 1, &fix_to(&complete)).unwrap();
    assert_eq!(out, RelaxationOutcome::Infeasible);
    // A disconnected graph within budget.
    let mut cut = s.initial_graph.clone();
    for j in 0..9 {
        cut.remove_edge(4, j);
    }
    let budget = s.initial_graph.degree(4);
    let out = solve_relaxation(&s.team, &s.initial_resources, &s.initial_graph, budget, &fix_to(&cut)).unwrap();
    assert_eq!(out, RelaxationOutcome::Infeasible);
}

#[test]
fn root_relaxation_bounds_the_enumerated_optimum_and_respects_the_budget() {
    let model = two_drone_model();
    for seed in 0..3 {
        let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
        let gamma = random_resources(&mut rng, &model, 5);
        let previous = random_connected_graph(&mut rng, 5, 1);
        let budget = 2;
        let exact = enumerate_misdp(&model, &gamma, &previous, budget).unwrap();
        let pairs = robot_pairs(5);
        match solve_relaxation(&model, &gamma, &previous, budget, &vec![None; pairs.len()]).unwrap() {
            RelaxationOutcome::Solved { bound, p, .. } => {
                if let Some(opt) = exact.objective {
                    assert!(bound <= opt * (1.0 + RELATIVE), "seed {seed}: bound {bound} > optimum {opt}");
                }
                let spent: f64 = pairs.iter().zip(&p).map(|(&(i, j), &pe)| if previous.has_edge(i, j) { 1.0 - pe } else { pe }).sum();
                assert!(spent <= budget as f64 + 1e-6, "seed {seed}: relaxed changes {spent}");
                assert!(p.iter().all(|v| (0.0..=1.0).contains(v)));
            }
            other => assert!(exact.objective.is_none(), "seed {seed}: {other:?} but the optimum is {:?}", exact.objective),
        }
    }
}

/// Small instances: (model, Γ, previous graph) — random block processes (n = 6) and the paper's
/// process reduced to 2 drones (n = 6), with N = 4 or 5 robots.
fn small_instances() -> Vec<(String, TeamModel, Vec<SensorSet>, Graph)> {
    let mut out = Vec::new();
    for seed in 0..6u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let model = if seed % 2 == 0 { random_block_model(&mut rng, 3) } else { two_drone_model() };
        let robots = 4 + (seed as usize % 2);
        let gamma = random_resources(&mut rng, &model, robots);
        let previous = random_connected_graph(&mut rng, robots, 1);
        out.push((format!("seed {seed} N={robots}"), model, gamma, previous));
    }
    out
}

#[test]
fn branch_and_bound_matches_enumeration_on_small_instances() {
    let opts = SdpBnbOptions::default();
    let mut feasible = 0;
    for (name, model, gamma, previous) in small_instances() {
        for budget in 1..=2 {
            let exact = enumerate_misdp(&model, &gamma, &previous, budget).unwrap();
            let bnb = solve_misdp_by_sdp_branch_and_bound(&model, &gamma, &previous, budget, &opts).unwrap();
            let structured = solve_misdp(&model, &gamma, &previous, budget);
            assert!(structured.proved_optimal, "{name} e={budget}: structured search not proved");
            assert_eq!(bnb.objective.is_some(), structured.objective.is_some(), "{name} e={budget}: status differs from the planner");
            if let (Some(j), Some(s)) = (bnb.objective, structured.objective) {
                assert!(rel_diff(j, s) < RELATIVE, "{name} e={budget}: B&B {j} vs planner {s}");
            }
            assert!(bnb.proved_optimal, "{name} e={budget}: not proved ({bnb:?})");
            assert_eq!(bnb.objective.is_some(), exact.objective.is_some(), "{name} e={budget}: status differs");
            if let (Some(j), Some(opt)) = (bnb.objective, exact.objective) {
                feasible += 1;
                assert!(rel_diff(j, opt) < RELATIVE, "{name} e={budget}: B&B {j} vs enumeration {opt}");
                let g = bnb.graph.as_ref().unwrap();
                assert!(rel_diff(model.objective(g, &gamma).unwrap(), j) < 1e-12, "objective is the exact J of the graph");
                assert!(bnb.lower_bound <= j * (1.0 + RELATIVE));
                let unique = exact.runner_up.is_none_or(|r| rel_diff(r, opt) > RELATIVE);
                if unique {
                    assert_eq!(g.edges(), exact.graph.as_ref().unwrap().edges(), "{name} e={budget}");
                    assert_eq!(Some(g.edges()), structured.graph.as_ref().map(Graph::edges), "{name} e={budget}: planner's graph");
                }
            }
        }
    }
    assert!(feasible >= 6, "too few feasible cases ({feasible}) to mean anything");
}

#[test]
fn node_limit_ends_the_search_unproved_with_a_valid_bound() {
    let (_, model, gamma, previous) = small_instances().swap_remove(1);
    let opts = SdpBnbOptions { max_nodes: 1, ..SdpBnbOptions::default() };
    let out = solve_misdp_by_sdp_branch_and_bound(&model, &gamma, &previous, 2, &opts).unwrap();
    assert_eq!(out.nodes, 1);
    let exact = enumerate_misdp(&model, &gamma, &previous, 2).unwrap();
    if let Some(opt) = exact.objective {
        assert!(out.lower_bound <= opt * (1.0 + RELATIVE), "bound {} above optimum {opt}", out.lower_bound);
    }
    if !out.proved_optimal {
        assert!(out.lower_bound.is_finite());
    }
}

#[test]
fn bad_input_is_an_error() {
    let s = paper();
    let err = solve_misdp_by_sdp_branch_and_bound(&s.team, &s.initial_resources[..8], &s.initial_graph, 1, &SdpBnbOptions::default()).unwrap_err();
    assert_eq!(err, SdpBnbError::RobotCount { gamma: 8, graph: 9 });
    let err = solve_relaxation(&s.team, &s.initial_resources, &s.initial_graph, 1, &[None; 3]).unwrap_err();
    assert_eq!(err, SdpBnbError::FixingCount { expected: 36, got: 3 });
    let opts = SdpBnbOptions { rel_gap: f64::NAN, ..SdpBnbOptions::default() };
    assert!(solve_misdp_by_sdp_branch_and_bound(&s.team, &s.initial_resources, &s.initial_graph, 1, &opts).is_err());
}

#[test]
fn sdp_exact_policy_matches_the_planner_on_small_instances() {
    let mut reconfigured = 0;
    for (name, model, mut gamma, previous) in small_instances() {
        // Take sensors away until some robot lacks OHO (keeping the team collectively observable).
        for i in 0..gamma.len() {
            if !model.team_oho(&previous, &gamma) {
                break;
            }
            let reduced: Vec<SensorSet> = gamma.iter().enumerate().map(|(j, &s)| if j == i { s & (s - 1) } else { s }).collect();
            if model.collectively_observable(&reduced) {
                gamma = reduced;
            }
        }
        let planned = plan(&PlanRequest::new(&model, &gamma, &previous), &Policy::Exact).unwrap();
        let sdp = plan_by_sdp_branch_and_bound(&model, &gamma, &previous, 3, &SdpBnbOptions::default()).unwrap();
        assert!(sdp.proved_optimal, "{name}");
        match planned.status {
            PlanStatus::Unchanged => assert_eq!(sdp.changes, Some(0), "{name}"),
            PlanStatus::Reconfigured if planned.added.len() <= 3 => {
                reconfigured += 1;
                assert_eq!(sdp.changes, Some(planned.added.len()), "{name}: fewest changes");
                let j = sdp.last.as_ref().and_then(|o| o.objective).unwrap();
                assert!(rel_diff(j, planned.objective.unwrap()) < RELATIVE, "{name}: SDP {j} vs planner {:?}", planned.objective);
            }
            _ => assert_eq!(sdp.changes, None, "{name}: the planner found no graph within 3 changes"),
        }
    }
    assert!(reconfigured >= 2, "too few reconfigurations ({reconfigured}) to mean anything");
}
