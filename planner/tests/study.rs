//! The fault-tolerance studies (Figs. 8 and 9): generators, counting rules and the property the
//! paper reports (the OHO-based policies reach the collective-observability bound).

use planner::study::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Duration;
use team_model::{Graph, Scenario, SensorSet, TeamModel};

fn paper() -> Scenario {
    team_model::embedded::paper()
}

/// 1-based sensor ids as in the paper, to a 0-based mask.
fn set(sensors: &[usize]) -> SensorSet {
    sensors.iter().fold(0, |s, k| s | (1 << (k - 1)))
}

fn fault(robot: usize, sensor_id: usize) -> Fault {
    Fault { robot, sensor: sensor_id - 1 }
}

/// Collective observability by the rank test, independent of the tabulated look-up.
fn collectively_observable_direct(model: &TeamModel, gamma: &[SensorSet]) -> bool {
    model.is_set_observable_direct(gamma.iter().fold(0, |s, g| s | g))
}

fn resource_count(gamma: &[SensorSet]) -> usize {
    gamma.iter().map(|g| g.count_ones() as usize).sum()
}

fn assert_paper_property(outcome: &SequenceOutcome, context: &str) {
    let bound = outcome.collective_bound;
    let exact = outcome.tolerated(StudyPolicy::Exact).unwrap();
    assert_eq!(exact, bound, "{context}: exact must reach the collective bound");
    assert_eq!(outcome.tolerated(StudyPolicy::Paper), Some(bound), "{context}: paper must reach the collective bound");
    for p in [StudyPolicy::Greedy, StudyPolicy::Random] {
        assert!(outcome.tolerated(p).unwrap() <= exact, "{context}: {p} tolerated more than exact");
    }
}

#[test]
fn a_fault_sequence_removes_every_resource_exactly_once() {
    let s = paper();
    let total = resource_count(&s.initial_resources);
    for seed in 0..20 {
        let faults = tolerance_fault_sequence(&s.initial_resources, seed, 0);
        assert_eq!(faults.len(), total);
        let mut sorted = faults.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), total, "seed {seed}: a resource is removed twice");
        let mut gamma = s.initial_resources.clone();
        for f in &faults {
            assert!(gamma[f.robot] & (1 << f.sensor) != 0, "seed {seed}: {f:?} is not a resource");
            assert!(apply_fault(&mut gamma, *f));
        }
        assert!(gamma.iter().all(|&g| g == 0), "seed {seed}: resources left after the sequence");
    }
}

#[test]
fn fault_sequences_are_reproducible_and_vary_with_seed_and_index() {
    let gamma = paper().initial_resources;
    assert_eq!(tolerance_fault_sequence(&gamma, 5, 3), tolerance_fault_sequence(&gamma, 5, 3));
    let per_index: Vec<_> = (0..10).map(|i| tolerance_fault_sequence(&gamma, 5, i)).collect();
    assert!(per_index.windows(2).any(|w| w[0] != w[1]));
    assert_ne!(tolerance_fault_sequence(&gamma, 5, 0), tolerance_fault_sequence(&gamma, 6, 0));
    let draw = |seed| random_fault_sequence(&gamma, &mut ChaCha8Rng::seed_from_u64(seed));
    assert_eq!(draw(9), draw(9));
}

#[test]
fn collective_bound_is_the_prefix_kept_collectively_observable_by_the_rank_test() {
    let s = paper();
    for seed in 0..10 {
        let faults = tolerance_fault_sequence(&s.initial_resources, seed, 0);
        let mut gamma = s.initial_resources.clone();
        let mut expected = None;
        for (t, f) in faults.iter().enumerate() {
            gamma[f.robot] &= !(1 << f.sensor);
            if expected.is_none() && !collectively_observable_direct(&s.team, &gamma) {
                expected = Some(t);
            }
        }
        assert_eq!(Some(collective_bound(&s.team, &s.initial_resources, &faults)), expected, "seed {seed}");
    }
}

