//! `resmon model`: the team model of a scenario (sensor Gramians, observable sensor sets, each
//! robot's one-hop observability) as JSON or as a readable table.

use serde::Serialize;
use std::fmt::Write as _;
use std::path::PathBuf;
use team_model::linalg::{lambda_max, lambda_min};
use team_model::sensors::set_members;
use team_model::Scenario;

#[derive(Debug, clap::Args)]
pub struct ModelArgs {
    /// Scenario file (TOML); the embedded paper scenario when omitted.
    pub scenario: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Serialize, PartialEq)]
pub struct SensorReport {
    pub id: usize,
    pub trace: f64,
    pub lambda_min: f64,
    pub lambda_max: f64,
}

#[derive(Debug, Serialize, PartialEq)]
pub struct RobotReport {
    pub id: usize,
    pub sensors: Vec<usize>,
    pub neighbours: Vec<usize>,
    pub oho: bool,
    pub lambda_min: f64,
    pub trace_inverse: Option<f64>,
}

/// The object `resmon model --json` prints (ids 1-based).
#[derive(Debug, Serialize, PartialEq)]
pub struct ModelReport {
    pub state_dim: usize,
    pub sensors: Vec<SensorReport>,
    pub observable_sensor_sets: Vec<Vec<usize>>,
    pub collectively_observable: bool,
    pub robots: Vec<RobotReport>,
    pub team_oho: bool,
    pub objective: Option<f64>,
}

fn one_based(set: u32) -> Vec<usize> {
    set_members(set).map(|k| k + 1).collect()
}

/// The model report of a scenario's initial team.
pub fn model_report(s: &Scenario) -> ModelReport {
    let m = &s.team;
    let g = &s.initial_graph;
    let gamma = &s.initial_resources;
    let sensors = (0..m.sensor_count())
        .map(|k| {
            let theta = m.sensor_gramian(k);
            SensorReport { id: k + 1, trace: theta.trace(), lambda_min: lambda_min(theta), lambda_max: lambda_max(theta) }
        })
        .collect();
    let robots = (0..s.robot_count())
        .map(|i| RobotReport {
            id: i + 1,
            sensors: one_based(gamma[i]),
            neighbours: g.neighbours(i).map(|j| j + 1).collect(),
            oho: m.robot_oho(g, gamma, i),
            lambda_min: m.robot_lambda_min(g, gamma, i),
            trace_inverse: m.robot_trace_inverse(g, gamma, i),
        })
        .collect();
    ModelReport {
        state_dim: m.state_dim(),
        sensors,
        observable_sensor_sets: m.observable_sensor_sets().into_iter().map(one_based).collect(),
        collectively_observable: m.collectively_observable(gamma),
        robots,
        team_oho: m.team_oho(g, gamma),
        objective: m.objective(g, gamma),
    }
}

fn list(v: &[usize]) -> String {
    v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(",")
}

/// The same report as a readable table.
pub fn render_table(r: &ModelReport) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "state dimension: {}", r.state_dim);
    let _ = writeln!(out, "\nsensor  trace(Θ)      λ_min(Θ)      λ_max(Θ)");
    for s in &r.sensors {
        let _ = writeln!(out, "{:>6}  {:<12.6e}  {:<12.6e}  {:<12.6e}", s.id, s.trace, s.lambda_min, s.lambda_max);
    }
    let sets: Vec<String> = r.observable_sensor_sets.iter().map(|s| format!("{{{}}}", list(s))).collect();
    let _ = writeln!(out, "\nobservable sensor sets ({}): {}", sets.len(), sets.join(" "));
    let _ = writeln!(out, "collectively observable: {}", if r.collectively_observable { "yes" } else { "no" });
    let _ = writeln!(out, "\nrobot  sensors    neighbours         OHO  λ_min(O_i)    trace(O_i⁻¹)");
    for rb in &r.robots {
        let ti = rb.trace_inverse.map(|t| format!("{t:.6e}")).unwrap_or_else(|| "∞".into());
        let _ = writeln!(
            out,
            "{:>5}  {:<9}  {:<17}  {:<3}  {:<12.6e}  {}",
            rb.id,
            list(&rb.sensors),
            list(&rb.neighbours),
            if rb.oho { "yes" } else { "no" },
            rb.lambda_min,
            ti
        );
    }
    let j = r.objective.map(|j| format!("{j:.6e}")).unwrap_or_else(|| "∞ (some O_i is singular)".into());
    let _ = writeln!(out, "\nteam OHO: {}    J = (1/N) Σ trace(O_i⁻¹) = {j}", if r.team_oho { "yes" } else { "no" });
    out
}

/// Runs `resmon model`; returns what to print.
pub fn run(args: &ModelArgs) -> Result<String, team_model::ScenarioError> {
    let s = team_model::embedded::load_scenario(args.scenario.as_deref())?;
    let report = model_report(&s);
    Ok(if args.json {
        serde_json::to_string_pretty(&report).unwrap_or_default() + "\n"
    } else {
        render_table(&report)
    })
}
