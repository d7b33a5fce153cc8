//! The planners against an independent exhaustive enumeration of edge sets on small random
//! instances (N ≤ 7): random block-structured A_e with n = 4–6 and random sensors, and the
//! paper's process with random Γ. Tolerance: objectives equal to 1e-9 relative.

use planner::{plan, solve_misdp, BaselineTrigger, PlanRequest, PlanStatus, Policy};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use team_model::sensors::{per_drone_sensor, PAPER_REDUCED_ROWS};
use team_model::{Graph, ExogenousModel, SensorSet, TeamModel};

const REL_TOL: f64 = 1e-9;

struct Instance {
    model: TeamModel,
    gamma: Vec<SensorSet>,
    graph: Graph,
    alive: u128,
}

/// A_e block diagonal with 2×2 random blocks (plus a 1×1 block for odd n); each sensor is one
/// row that sees a random non-empty subset of the blocks, so observability is a covering
/// condition and single robots are often blind.
fn random_model(rng: &mut ChaCha8Rng) -> TeamModel {
    let n = rng.gen_range(4..=6);
    let mut a = DMatrix::zeros(n, n);
    let blocks: Vec<(usize, usize)> = (0..n).step_by(2).map(|s| (s, (n - s).min(2))).collect();
    for &(s, len) in &blocks {
        for i in 0..len {
            for j in 0..len {
                a[(s + i, s + j)] = rng.gen_range(-1.0..1.0);
            }
        }
    }
    let r = rng.gen_range(3..=5);
    let sensors = (0..r)
        .map(|_| {
            let mut row = DMatrix::zeros(1, n);
            let mut seen = 0;
            while seen == 0 {
                seen = rng.gen_range(0..(1u32 << blocks.len()));
            }
            for (b, &(s, len)) in blocks.iter().enumerate() {
                if seen & (1 << b) != 0 {
                    for c in 0..len {
                        row[(0, s + c)] = rng.gen_range(0.2..1.0);
                    }
                }
            }
            row
        })
        .collect();
    TeamModel::new(a, sensors, 1.0).expect("valid random model")
}

fn paper_model() -> TeamModel {
    let p = ExogenousModel::cyclic_pursuit(5, std::f64::consts::PI / 5.0).expect("swarm");
    let sensors = PAPER_REDUCED_ROWS.iter().map(|h| per_drone_sensor(h, 5)).collect();
    TeamModel::new(p.a, sensors, 1.0).expect("paper model")
}

fn random_gamma(rng: &mut ChaCha8Rng, n: usize, r: usize) -> Vec<SensorSet> {
    (0..n)
        .map(|_| {
            let mut s = 0;
            for _ in 0..rng.gen_range(1..=2) {
                s |= 1 << rng.gen_range(0..r);
            }
            s
        })
        .collect()
}

/// A random spanning tree plus a few chords (connected), or occasionally two pieces.
fn random_graph(rng: &mut ChaCha8Rng, n: usize, connected: bool) -> Graph {
    let mut g = Graph::empty(n).expect("small graph");
    let cut = if connected { n } else { rng.gen_range(1..n) };
    for v in 1..n {
        let lo = if v < cut { 0 } else { cut };
        if v > lo {
            g.add_edge(v, rng.gen_range(lo..v));
        }
    }
    for _ in 0..rng.gen_range(0..=n / 2) {
        let (u, v) = (rng.gen_range(0..n), rng.gen_range(0..n));
        if connected || (u < cut) == (v < cut) {
            g.add_edge(u, v);
        }
    }
    g
}

fn random_instance(rng: &mut ChaCha8Rng, paper: &TeamModel) -> Instance {
    let model = if rng.gen_bool(0.35) { paper.clone() } else { random_model(rng) };
    let n = rng.gen_range(3..=7);
    let gamma = random_gamma(rng, n, model.sensor_count());
    let connected = rng.gen_bool(0.85);
    let graph = random_graph(rng, n, connected);
    Instance { model, gamma, graph, alive: (1u128 << n) - 1 }
}

fn alive_list(alive: u128, n: usize) -> Vec<usize> {
    (0..n).filter(|&i| alive & (1u128 << i) != 0).collect()
}

/// Independent feasibility and J: every alive robot OHO (team_model), the alive robots
/// connected (team_model's BFS on the induced subgraph), J = mean trace of inverse over alive.
fn evaluate(model: &TeamModel, gamma: &[SensorSet], g: &Graph, alive: u128) -> Option<f64> {
    let ids = alive_list(alive, g.n());
    let mut induced = Graph::empty(ids.len()).expect("small graph");
    for (a, &i) in ids.iter().enumerate() {
        for (b, &j) in ids.iter().enumerate() {
            if g.has_edge(i, j) {
                induced.add_edge(a, b);
            }
        }
    }
    if !induced.is_connected() {
        return None;
    }
    let mut sum = 0.0;
    for &i in &ids {
        sum += model.robot_trace_inverse(g, gamma, i)?;
    }
    Some(sum / ids.len() as f64)
}

