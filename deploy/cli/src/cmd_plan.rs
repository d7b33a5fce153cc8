//! `resmon plan`: one planning decision, printed as one JSON object.
//!
//! `resmon plan INSTANCE.json [--policy P] [--budget E] [--seed S] [--epsilon ε]
//! [--baseline-trigger T]` plans the JSON instance (format: `planner::instance`).
//! `resmon plan --scenario S
//! --after-failures K [...]` plans failure K of a scenario (S a scenario file, or `paper` for
//! the embedded one): Γ = resources after the first K failures, the previous graph = what the
//! `exact` policy produced after failures 1..K−1 (each decision starting from the previous
//! decision's graph), faulty robot = the robot of failure K.

use planner::instance::{outcome_json, Instance, InstanceError};
use planner::{plan, BaselineTrigger, PlanError, PlanRequest, Policy};
use std::path::PathBuf;
use team_model::{Scenario, ScenarioError};
use thiserror::Error;

#[derive(Debug, Clone, clap::Args)]
pub struct PlanArgs {
    /// The JSON planning instance.
    #[arg(required_unless_present = "scenario", conflicts_with = "scenario")]
    pub instance: Option<PathBuf>,
    /// A scenario file, or the name of an embedded scenario (`paper`, `paper-2026-12-12`).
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
    /// When the greedy and random baselines act: every-fault (the paper's) or oho-lost.
    #[arg(long, default_value_t = BaselineTrigger::EveryFault)]
    pub baseline_trigger: BaselineTrigger,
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
        "greedy" => Ok(Policy::Greedy { trigger: args.baseline_trigger }),
        "random" => Ok(Policy::Random { seed: args.seed, trigger: args.baseline_trigger }),
        _ => Err(PlanCliError::Policy(args.policy.clone())),
    }
}

fn load_scenario(name: &str) -> Result<Scenario, PlanCliError> {
    Ok(team_model::embedded::load_scenario(Some(std::path::Path::new(name)))?)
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
        PlanArgs { instance: None, scenario: Some("paper".into()), after_failures: Some(k), policy: policy.into(), budget: 1, seed: 0, baseline_trigger: BaselineTrigger::EveryFault, epsilon: None }
    }

    fn plan_json(policy: &str, k: usize) -> serde_json::Value {
        serde_json::from_str(&run(&args(policy, k)).unwrap()).unwrap()
    }

    /// The paper's Application section: ξ1 adds (5,8), ξ3 adds (1,3) and (3,9), ξ5 leaves only
    /// robot 8 without OHO; ξ2, ξ4 and ξ6 are benign. Both the exact planner and Algorithm 1.
    #[test]
    fn the_embedded_paper_scenario_gives_the_papers_decisions() {
        for policy in ["exact", "paper"] {
            let out = plan_json(policy, 1);
            assert_eq!(out["status"], "reconfigured", "{policy}");
            assert_eq!(out["lost_oho"], serde_json::json!([8]), "{policy}");
            assert_eq!(out["added"], serde_json::json!([[5, 8]]), "{policy}");
            let out = plan_json(policy, 3);
            assert_eq!(out["added"], serde_json::json!([[1, 3], [3, 9]]), "{policy}");
            assert_eq!(plan_json(policy, 5)["lost_oho"], serde_json::json!([8]), "{policy}");
            for benign in [2, 4, 6] {
                assert_eq!(plan_json(policy, benign)["status"], "unchanged", "{policy} failure {benign}");
            }
        }
        assert_eq!(plan_json("exact", 1)["proved_optimal"], true);
    }

    #[test]
    fn bad_arguments_are_reported() {
        assert!(matches!(run(&args("exact", 7)), Err(PlanCliError::FailureIndex { got: 7, available: 6 })));
        assert!(matches!(run(&args("fastest", 1)), Err(PlanCliError::Policy(_))));
        let missing = PlanArgs { instance: Some("/nonexistent/x.json".into()), scenario: None, after_failures: None, ..args("exact", 1) };
        assert!(run(&missing).unwrap_err().to_string().contains("/nonexistent/x.json"));
    }
}