#[test]
fn on_a_complete_graph_every_policy_tolerates_exactly_the_bound() {
    // With K3 every neighbourhood holds every sensor, so OHO ⇔ collective observability. Γ has
    // sensors {1,2,3}, {4}, {5}; removing 1 leaves {2,3,4,5} (observable), then removing 5 leaves
    // {2,3,4}, the one unobservable triple of the paper's catalogue: the bound is 1.
    let s = paper();
    let gamma = vec![set(&[1, 2, 3]), set(&[4]), set(&[5])];
    let start = team_oho_start(&s.team, &gamma, &Graph::complete(3).unwrap()).unwrap();
    let faults = [fault(0, 1), fault(2, 5), fault(0, 2), fault(0, 3), fault(1, 4)];
    let outcome = evaluate_sequence(&s.team, &start, &faults, &StudyPolicy::ALL, 1, &[0]).unwrap();
    assert_eq!(outcome.collective_bound, 1);
    for run in &outcome.runs {
        assert_eq!(run.tolerated, 1, "{}", run.policy);
        assert_eq!(run.decisions, 2, "{}: the policy is not consulted after the first untolerated fault", run.policy);
    }
}

#[test]
fn counting_stops_at_the_first_fault_the_policy_leaves_without_oho() {
    // Path 1–2–3 (0-based 0–1–2), Γ = {1}, {2,3}, {4,5}. Robot 2 (index 1) losing sensor 3
    // leaves robot 1 with {1,2}: not OHO. Greedy makes the faulty robot 2 connect to a
    // non-neighbour, but it has none, so greedy stops at 0. The only non-edge (1,3) is what the
    // random policy must add and what exact adds: robot 1 then sees {1,2,4,5}. Next, robot 3
    // losing 5 leaves {1,2,4} (observable, and the graph is complete), then robot 2 losing 2
    // leaves {1,4}: not collectively observable, so the bound is 2.
    let s = paper();
    let gamma = vec![set(&[1]), set(&[2, 3]), set(&[4, 5])];
    let path = Graph::from_edges(3, &[(0, 1), (1, 2)]).unwrap();
    let start = team_oho_start(&s.team, &gamma, &path).unwrap();
    assert_eq!(start.graph, path, "the path is team-OHO already and must be kept");
    let faults = [fault(1, 3), fault(2, 5), fault(1, 2), fault(0, 1), fault(2, 4)];
    let outcome = evaluate_sequence(&s.team, &start, &faults, &StudyPolicy::ALL, 1, &[0]).unwrap();
    assert_eq!(outcome.collective_bound, 2);
    assert_eq!(outcome.tolerated(StudyPolicy::Exact), Some(2));
    assert_eq!(outcome.tolerated(StudyPolicy::Paper), Some(2));
    assert_eq!(outcome.tolerated(StudyPolicy::Random), Some(2));
    assert_eq!(outcome.tolerated(StudyPolicy::Greedy), Some(0));
}

#[test]
fn tolerance_study_on_the_paper_scenario_meets_the_bound_with_the_oho_policies() {
    let s = paper();
    let config = ToleranceConfig { sequences: 20, seed: 3, policies: StudyPolicy::ALL.to_vec() };
    let mut seen = Vec::new();
    let records = tolerance_study(&s.team, &s.initial_resources, &s.initial_graph, &config, &mut |p| seen.push(p)).unwrap();
    assert_eq!(records.len(), 20);
    assert_eq!(seen.iter().map(|p| p.sequence).collect::<Vec<_>>(), (1..=20).collect::<Vec<_>>());
    for r in &records {
        assert_eq!(r.faults, tolerance_fault_sequence(&s.initial_resources, 3, r.sequence - 1));
        // The last fault removes the last resource, so nothing is tolerated to the end.
        assert!(r.outcome.collective_bound < r.faults.len());
        assert_paper_property(&r.outcome, &format!("sequence {}", r.sequence));
    }
}