/// Every graph on the alive robots at exactly `d` changes (adds or removes) from `base`.
fn graphs_at_distance(base: &Graph, alive: u128, d: usize, mut visit: impl FnMut(&Graph)) {
    let ids = alive_list(alive, base.n());
    let pairs: Vec<(usize, usize)> = ids.iter().enumerate().flat_map(|(a, &i)| ids[a + 1..].iter().map(move |&j| (i, j))).collect();
    fn rec(pairs: &[(usize, usize)], start: usize, left: usize, g: &mut Graph, visit: &mut dyn FnMut(&Graph)) {
        if left == 0 {
            visit(g);
            return;
        }
        for k in start..pairs.len() {
            let (i, j) = pairs[k];
            let had = g.has_edge(i, j);
            if had { g.remove_edge(i, j) } else { g.add_edge(i, j) }
            rec(pairs, k + 1, left - 1, g, visit);
            if had { g.add_edge(i, j) } else { g.remove_edge(i, j) }
        }
    }
    let mut g = base.clone();
    rec(&pairs, 0, d, &mut g, &mut visit);
}

/// The best graphs among those at distance ≤ `max_d` (`first_feasible_only`: stop at the first
/// distance with a feasible graph). Returns (J*, graphs within tolerance of J*).
fn brute_force(inst: &Instance, base: &Graph, max_d: usize, first_feasible_only: bool) -> Option<(f64, Vec<Graph>)> {
    let mut all: Vec<(f64, Graph)> = Vec::new();
    for d in 0..=max_d {
        graphs_at_distance(base, inst.alive, d, |g| {
            if let Some(j) = evaluate(&inst.model, &inst.gamma, g, inst.alive) {
                all.push((j, g.clone()));
            }
        });
        if first_feasible_only && !all.is_empty() {
            break;
        }
    }
    let best = all.iter().map(|x| x.0).fold(f64::INFINITY, f64::min);
    if !best.is_finite() {
        return None;
    }
    let ties = all.into_iter().filter(|(j, _)| (j - best).abs() <= REL_TOL * best.abs()).map(|(_, g)| g).collect();
    Some((best, ties))
}

fn without_dead_edges(g: &Graph, alive: u128) -> Graph {
    let mut b = g.clone();
    for (u, v) in g.edges() {
        if alive & (1u128 << u) == 0 || alive & (1u128 << v) == 0 {
            b.remove_edge(u, v);
        }
    }
    b
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= REL_TOL * b.abs().max(1e-300)
}

#[test]
fn misdp_matches_exhaustive_enumeration() {
    let paper = paper_model();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut feasible, mut infeasible, mut unique) = (0, 0, 0);
    for case in 0..160 {
        let inst = random_instance(&mut rng, &paper);
        let budget = rng.gen_range(0..=3);
        let got = solve_misdp(&inst.model, &inst.gamma, &inst.graph, budget);
        assert!(got.proved_optimal, "case {case}");
        let want = brute_force(&inst, &inst.graph, budget, false);
        match (&got.graph, want) {
            (None, None) => infeasible += 1,
            (Some(g), Some((best, ties))) => {
                feasible += 1;
                let j = got.objective.expect("objective of a feasible graph");
                assert!(close(j, best), "case {case}: J {j} vs brute force {best}");
                assert_eq!(evaluate(&inst.model, &inst.gamma, g, inst.alive).map(|x| close(x, j)), Some(true), "case {case}");
                assert!(inst.graph.difference(g).1.is_empty(), "case {case}: the optimum only adds");
                assert!(inst.graph.difference(g).0.len() <= budget);
                if ties.len() == 1 {
                    unique += 1;
                    assert_eq!(g, &ties[0], "case {case}: unique optimum");
                }
            }
            (g, w) => panic!("case {case}: planner {:?} vs brute force {:?}", g.as_ref().map(|g| g.edges()), w.map(|w| w.0)),
        }
    }
    eprintln!("misdp: {feasible} feasible ({unique} with a unique optimum), {infeasible} infeasible");
    assert!(feasible > 40 && infeasible > 10 && unique > 20, "the random instances must exercise both outcomes");
}

