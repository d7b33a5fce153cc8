//! The greedy and random baselines, node loss, and request validation.

use planner::{plan, BaselineTrigger, PlanError, PlanRequest, PlanStatus, Policy};
use team_model::graph::bits;
use team_model::{Graph, Scenario};

fn paper() -> Scenario {
    team_model::embedded::paper()
}

#[test]
fn greedy_connects_the_faulty_robot_to_the_largest_one_hop_trace() {
    let s = paper();
    for (k, trigger) in [1, 3, 5].into_iter().flat_map(|k| BaselineTrigger::ALL.map(|t| (k, t))) {
        let mut graph = s.initial_graph.clone();
        for j in 1..k {
            let gamma = s.resources_after_failures(j);
            graph = plan(&PlanRequest::new(&s.team, &gamma, &graph), &Policy::Exact).unwrap().graph;
        }
        let gamma = s.resources_after_failures(k);
        let faulty = s.failures()[k - 1].1;
        let mut req = PlanRequest::new(&s.team, &gamma, &graph);
        req.faulty_robot = Some(faulty);
        let o = plan(&req, &Policy::Greedy { trigger }).unwrap();
        assert_eq!(o.status, PlanStatus::Reconfigured);
        assert_eq!(o.added.len(), 1, "failure {k}");
        assert!(o.removed.is_empty());
        let (u, v) = o.added[0];
        assert!(u == faulty || v == faulty, "failure {k}: the faulty robot gets the edge");
        let partner = if u == faulty { v } else { u };
        // Independent choice: maximal trace(O_j) among non-neighbours of the faulty robot.
        let best = (0..9).filter(|&j| j != faulty && !graph.has_edge(faulty, j)).map(|j| s.team.one_hop_gramian(&graph, &gamma, j).trace()).fold(f64::MIN, f64::max);
        assert_eq!(s.team.one_hop_gramian(&graph, &gamma, partner).trace(), best);
    }
}

/// Benign failure 2 keeps team OHO: the paper's baselines still act upon it ("upon occurrence of
/// a fault"), the `oho-lost` rule keeps the graph. Without a named fault, both keep it.
#[test]
fn every_fault_triggers_the_baselines_and_oho_lost_only_a_fault_that_breaks_oho() {
    let s = paper();
    let gamma = s.resources_after_failures(2);
    let g1 = plan(&PlanRequest::new(&s.team, &s.resources_after_failures(1), &s.initial_graph), &Policy::Exact).unwrap().graph;
    let faulty = s.failures()[1].1;
    let mut req = PlanRequest::new(&s.team, &gamma, &g1);
    assert!(s.team.team_oho(&g1, &gamma), "failure 2 is benign");
    req.faulty_robot = Some(faulty);
    for policy in [Policy::Greedy { trigger: BaselineTrigger::EveryFault }, Policy::Random { seed: 4, trigger: BaselineTrigger::EveryFault }] {
        let o = plan(&req, &policy).unwrap();
        assert_eq!((o.status, o.added.len()), (PlanStatus::Reconfigured, 1), "{policy}");
        if matches!(policy, Policy::Greedy { .. }) {
            assert!(o.added[0].0 == faulty || o.added[0].1 == faulty, "greedy connects the faulty robot");
        }
    }
    for policy in [Policy::Greedy { trigger: BaselineTrigger::OhoLost }, Policy::Random { seed: 4, trigger: BaselineTrigger::OhoLost }] {
        assert_eq!(plan(&req, &policy).unwrap().status, PlanStatus::Unchanged, "{policy}");
    }
    req.faulty_robot = None;
    for policy in [Policy::Greedy { trigger: BaselineTrigger::EveryFault }, Policy::Random { seed: 4, trigger: BaselineTrigger::EveryFault }] {
        assert_eq!(plan(&req, &policy).unwrap().status, PlanStatus::Unchanged, "{policy} without a fault");
    }
}

#[test]
fn random_adds_one_non_edge_reproducibly() {
    let s = paper();
    let gamma = s.resources_after_failures(3);
    let req = PlanRequest::new(&s.team, &gamma, &s.initial_graph);
    let mut seen = std::collections::BTreeSet::new();
    for seed in 0..20 {
        let policy = Policy::Random { seed, trigger: BaselineTrigger::EveryFault };
        let a = plan(&req, &policy).unwrap();
        let b = plan(&req, &policy).unwrap();
        assert_eq!(a.graph, b.graph, "seed {seed} must be reproducible");
        assert_eq!(a.added.len(), 1);
        assert!(!s.initial_graph.has_edge(a.added[0].0, a.added[0].1));
        seen.insert(a.added[0]);
    }
    assert!(seen.len() > 3, "different seeds pick different edges: {seen:?}");
}