#[test]
fn studies_are_reproducible_from_the_seed() {
    let s = paper();
    let config = ToleranceConfig { sequences: 4, seed: 11, policies: StudyPolicy::ALL.to_vec() };
    let counts = || {
        let records = tolerance_study(&s.team, &s.initial_resources, &s.initial_graph, &config, &mut |_| {}).unwrap();
        records.iter().map(|r| (r.faults.clone(), r.outcome.collective_bound, r.outcome.runs.iter().map(|x| x.tolerated).collect::<Vec<_>>())).collect::<Vec<_>>()
    };
    assert_eq!(counts(), counts());
}

#[test]
fn resource_total_is_the_nearest_achievable_count() {
    for d in paper_densities() {
        let total = resource_total(d, 9, 5).unwrap();
        assert!((total as f64 / 9.0 - d).abs() <= 0.5 / 9.0 + 1e-12, "density {d}: {total} resources");
    }
    assert_eq!(resource_total(1.2, 9, 5), Ok(11));
    assert_eq!(resource_total(5.0, 9, 5), Ok(45));
    assert!(matches!(resource_total(0.5, 9, 5), Err(StudyError::DensityOutOfRange { .. })));
    assert!(matches!(resource_total(5.3, 9, 5), Err(StudyError::DensityOutOfRange { .. })));
    assert!(matches!(resource_total(f64::NAN, 9, 5), Err(StudyError::BadDensity(_))));
    assert!(matches!(resource_total(-1.0, 9, 5), Err(StudyError::BadDensity(_))));
    assert!(resource_total(0.5, 9, 5).unwrap_err().to_string().contains("1..=5"));
}

#[test]
fn paper_densities_run_from_1_2_to_4_in_steps_of_0_4() {
    let d = paper_densities();
    assert_eq!(d.len(), 8);
    assert!((d[0] - 1.2).abs() < 1e-12 && (d[7] - 4.0).abs() < 1e-12);
    assert!(d.windows(2).all(|w| (w[1] - w[0] - 0.4).abs() < 1e-9));
}

