//! `resmon plan`: one planning decision, printed as one JSON object.
//!
//! `resmon plan INSTANCE.json [--policy P] [--budget E] [--seed S] [--epsilon ε]` plans the JSON
//! instance (format: `base_station::planner::instance`). `resmon plan --scenario S
//! --after-failures K [...]` plans failure K of a scenario (S a scenario file, or `paper` for
//! the embedded one): Γ = resources after the first K failures, the previous graph = what the
//! `exact` policy produced after failures 1..K−1 (each decision starting from the previous
//! decision's graph), faulty robot = the robot of failure K.

use base_station::planner::instance::{outcome_json, Instance, InstanceError};
use base_station::planner::{plan, PlanError, PlanRequest, Policy};
use std::path::PathBuf;
use team_model::{Scenario, ScenarioError};
use thiserror::Error;

#[derive(Debug, Clone, clap::Args)]
pub struct PlanArgs {
    /// The JSON planning instance.
    #[arg(required_unless_present = "scenario", conflicts_with = "scenario")]
    pub instance: Option<PathBuf>,
    /// A scenario file, or `paper` for the embedded paper scenario.
    #[arg(long, requires = "after_failures")]
    pub scenario: Option<String>,
    /// Plan the K-th scheduled failure of the scenario (1-based).
    #[arg(long, requires = "scenario")]
    pub after_failures: Option<usize>,
    /// exact (default), paper, misdp, greedy or random.
    #[arg(long, default_value = "exact")]
    pub policy: String,
    /// Edge budget e of the misdp policy.
    #[arg(long, default_value_t = 1)]
    pub budget: usize,
    /// Seed of the random policy.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// ε of the paper policy's regularised step (default 1e-6 × mean trace of the Θ_k).
    #[arg(long)]
    pub epsilon: Option<f64>,
}

#[derive(Debug, Error)]
pub enum PlanCliError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    Instance { path: PathBuf, source: InstanceError },
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    #[error("--after-failures must be in 1..={available} (the scenario's failures), got {got}")]
    FailureIndex { got: usize, available: usize },
    #[error("unknown --policy `{0}`: expected exact, paper, misdp, greedy or random")]
    Policy(String),
    #[error("planning failed: {0}")]
    Plan(#[from] PlanError),
    #[error("give an instance file or --scenario with --after-failures")]
    NothingToPlan,
}

/// The policy named by `--policy` with `--budget`, `--seed` and `--epsilon`.
pub fn policy_from_args(args: &PlanArgs) -> Result<Policy, PlanCliError> {
    match args.policy.trim().to_ascii_lowercase().as_str() {
        "exact" => Ok(Policy::Exact),
        "paper" => Ok(Policy::Paper { epsilon: args.epsilon }),
        "misdp" => Ok(Policy::Misdp { budget: args.budget }),
        "greedy" => Ok(Policy::Greedy),
        "random" => Ok(Policy::Random { seed: args.seed }),
        _ => Err(PlanCliError::Policy(args.policy.clone())),
    }
}

fn load_scenario(name: &str) -> Result<Scenario, PlanCliError> {
    if name == "paper" && !std::path::Path::new(name).exists() {
        Ok(crate::scenarios::load_scenario(None)?)
    } else {
        Ok(crate::scenarios::load_scenario(Some(std::path::Path::new(name)))?)
    }
}

/// Runs the command; returns the JSON text of the decision.
pub fn run(args: &PlanArgs) -> Result<String, PlanCliError> {
    let policy = policy_from_args(args)?;
    let value = match (&args.instance, &args.scenario, args.after_failures) {
        (Some(path), _, _) => {
            let text = std::fs::read_to_string(path).map_err(|source| PlanCliError::Read { path: path.clone(), source })?;
            let inst = Instance::from_json_str(&text).map_err(|source| PlanCliError::Instance { path: path.clone(), source })?;
            outcome_json(&plan(&inst.request(), &policy)?, &policy)
        }
        (None, Some(name), Some(k)) => {
            let s = load_scenario(name)?;
            let failures = s.failures();
            if k == 0 || k > failures.len() {
                return Err(PlanCliError::FailureIndex { got: k, available: failures.len() });
            }
            let positions: Vec<[f64; 2]> = s.initial_poses().iter().map(|p| [p[0], p[1]]).collect();
            let mut graph = s.initial_graph.clone();
            for j in 1..k {
                let gamma = s.resources_after_failures(j);
                let mut req = PlanRequest::new(&s.team, &gamma, &graph);
                req.faulty_robot = Some(failures[j - 1].1);
                graph = plan(&req, &Policy::Exact)?.graph;
            }
            let gamma = s.resources_after_failures(k);
            let mut req = PlanRequest::new(&s.team, &gamma, &graph);
            req.faulty_robot = Some(failures[k - 1].1);
            req.positions = Some(&positions);
            outcome_json(&plan(&req, &policy)?, &policy)
        }
        _ => return Err(PlanCliError::NothingToPlan),
    };
    Ok(value.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(policy: &str, k: usize) -> PlanArgs {
        PlanArgs { instance: None, scenario: Some("paper".into()), after_failures: Some(k), policy: policy.into(), budget: 1, seed: 0, epsilon: None }
    }

    #[test]
    fn paper_scenario_failure_one_reconfigures_robot_eight() {
        let out: serde_json::Value = serde_json::from_str(&run(&args("exact", 1)).unwrap()).unwrap();
        assert_eq!(out["status"], "reconfigured");
        assert_eq!(out["lost_oho"], serde_json::json!([8]));
        assert_eq!(out["proved_optimal"], true);
        assert!(out["added"].as_array().unwrap().iter().all(|e| e.as_array().unwrap().contains(&serde_json::json!(8))));
        let out: serde_json::Value = serde_json::from_str(&run(&args("exact", 2)).unwrap()).unwrap();
        assert_eq!(out["status"], "unchanged");
    }

    #[test]
    fn bad_arguments_are_reported() {
        assert!(matches!(run(&args("exact", 7)), Err(PlanCliError::FailureIndex { got: 7, available: 6 })));
        assert!(matches!(run(&args("fastest", 1)), Err(PlanCliError::Policy(_))));
        let missing = PlanArgs { instance: Some("/nonexistent/x.json".into()), scenario: None, after_failures: None, ..args("exact", 1) };
        assert!(run(&missing).unwrap_err().to_string().contains("/nonexistent/x.json"));
    }
}