#[test]
fn node_loss_removes_the_dead_robots_edges_and_restores_the_others() {
    let s = paper();
    let gamma = s.resources_after_failures(0);
    for dead in 0..9 {
        let alive = ((1u128 << 9) - 1) & !(1u128 << dead);
        let mut req = PlanRequest::new(&s.team, &gamma, &s.initial_graph);
        req.alive = Some(alive.into());
        for policy in [Policy::Exact, Policy::Paper { epsilon: None }, Policy::Misdp { budget: 3 }] {
            let o = plan(&req, &policy).unwrap();
            assert_eq!(o.graph.degree(dead), 0, "robot {dead} {policy}");
            let dead_edges: Vec<_> = s.initial_graph.edges().into_iter().filter(|&(i, j)| i == dead || j == dead).collect();
            assert_eq!(o.removed, dead_edges);
            if o.status == PlanStatus::Infeasible {
                assert!(matches!(policy, Policy::Misdp { .. }));
                continue;
            }
            assert!(bits(alive).all(|i| o.oho[i]), "robot {dead} {policy}: {:?}", o.oho);
            let mut induced = Graph::empty(8).unwrap();
            let ids: Vec<usize> = bits(alive).collect();
            for (a, &i) in ids.iter().enumerate() {
                for (b, &j) in ids.iter().enumerate() {
                    if o.graph.has_edge(i, j) {
                        induced.add_edge(a, b);
                    }
                }
            }
            assert!(induced.is_connected());
        }
    }
}

#[test]
fn bad_requests_are_errors() {
    let s = paper();
    let gamma = s.resources_after_failures(1);
    let short = &gamma[..5];
    assert_eq!(plan(&PlanRequest::new(&s.team, short, &s.initial_graph), &Policy::Exact).unwrap_err(), PlanError::ResourceCount { expected: 9, got: 5 });
    let mut req = PlanRequest::new(&s.team, &gamma, &s.initial_graph);
    req.distance_weight = 1.0;
    assert_eq!(plan(&req, &Policy::Exact).unwrap_err(), PlanError::MissingPositions);
    req.distance_weight = 0.0;
    req.faulty_robot = Some(9);
    assert_eq!(plan(&req, &Policy::Greedy { trigger: BaselineTrigger::EveryFault }).unwrap_err(), PlanError::FaultyRobot(10, 9));
    req.faulty_robot = None;
    assert_eq!(plan(&req, &Policy::Paper { epsilon: Some(-1.0) }).unwrap_err(), PlanError::BadEpsilon(-1.0));
    assert!("misdp:x".parse::<Policy>().is_err());
    assert_eq!("misdp:3".parse::<Policy>(), Ok(Policy::Misdp { budget: 3 }));
    let every = BaselineTrigger::EveryFault;
    let oho_lost = BaselineTrigger::OhoLost;
    for (text, policy) in [
        ("random:5", Policy::Random { seed: 5, trigger: every }),
        ("random", Policy::Random { seed: 0, trigger: every }),
        ("random:oho-lost", Policy::Random { seed: 0, trigger: oho_lost }),
        ("random:5:oho-lost", Policy::Random { seed: 5, trigger: oho_lost }),
        ("greedy", Policy::Greedy { trigger: every }),
        ("greedy:oho-lost", Policy::Greedy { trigger: oho_lost }),
    ] {
        assert_eq!(text.parse::<Policy>(), Ok(policy), "{text}");
        assert_eq!(policy.to_string().parse::<Policy>(), Ok(policy), "{policy} round-trips");
    }
    for bad in ["greedy:5", "random:5:often", "random:x", "greedy:oho-lost:1"] {
        assert!(bad.parse::<Policy>().is_err(), "{bad}");
    }
}

#[test]
fn distance_weight_prefers_short_edges_among_near_ties() {
    let s = paper();
    let gamma = s.resources_after_failures(1);
    let positions: Vec<[f64; 2]> = s.initial_poses().iter().map(|p| [p[0], p[1]]).collect();
    let mut req = PlanRequest::new(&s.team, &gamma, &s.initial_graph);
    req.positions = Some(&positions);
    let plain = plan(&req, &Policy::Exact).unwrap();
    req.distance_weight = 1e6;
    let weighted = plan(&req, &Policy::Exact).unwrap();
    // With a huge weight, the chosen single edge is the shortest one that restores OHO.
    let lost = plain.lost_oho[0];
    let length = |(i, j): (usize, usize)| team_model::graph::distance(positions[i], positions[j]);
    let shortest = (0..9)
        .filter(|&j| j != lost && !s.initial_graph.has_edge(lost, j))
        .filter(|&j| {
            let mut g = s.initial_graph.clone();
            g.add_edge(lost, j);
            s.team.team_oho(&g, &gamma)
        })
        .map(|j| length((lost.min(j), lost.max(j))))
        .fold(f64::INFINITY, f64::min);
    assert_eq!(weighted.added.len(), 1);
    assert_eq!(length(weighted.added[0]), shortest);
    assert!(weighted.objective.unwrap() >= plain.objective.unwrap() - 1e-12);
}
