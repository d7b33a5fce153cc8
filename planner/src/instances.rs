//! Benchmark instances on the paper's process (5 quadrotors, n = 15, the paper's five sensors,
//! T = 1): generated teams in which a sensor failure takes one-hop observability (OHO) from an
//! exact number of robots, and the six decisions of the paper scenario.

use crate::{plan, PlanRequest, PlanStatus, Policy};
use crate::sdp_relaxation::{enumerate_misdp, SdpBnbError};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use team_model::graph::distance;
use team_model::sensors::{per_drone_sensor, set_members, PAPER_REDUCED_ROWS};
use team_model::{Graph, ExogenousModel, SensorSet, TeamModel, MAX_PLANNER_ROBOTS};
use thiserror::Error;


/// Attempts (fresh positions and sensors) before `generated_instance` gives up.
const MAX_ATTEMPTS: usize = 500;
/// Mean degree aimed at by the random geometric graph.
const TARGET_MEAN_DEGREE: f64 = 5.0;

#[derive(Debug, Error, PartialEq)]
pub enum InstanceError {
    #[error("an instance needs 2..={MAX_PLANNER_ROBOTS} robots, got {0}")]
    RobotCount(usize),
    #[error("between 1 and {robots} robots can lose OHO, asked for {losing}")]
    LosingCount { robots: usize, losing: usize },
    #[error("no single sensor failure made exactly {losing} of {robots} robots lose OHO in {MAX_ATTEMPTS} attempts (seed {seed})")]
    NotFound { robots: usize, losing: usize, seed: u64 },
    #[error("the paper scenario failed to load: {0}")]
    Scenario(String),
    #[error("the exact planner found no graph restoring OHO after failure {failure}")]
    Unrecoverable { failure: usize },
    #[error("the planner rejected a paper decision: {0}")]
    Planner(String),
}

/// A team right after a sensor failure.
#[derive(Debug, Clone)]
pub struct Instance {
    pub name: String,
    pub model: TeamModel,
    /// Γ after the failure.
    pub resources: Vec<SensorSet>,
    /// Γ before the failure (team OHO on `graph`).
    pub resources_before: Vec<SensorSet>,
    /// The communication graph (connected; the failure does not change it).
    pub graph: Graph,
    /// Robot positions in the unit square (the graph is their Δ-disk graph plus bridging edges).
    pub positions: Vec<[f64; 2]>,
    pub faulty_robot: usize,
    /// The sensor (0-based) that failed on `faulty_robot`.
    pub failed_sensor: usize,
    /// Robots (0-based) that are not OHO after the failure.
    pub losing_oho: Vec<usize>,
}

/// The paper's team model: cyclic pursuit of 5 drones with θ = π/5, sensors ĥ1…ĥ5, T = 1.
pub fn paper_model() -> TeamModel {
    let process = ExogenousModel::cyclic_pursuit(5, std::f64::consts::PI / 5.0).expect("5 drones and a finite θ are valid");
    let sensors = PAPER_REDUCED_ROWS.iter().map(|h| per_drone_sensor(h, 5)).collect();
    TeamModel::new(process.a, sensors, 1.0).expect("the paper's catalogue is valid")
}

