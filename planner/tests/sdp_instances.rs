//! Benchmark instances: generated teams lose OHO exactly as asked, and the paper decisions follow
//! the exact policy (checked against brute-force enumeration and the SDP branch and bound).

use planner::instances::{exact_policy_decision, generated_instance, paper_fault_instances, InstanceError};
use planner::sdp_relaxation::{plan_by_sdp_branch_and_bound, SdpBnbOptions};
use team_model::sensors::set_members;
use team_model::MAX_PLANNER_ROBOTS;

#[test]
fn generated_instances_lose_oho_exactly_as_asked() {
    for &(robots, losing) in &[(9, 1), (9, 2), (9, 3), (16, 2), (40, 3), (100, 3)] {
        let inst = generated_instance(robots, losing, 5).unwrap();
        let m = &inst.model;
        assert_eq!((m.state_dim(), m.sensor_count()), (15, 5));
        assert_eq!(inst.graph.n(), robots);
        assert!(inst.graph.is_connected(), "{}", inst.name);
        assert!(m.team_oho(&inst.graph, &inst.resources_before), "{}: not OHO before the failure", inst.name);
        let lost = m.robots_without_oho(&inst.graph, &inst.resources);
        assert_eq!(lost.len(), losing, "{}", inst.name);
        assert_eq!(lost, inst.losing_oho);
        assert!(m.collectively_observable(&inst.resources), "{}", inst.name);
        // Exactly one sensor of the faulty robot failed.
        for i in 0..robots {
            let expected = if i == inst.faulty_robot { inst.resources_before[i] & !(1 << inst.failed_sensor) } else { inst.resources_before[i] };
            assert_eq!(inst.resources[i], expected, "robot {i}");
        }
        assert!(set_members(inst.resources_before[inst.faulty_robot]).any(|s| s == inst.failed_sensor));
        // Every robot that lost OHO is the faulty robot or one of its neighbours.
        assert!(lost.iter().all(|&i| i == inst.faulty_robot || inst.graph.has_edge(i, inst.faulty_robot)));
    }
}

#[test]
fn generated_instances_are_deterministic_and_reject_bad_sizes() {
    let a = generated_instance(20, 2, 3).unwrap();
    let b = generated_instance(20, 2, 3).unwrap();
    assert_eq!((a.graph, a.resources, a.faulty_robot), (b.graph, b.resources, b.faulty_robot));
    assert_eq!(generated_instance(1, 1, 0).unwrap_err(), InstanceError::RobotCount(1));
    assert_eq!(generated_instance(MAX_PLANNER_ROBOTS + 1, 1, 0).unwrap_err(), InstanceError::RobotCount(MAX_PLANNER_ROBOTS + 1));
    assert_eq!(generated_instance(9, 0, 0).unwrap_err(), InstanceError::LosingCount { robots: 9, losing: 0 });
}

#[test]
fn paper_decisions_follow_the_exact_policy() {
    let (model, decisions) = paper_fault_instances().unwrap();
    assert_eq!(decisions.len(), 6);
    // The scenario's narrative: failures 1, 3 and 5 need a reconfiguration.
    let needing: Vec<usize> = decisions.iter().filter(|d| !d.losing_oho.is_empty()).map(|d| d.failure).collect();
    assert_eq!(needing, vec![1, 3, 5]);
    for (k, d) in decisions.iter().enumerate() {
        if k > 0 {
            assert_eq!(d.graph_before, decisions[k - 1].graph_after, "decisions chain");
        }
        assert!(model.team_oho(&d.graph_after, &d.resources) && d.graph_after.is_connected());
        let reference = exact_policy_decision(&model, &d.resources, &d.graph_before, 3).unwrap().expect("a graph within 3 changes");
        assert_eq!(d.graph_before.difference(&reference).0.len(), d.graph_before.difference(&d.graph_after).0.len(), "failure {}: change count", d.failure);
        let (j, r) = (model.objective(&d.graph_after, &d.resources).unwrap(), model.objective(&reference, &d.resources).unwrap());
        assert!((j - r).abs() <= 1e-9 * r, "failure {}: planner J {j} vs enumeration {r}", d.failure);
    }
}

#[test]
#[cfg_attr(debug_assertions, ignore = "paper-size SDP solves (n = 15) take minutes unoptimised: Clarabel's generic solver is instantiated in this crate; run with --profile ci (scripts/test.sh) or --release")]
fn sdp_branch_and_bound_reproduces_the_first_paper_decision() {
    let (model, decisions) = paper_fault_instances().unwrap();
    let d = &decisions[0];
    let out = plan_by_sdp_branch_and_bound(&model, &d.resources, &d.graph_before, 2, &SdpBnbOptions::default()).unwrap();
    assert_eq!(out.changes, Some(d.graph_before.difference(&d.graph_after).0.len()));
    assert!(out.proved_optimal);
    let sdp = out.last.unwrap();
    let (j, r) = (sdp.objective.unwrap(), model.objective(&d.graph_after, &d.resources).unwrap());
    assert!((j - r).abs() <= 1e-6 * r, "SDP B&B J {j} vs planner {r} (1e-6 relative: interior-point accuracy)");
}