#[test]
fn random_resources_have_the_requested_count_a_sensor_per_robot_and_are_collectively_observable() {
    let model = paper().team;
    for d in paper_densities() {
        let total = resource_total(d, 9, 5).unwrap();
        for seed in 0..5 {
            let gamma = random_resources(&model, 9, total, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
            assert_eq!(gamma.len(), 9);
            assert_eq!(resource_count(&gamma), total, "density {d}");
            assert!(gamma.iter().all(|&g| g != 0 && g & !model.all_sensors() == 0), "density {d}: {gamma:?}");
            assert!(collectively_observable_direct(&model, &gamma), "density {d}: {gamma:?}");
            assert_eq!(gamma, random_resources(&model, 9, total, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap());
        }
    }
    let full = random_resources(&model, 9, 45, &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
    assert!(full.iter().all(|&g| g == model.all_sensors()));
    assert!(matches!(random_resources(&model, 9, 8, &mut ChaCha8Rng::seed_from_u64(0)), Err(StudyError::DensityOutOfRange { .. })));
}

#[test]
fn density_study_starts_team_oho_and_meets_the_bound_with_the_oho_policies() {
    let s = paper();
    let config = DensityConfig { densities: paper_densities(), per_density: 1, seed: 2, policies: StudyPolicy::ALL.to_vec() };
    let records = density_study(&s.team, &s.initial_graph, &config, &mut |_| {}).unwrap();
    assert_eq!(records.len(), 8);
    for (r, &d) in records.iter().zip(&config.densities) {
        assert_eq!(r.density, d);
        let total = resource_count(&r.start.resources);
        assert_eq!(total, resource_total(d, 9, 5).unwrap());
        assert!((r.realised_density - total as f64 / 9.0).abs() < 1e-12);
        assert!(s.team.team_oho(&r.start.graph, &r.start.resources), "density {d}: start graph not team-OHO");
        for (u, v) in s.initial_graph.edges() {
            assert!(r.start.graph.has_edge(u, v), "density {d}: the start graph dropped an initial edge");
        }
        let mut sorted = r.faults.clone();
        sorted.sort();
        assert_eq!(sorted, resources_of(&r.start.resources));
        assert_paper_property(&r.outcome, &format!("density {d}"));
    }
}

#[test]
fn bad_study_requests_are_reported() {
    let s = paper();
    let none = ToleranceConfig { sequences: 0, seed: 0, policies: StudyPolicy::ALL.to_vec() };
    let err = tolerance_study(&s.team, &s.initial_resources, &s.initial_graph, &none, &mut |_| {}).unwrap_err();
    assert_eq!(err.to_string(), "the number of sequences must be at least 1");
    let no_policies = ToleranceConfig { sequences: 1, seed: 0, policies: vec![] };
    assert_eq!(tolerance_study(&s.team, &s.initial_resources, &s.initial_graph, &no_policies, &mut |_| {}).unwrap_err(), StudyError::NoPolicies);
    let twice_exact = ToleranceConfig { sequences: 1, seed: 0, policies: vec![StudyPolicy::Exact, StudyPolicy::Greedy, StudyPolicy::Exact] };
    let err = tolerance_study(&s.team, &s.initial_resources, &s.initial_graph, &twice_exact, &mut |_| {}).unwrap_err();
    assert_eq!(err.to_string(), "policy exact is listed twice");
    let bad_density = DensityConfig { densities: vec![1.2, 7.0], per_density: 1, seed: 0, policies: StudyPolicy::ALL.to_vec() };
    assert!(matches!(density_study(&s.team, &s.initial_graph, &bad_density, &mut |_| {}), Err(StudyError::DensityOutOfRange { .. })));
    let unobservable = vec![set(&[2]), set(&[3]), set(&[4])];
    assert_eq!(team_oho_start(&s.team, &unobservable, &Graph::complete(3).unwrap()).unwrap_err(), StudyError::NotCollectivelyObservable);
    assert!(matches!(team_oho_start(&s.team, &unobservable, &Graph::complete(4).unwrap()), Err(StudyError::SizeMismatch { .. })));
    let start = team_oho_start(&s.team, &s.initial_resources, &s.initial_graph).unwrap();
    let twice = [fault(8, 1), fault(8, 1)];
    let err = run_policy(&s.team, &start, &twice, StudyPolicy::Exact, |_| 0).unwrap_err();
    assert_eq!(err, StudyError::MissingResource { fault: 2, robot: 9, sensor: 1 });
}

#[test]
fn summaries_count_against_the_bound() {
    let run = |policy, tolerated| PolicyRun { policy, tolerated, decisions: tolerated + 1, planning_time: Duration::from_millis(tolerated as u64), slowest_decision: Duration::from_millis(1) };
    let outcomes = [
        SequenceOutcome { collective_bound: 5, runs: vec![run(StudyPolicy::Exact, 5), run(StudyPolicy::Greedy, 2)] },
        SequenceOutcome { collective_bound: 4, runs: vec![run(StudyPolicy::Exact, 4), run(StudyPolicy::Greedy, 4)] },
        SequenceOutcome { collective_bound: 9, runs: vec![run(StudyPolicy::Exact, 9), run(StudyPolicy::Greedy, 3)] },
    ];
    let s = summarize(&outcomes, &[StudyPolicy::Exact, StudyPolicy::Greedy, StudyPolicy::Paper]);
    assert_eq!(s.len(), 2, "policies without runs are left out");
    assert_eq!((s[0].policy, s[0].equal_to_bound, s[0].tolerated.min, s[0].tolerated.max), (StudyPolicy::Exact, 3, 4, 9));
    assert!((s[0].tolerated.mean - 6.0).abs() < 1e-12);
    assert_eq!((s[1].equal_to_bound, s[1].tolerated.min, s[1].tolerated.max, s[1].decisions), (1, 2, 4, 12));
    assert!((s[1].tolerated.mean - 3.0).abs() < 1e-12);
    assert_eq!(s[1].planning_time, Duration::from_millis(9));
    let b = bound_stats(&outcomes).unwrap();
    assert_eq!((b.min, b.max), (4, 9));
    assert!((b.mean - 6.0).abs() < 1e-12);
}