/// A connected team of `robots` on the paper's process in which one sensor failure leaves exactly
/// `losing_oho` robots without OHO while the team stays collectively observable. Deterministic in
/// `seed`.
///
/// Construction: random positions in the unit square, their Δ-disk graph (Δ for a mean degree of
/// about 5) bridged to connectivity by shortest edges; two random sensors per robot, topped up
/// until the team is OHO, then pruned (random order) while it stays OHO, so every sensor left is
/// needed by some robot; finally a failure (robot, sensor) is drawn among those that break OHO for
/// exactly `losing_oho` robots.
pub fn generated_instance(robots: usize, losing_oho: usize, seed: u64) -> Result<Instance, InstanceError> {
    if !(2..=MAX_PLANNER_ROBOTS).contains(&robots) {
        return Err(InstanceError::RobotCount(robots));
    }
    if losing_oho == 0 || losing_oho > robots {
        return Err(InstanceError::LosingCount { robots, losing: losing_oho });
    }
    let model = paper_model();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..MAX_ATTEMPTS {
        let positions: Vec<[f64; 2]> = (0..robots).map(|_| [rng.r#gen::<f64>(), rng.r#gen::<f64>()]).collect();
        let graph = bridged_disk_graph(&positions);
        let before = minimal_oho_resources(&model, &graph, &mut rng);
        let mut failures = Vec::new();
        for robot in 0..robots {
            for sensor in set_members(before[robot]) {
                let mut after = before.clone();
                after[robot] &= !(1 << sensor);
                // Only the faulty robot's closed neighbourhood sees a change (the team was OHO).
                let losing: Vec<usize> = graph.closed_neighbourhood(robot).filter(|&i| !model.robot_oho(&graph, &after, i)).collect();
                if losing.len() == losing_oho && model.collectively_observable(&after) {
                    failures.push((robot, sensor, after, losing));
                }
            }
        }
        if let Some((robot, sensor, after, losing)) = failures.choose(&mut rng).cloned() {
            return Ok(Instance {
                name: format!("N={robots} losing={losing_oho} seed={seed}"),
                model,
                resources: after,
                resources_before: before,
                graph,
                positions,
                faulty_robot: robot,
                failed_sensor: sensor,
                losing_oho: losing,
            });
        }
    }
    Err(InstanceError::NotFound { robots, losing: losing_oho, seed })
}

/// The Δ-disk graph with Δ = √(d̄ / (πN)) (mean degree ≈ d̄ in the unit square), made connected by
/// repeatedly adding the shortest edge from robot 0's component to the rest (ties: smallest
/// reached robot, then smallest other robot). Each unreached robot keeps its nearest reached
/// robot, so all the bridges cost O(N²) together.
fn bridged_disk_graph(positions: &[[f64; 2]]) -> Graph {
    let n = positions.len();
    let delta = (TARGET_MEAN_DEGREE / (std::f64::consts::PI * n as f64)).sqrt();
    let mut g = Graph::disk(positions, delta).expect("robot count checked");
    let mut reached = component_of_first(&g);
    let mut fresh: Vec<usize> = (0..n).filter(|&i| reached[i]).collect();
    let mut nearest = vec![(f64::INFINITY, usize::MAX); n];
    loop {
        for j in (0..n).filter(|&j| !reached[j]) {
            for &i in &fresh {
                let d = distance(positions[i], positions[j]);
                if d.total_cmp(&nearest[j].0).then(i.cmp(&nearest[j].1)).is_lt() {
                    nearest[j] = (d, i);
                }
            }
        }
        let bridge = (0..n).filter(|&j| !reached[j]).min_by(|&a, &b| nearest[a].0.total_cmp(&nearest[b].0).then(nearest[a].1.cmp(&nearest[b].1)).then(a.cmp(&b)));
        let Some(j) = bridge else { return g };
        g.add_edge(nearest[j].1, j);
        let now = component_of_first(&g);
        fresh = (0..n).filter(|&k| now[k] && !reached[k]).collect();
        reached = now;
    }
}

fn component_of_first(g: &Graph) -> Vec<bool> {
    let mut reached = vec![false; g.n()];
    let mut stack = vec![0];
    reached[0] = true;
    while let Some(i) = stack.pop() {
        for j in g.neighbours(i) {
            if !std::mem::replace(&mut reached[j], true) {
                stack.push(j);
            }
        }
    }
    reached
}

/// Sensors making the team OHO on `graph` with none to spare: two random sensors per robot, extra
/// random sensors for robots that lack OHO, then every removable sensor removed (random order,
/// keeping at least one per robot).
fn minimal_oho_resources(model: &TeamModel, graph: &Graph, rng: &mut ChaCha8Rng) -> Vec<SensorSet> {
    let k = model.sensor_count();
    let mut gamma: Vec<SensorSet> = (0..graph.n()).map(|_| (1 << rng.gen_range(0..k)) | (1 << rng.gen_range(0..k))).collect();
    while let Some(&i) = model.robots_without_oho(graph, &gamma).first() {
        if gamma[i] == model.all_sensors() {
            // Its own sensors cannot help any more: give one to a neighbour (or to everyone).
            let j = graph.neighbours(i).find(|&j| gamma[j] != model.all_sensors()).unwrap_or(i);
            gamma[j] |= 1 << rng.gen_range(0..k);
            if j == i {
                gamma.iter_mut().for_each(|s| *s = model.all_sensors());
            }
        } else {
            gamma[i] |= 1 << rng.gen_range(0..k);
        }
    }
    let mut held: Vec<(usize, usize)> = (0..graph.n()).flat_map(|i| set_members(gamma[i]).map(move |s| (i, s))).collect();
    held.shuffle(rng);
    for (i, s) in held {
        if gamma[i].count_ones() < 2 {
            continue;
        }
        gamma[i] &= !(1 << s);
        // The team was OHO; only robot i's closed neighbourhood can have lost it.
        if !graph.closed_neighbourhood(i).all(|j| model.robot_oho(graph, &gamma, j)) {
            gamma[i] |= 1 << s;
        }
    }
    gamma
}

/// One decision of the paper scenario: Γ right after failure `failure` (1-based) and the graph the
/// team had before it (the graph chosen by the previous decision).
#[derive(Debug, Clone)]
pub struct PaperDecision {
    /// 1-based index of the failure in the schedule.
    pub failure: usize,
    /// (tick, robot, sensor), 0-based robot and sensor.
    pub event: (u64, usize, usize),
    pub resources: Vec<SensorSet>,
    pub graph_before: Graph,
    /// The graph chosen by the exact policy (fewest changes restoring OHO, then least J).
    pub graph_after: Graph,
    /// Robots without OHO right after the failure (empty: no reconfiguration needed).
    pub losing_oho: Vec<usize>,
}

/// The paper scenario's model and its six decisions, each starting from the graph the exact
/// policy (`planner::plan`, `Policy::Exact`) chose after the previous failure.
pub fn paper_fault_instances() -> Result<(TeamModel, Vec<PaperDecision>), InstanceError> {
    let scenario = team_model::embedded::PAPER.load().map_err(|e| InstanceError::Scenario(e.to_string()))?;
    let mut graph = scenario.initial_graph.clone();
    let mut decisions = Vec::new();
    for (k, &event) in scenario.failures().iter().enumerate() {
        let resources = scenario.resources_after_failures(k + 1);
        let losing_oho = scenario.team.robots_without_oho(&graph, &resources);
        let request = PlanRequest { faulty_robot: Some(event.1), ..PlanRequest::new(&scenario.team, &resources, &graph) };
        let outcome = plan(&request, &Policy::Exact).map_err(|e| InstanceError::Planner(e.to_string()))?;
        if outcome.status == PlanStatus::Infeasible {
            return Err(InstanceError::Unrecoverable { failure: k + 1 });
        }
        let graph_after = outcome.graph;
        decisions.push(PaperDecision { failure: k + 1, event, resources, graph_before: graph, graph_after: graph_after.clone(), losing_oho });
        graph = graph_after;
    }
    Ok((scenario.team, decisions))
}

/// The exact policy by enumeration, a reference independent of `planner`: Ā itself if it is
/// connected and team OHO, else the least-J graph among those with the fewest changes; `None` when
/// no graph within `max_changes` changes is feasible.
pub fn exact_policy_decision(model: &TeamModel, gamma: &[SensorSet], previous: &Graph, max_changes: usize) -> Result<Option<Graph>, SdpBnbError> {
    if previous.is_connected() && model.team_oho(previous, gamma) {
        return Ok(Some(previous.clone()));
    }
    for budget in 1..=max_changes {
        if let Some(g) = enumerate_misdp(model, gamma, previous, budget)?.graph {
            return Ok(Some(g));
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_model_matches_the_paper_scenario() {
        let s = team_model::embedded::paper();
        let m = paper_model();
        assert_eq!(m.state_dim(), s.team.state_dim());
        for k in 0..5 {
            assert!((m.sensor_gramian(k) - s.team.sensor_gramian(k)).norm() < 1e-12);
        }
    }
}