fn check_exact(inst: &Instance, case: usize) -> bool {
    let mut req = PlanRequest::new(&inst.model, &inst.gamma, &inst.graph);
    if inst.alive != (1u128 << inst.graph.n()) - 1 {
        req.alive = Some(inst.alive.into());
    }
    let got = plan(&req, &Policy::Exact).expect("valid request");
    let base = without_dead_edges(&inst.graph, inst.alive);
    let ids = alive_list(inst.alive, inst.graph.n());
    let collectively = inst.model.is_set_observable(ids.iter().fold(0, |s, &i| s | inst.gamma[i]));
    if !collectively {
        assert_eq!(got.status, PlanStatus::Infeasible, "case {case}");
        return false;
    }
    let want = brute_force(inst, &base, 5, true);
    let Some((best, ties)) = want else {
        return false; // needs more than 5 changes: beyond the enumeration
    };
    assert!(got.proved_optimal, "case {case}");
    let changes = base.difference(&got.graph);
    let want_changes = base.difference(&ties[0]);
    assert_eq!(changes.0.len() + changes.1.len(), want_changes.0.len() + want_changes.1.len(), "case {case}: number of changes");
    let j = got.objective.expect("feasible");
    assert!(close(j, best), "case {case}: J {j} vs {best}");
    if ties.len() == 1 {
        assert_eq!(got.graph, ties[0], "case {case}");
    }
    let expected_status = if got.graph == inst.graph { PlanStatus::Unchanged } else { PlanStatus::Reconfigured };
    assert_eq!(got.status, expected_status, "case {case}");
    for i in 0..inst.graph.n() {
        if inst.alive & (1u128 << i) == 0 {
            assert_eq!(got.graph.degree(i), 0, "case {case}: dead robot {i} keeps an edge");
        }
    }
    true
}

#[test]
fn exact_matches_exhaustive_enumeration_by_increasing_changes() {
    let paper = paper_model();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut checked = 0;
    for case in 0..160 {
        let inst = random_instance(&mut rng, &paper);
        checked += check_exact(&inst, case) as usize;
    }
    eprintln!("exact: {checked} instances compared with the enumeration");
    assert!(checked > 80);
}

#[test]
fn node_loss_matches_exhaustive_enumeration_over_the_alive_robots() {
    let paper = paper_model();
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut checked = 0;
    for case in 0..120 {
        let mut inst = random_instance(&mut rng, &paper);
        let n = inst.graph.n();
        let dead = rng.gen_range(0..n);
        inst.alive &= !(1u128 << dead);
        checked += check_exact(&inst, case) as usize;
    }
    assert!(checked > 50);
}

#[test]
fn paper_and_exact_are_complete_and_agree_with_the_single_edge_misdp() {
    let paper = paper_model();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (mut regularised, mut infeasible) = (0, 0);
    for case in 0..160 {
        let inst = random_instance(&mut rng, &paper);
        let collectively = inst.model.collectively_observable(&inst.gamma);
        let req = PlanRequest::new(&inst.model, &inst.gamma, &inst.graph);
        let before_ok = evaluate(&inst.model, &inst.gamma, &inst.graph, inst.alive).is_some();
        for policy in [Policy::Paper { epsilon: None }, Policy::Exact, Policy::Misdp { budget: 2 }, Policy::Greedy { trigger: BaselineTrigger::EveryFault }, Policy::Random { seed: 3, trigger: BaselineTrigger::OhoLost }] {
            let o = plan(&req, &policy).expect("valid request");
            if !collectively {
                assert_eq!(o.status, PlanStatus::Infeasible, "case {case} {policy}");
                continue;
            }
            if before_ok {
                assert_eq!(o.status, PlanStatus::Unchanged, "case {case} {policy}");
                assert_eq!(o.graph, inst.graph);
            }
            if matches!(policy, Policy::Paper { .. } | Policy::Exact) {
                assert!(o.oho.iter().all(|&x| x), "case {case} {policy}: not team-OHO");
                assert!(o.graph.is_connected(), "case {case} {policy}");
                assert!(o.removed.is_empty());
            }
            if let Policy::Paper { .. } = policy {
                regularised += o.regularised as usize;
                // When the e = 1 MISDP is feasible, Algorithm 1 returns its optimum at once.
                if !before_ok {
                    if let Some((best, ties)) = brute_force(&inst, &inst.graph, 1, false) {
                        assert!(!o.regularised);
                        assert!(close(o.objective.expect("feasible"), best), "case {case}");
                        if ties.len() == 1 {
                            assert_eq!(o.graph, ties[0]);
                        }
                    } else {
                        assert!(o.regularised, "case {case}: e = 1 infeasible needs the regularised step");
                        assert!(o.added.len() >= 2);
                    }
                }
            }
        }
        infeasible += !collectively as usize;
    }
    eprintln!("paper: {regularised} decisions used the regularised step; {infeasible} instances not collectively observable");
    assert!(regularised > 5 && infeasible > 3);
}
