//! The paper scenario replayed with the planners.

use planner::{plan, PlanRequest, PlanStatus, Policy};
use team_model::{Graph, Scenario};

fn paper() -> Scenario {
    team_model::embedded::paper()
}

/// Replays the six failures with `policy`, each decision starting from the previous one's graph.
fn replay(s: &Scenario, policy: Policy) -> Vec<(PlanStatus, Vec<(usize, usize)>, Option<f64>, Vec<usize>, Graph)> {
    let mut graph = s.initial_graph.clone();
    let mut out = Vec::new();
    for (k, &(tick, robot, sensor)) in s.failures().iter().enumerate() {
        let gamma = s.resources_after_failures(k + 1);
        let mut req = PlanRequest::new(&s.team, &gamma, &graph);
        req.faulty_robot = Some(robot);
        let o = plan(&req, &policy).expect("valid request");
        eprintln!(
            "{policy} failure {} (tick {tick}, robot {}, sensor {}): {} added {:?} J = {:?} lost OHO {:?} nodes {} proved {} ({:?})",
            k + 1,
            robot + 1,
            sensor + 1,
            o.status.as_str(),
            o.added.iter().map(|&(i, j)| (i + 1, j + 1)).collect::<Vec<_>>(),
            o.objective,
            o.lost_oho.iter().map(|i| i + 1).collect::<Vec<_>>(),
            o.nodes,
            o.proved_optimal,
            o.solve_time
        );
        graph = o.graph.clone();
        out.push((o.status, o.added, o.objective, o.lost_oho, o.graph));
    }
    out
}

#[test]
fn exact_replay_matches_the_paper_narrative() {
    let s = paper();
    let decisions = replay(&s, Policy::Exact);
    let statuses: Vec<PlanStatus> = decisions.iter().map(|d| d.0).collect();
    use PlanStatus::*;
    assert_eq!(statuses, vec![Reconfigured, Unchanged, Reconfigured, Unchanged, Reconfigured, Unchanged]);
    // After failure 1, robot 8 (0-based 7) is the one that lost OHO.
    assert_eq!(decisions[0].3, vec![7]);
    for (k, d) in decisions.iter().enumerate() {
        let gamma = s.resources_after_failures(k + 1);
        assert!(s.team.team_oho(&d.4, &gamma), "failure {}", k + 1);
        assert!(d.4.is_connected());
        let j = s.team.objective(&d.4, &gamma).expect("finite J");
        assert!((d.2.expect("objective") - j).abs() <= 1e-12 * j);
    }
}
