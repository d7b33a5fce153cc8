//! The planner benchmark: the structured exact planner (`planner`) on the paper scenario's
//! decisions, on generated teams of N = 9 … 100 robots and on swarm-scale teams (N = 120 with 4
//! and N = 1,000 with 10 robots losing OHO at once), the MISDP for budgets e = 1 … 3, and —
//! in the same process, on the same instances — the SDP-relaxation branch and bound
//! (`sdp_relaxation`), so the ratio structured : SDP B&B is measured, not quoted.
//!
//! Targets are shown, never asserted. Times are wall-clock medians (and 90th percentiles, nearest
//! rank) of repeated runs on one thread; OpenBLAS is limited to one thread by `sdp_relaxation`.

use crate::instances::{generated_instance, paper_fault_instances, Instance, InstanceError, PaperDecision};
use crate::{plan, solve_misdp, PlanError, PlanRequest, Policy};
use crate::sdp_relaxation::{plan_by_sdp_branch_and_bound, solve_misdp_by_sdp_branch_and_bound, SdpBnbError, SdpBnbOptions};
use std::fmt;
use std::time::{Duration, Instant};
use team_model::TeamModel;
use thiserror::Error;

/// Most changes the SDP B&B may try when it plays the exact policy on a paper decision.
const SDP_MAX_CHANGES: usize = 3;
/// Seed of every generated instance (fixed so runs compare).
const INSTANCE_SEED: u64 = 1;
/// Search nodes a swarm-scale row may explore per decision, so that the row ends in seconds when
/// the bound does not close; such a row shows `proved` NO and its gap.
const SWARM_NODE_LIMIT: u64 = 20_000;

#[derive(Debug, Error)]
pub enum BenchError {
    #[error("instance: {0}")]
    Instance(#[from] InstanceError),
    #[error("planner: {0}")]
    Planner(#[from] PlanError),
    #[error("SDP branch and bound: {0}")]
    Sdp(#[from] SdpBnbError),
}

/// How a row's figures are expressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    Micros,
    Millis,
    Seconds,
    /// A speed ratio (SDP B&B time / structured time).
    Ratio,
}

impl Unit {
    fn of(self, d: Duration) -> f64 {
        match self {
            Unit::Micros => d.as_secs_f64() * 1e6,
            Unit::Millis => d.as_secs_f64() * 1e3,
            Unit::Seconds | Unit::Ratio => d.as_secs_f64(),
        }
    }

    fn suffix(self) -> &'static str {
        match self {
            Unit::Micros => "µs",
            Unit::Millis => "ms",
            Unit::Seconds => "s",
            Unit::Ratio => "×",
        }
    }
}

/// A target: time rows must stay at or below it, ratio rows reach at least it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub value: f64,
    pub at_least: bool,
}

impl Target {
    fn met_by(&self, figure: f64) -> bool {
        if self.at_least { figure >= self.value } else { figure <= self.value }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct BenchRow {
    pub name: String,
    pub unit: Unit,
    /// Median, in `unit`.
    pub median: f64,
    /// 90th percentile (nearest rank), in `unit`; for ratios the ratio of the medians again.
    pub p90: f64,
    pub runs: usize,
    /// Search nodes of one run (SDP rows: branch-and-bound nodes).
    pub nodes: Option<u64>,
    pub proved: Option<bool>,
    pub target: Option<Target>,
    /// `target` met by `median`.
    pub met: Option<bool>,
    /// Extra information (SDP relaxations solved, agreement with the structured planner).
    pub note: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct BenchTable {
    pub cpu: String,
    pub cores: usize,
    pub quick: bool,
    pub optimised: bool,
    pub rows: Vec<BenchRow>,
}

/// Timings of repeated runs of `f`, plus the last result.
fn measure<T>(runs: usize, mut f: impl FnMut() -> Result<T, BenchError>) -> Result<(Vec<Duration>, T), BenchError> {
    let mut times = Vec::with_capacity(runs);
    let mut last = None;
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        let out = f()?;
        times.push(t.elapsed());
        last = Some(out);
    }
    times.sort();
    Ok((times, last.expect("at least one run")))
}

fn median(sorted: &[Duration]) -> Duration {
    sorted[(sorted.len() - 1) / 2]
}

fn p90(sorted: &[Duration]) -> Duration {
    sorted[(sorted.len() * 9).div_ceil(10).max(1) - 1]
}

/// Row builder for timed rows.
fn timed_row(name: String, unit: Unit, times: &[Duration], nodes: u64, proved: bool, target: Option<f64>, note: String) -> BenchRow {
    let m = unit.of(median(times));
    let target = target.map(|value| Target { value, at_least: false });
    BenchRow {
        name,
        unit,
        median: m,
        p90: unit.of(p90(times)),
        runs: times.len(),
        nodes: Some(nodes),
        proved: Some(proved),
        met: target.map(|t| t.met_by(m)),
        target,
        note,
    }
}

fn ratio_row(name: String, slow: Duration, fast: Duration, target: Option<f64>, note: String) -> BenchRow {
    let r = slow.as_secs_f64() / fast.as_secs_f64().max(1e-9);
    let target = target.map(|value| Target { value, at_least: true });
    BenchRow { name, unit: Unit::Ratio, median: r, p90: r, runs: 1, nodes: None, proved: None, met: target.map(|t| t.met_by(r)), target, note }
}

struct Sizes {
    paper_runs: usize,
    generated_runs: usize,
    generated_robots: &'static [usize],
    /// (N, robots losing OHO, target in ms) of the swarm-scale rows.
    swarm: &'static [(usize, usize, Option<f64>)],
    swarm_runs: usize,
    misdp_runs: usize,
    misdp: &'static [(usize, usize)],
    sdp_runs: usize,
    /// How many of the paper decisions that need a reconfiguration the SDP B&B solves.
    sdp_paper_decisions: usize,
    sdp_misdp_budgets: &'static [usize],
}

const FULL: Sizes = Sizes {
    paper_runs: 201,
    generated_runs: 11,
    generated_robots: &[9, 16, 32, 64, 100],
    swarm: &[(120, 4, None), (1000, 10, Some(1000.0))],
    swarm_runs: 3,
    misdp_runs: 11,
    misdp: &[(9, 1), (9, 2), (9, 3), (50, 1), (50, 2), (50, 3)],
    sdp_runs: 3,
    sdp_paper_decisions: usize::MAX,
    sdp_misdp_budgets: &[1, 2],
};

const QUICK: Sizes = Sizes {
    paper_runs: 11,
    generated_runs: 3,
    generated_robots: &[9, 16, 100],
    swarm: &[(120, 4, None)],
    swarm_runs: 1,
    misdp_runs: 3,
    misdp: &[(9, 1), (9, 2), (50, 1), (50, 2), (50, 3)],
    sdp_runs: 1,
    sdp_paper_decisions: 1,
    sdp_misdp_budgets: &[1],
};

/// Runs the benchmark (`quick`: fewer repetitions and sizes, for CI) and returns its table.
pub fn run_planner_benchmark(quick: bool) -> Result<BenchTable, BenchError> {
    let sizes = if quick { &QUICK } else { &FULL };
    let mut rows = Vec::new();
    let (model, decisions) = paper_fault_instances()?;
    let exact_medians = paper_rows(&model, &decisions, sizes, &mut rows)?;
    generated_rows(sizes, &mut rows)?;
    swarm_rows(sizes, &mut rows)?;
    let misdp_medians = misdp_rows(sizes, &mut rows)?;
    sdp_paper_rows(&model, &decisions, &exact_medians, sizes, &mut rows)?;
    sdp_misdp_rows(&misdp_medians, sizes, &mut rows)?;
    let (cpu, cores) = machine();
    Ok(BenchTable { cpu, cores, quick, optimised: !cfg!(debug_assertions), rows })
}

/// Exact decisions on the paper scenario; returns each decision's median.
fn paper_rows(model: &TeamModel, decisions: &[PaperDecision], sizes: &Sizes, rows: &mut Vec<BenchRow>) -> Result<Vec<Duration>, BenchError> {
    let mut medians = Vec::new();
    for d in decisions {
        let (_, robot, sensor) = d.event;
        let req = PlanRequest { faulty_robot: Some(robot), ..PlanRequest::new(model, &d.resources, &d.graph_before) };
        let (times, out) = measure(sizes.paper_runs, || Ok(plan(&req, &Policy::Exact)?))?;
        let note = format!("{} lost OHO, +{} edges", d.losing_oho.len(), out.added.len());
        let name = format!("paper failure {} (robot {} sensor {}): exact", d.failure, robot + 1, sensor + 1);
        rows.push(timed_row(name, Unit::Micros, &times, out.nodes, out.proved_optimal, Some(1000.0), note));
        medians.push(median(&times));
    }
    Ok(medians)
}

fn generated(robots: usize, losing: usize) -> Result<Instance, BenchError> {
    Ok(generated_instance(robots, losing, INSTANCE_SEED)?)
}

/// The exact policy on generated teams with 1–3 robots losing OHO at once.
fn generated_rows(sizes: &Sizes, rows: &mut Vec<BenchRow>) -> Result<(), BenchError> {
    for &robots in sizes.generated_robots {
        for losing in 1..=3 {
            let inst = generated(robots, losing)?;
            let req = PlanRequest { faulty_robot: Some(inst.faulty_robot), ..PlanRequest::new(&inst.model, &inst.resources, &inst.graph) };
            let (times, out) = measure(sizes.generated_runs, || Ok(plan(&req, &Policy::Exact)?))?;
            let target = (robots == 100 && losing == 3).then_some(100.0);
            let note = format!("{} edges, +{} added", inst.graph.edge_count(), out.added.len());
            rows.push(timed_row(format!("N={robots}, {losing} losing OHO: exact"), Unit::Millis, &times, out.nodes, out.proved_optimal, target, note));
        }
    }
    Ok(())
}

/// The exact policy on swarm-scale teams, with `SWARM_NODE_LIMIT`.
fn swarm_rows(sizes: &Sizes, rows: &mut Vec<BenchRow>) -> Result<(), BenchError> {
    for &(robots, losing, target) in sizes.swarm {
        let inst = generated(robots, losing)?;
        let req = PlanRequest { faulty_robot: Some(inst.faulty_robot), node_limit: Some(SWARM_NODE_LIMIT), ..PlanRequest::new(&inst.model, &inst.resources, &inst.graph) };
        let (times, out) = measure(sizes.swarm_runs, || Ok(plan(&req, &Policy::Exact)?))?;
        let gap = if out.proved_optimal { String::new() } else { format!(", node limit {SWARM_NODE_LIMIT}: gap {:.3} of J = {:.3}", out.gap, out.objective.unwrap_or(f64::NAN)) };
        let note = format!("{} edges, +{} added{gap}", inst.graph.edge_count(), out.added.len());
        rows.push(timed_row(format!("N={robots}, {losing} losing OHO: exact"), Unit::Millis, &times, out.nodes, out.proved_optimal, target, note));
    }
    Ok(())
}

/// The MISDP instance of size `robots`: the generated team with one robot losing OHO.
fn misdp_instance(robots: usize) -> Result<Instance, BenchError> {
    generated(robots, 1)
}

/// One structured MISDP measurement: (N, e), median time, optimal J.
type MisdpMedian = ((usize, usize), Duration, Option<f64>);

/// `solve_misdp` for each (N, e); returns each row's (N, e), median and J.
fn misdp_rows(sizes: &Sizes, rows: &mut Vec<BenchRow>) -> Result<Vec<MisdpMedian>, BenchError> {
    let mut out = Vec::new();
    for &(robots, budget) in sizes.misdp {
        let inst = misdp_instance(robots)?;
        let (times, res) = measure(sizes.misdp_runs, || Ok(solve_misdp(&inst.model, &inst.resources, &inst.graph, budget)))?;
        let target = match (robots, budget) {
            (50, 2) => Some(100.0),
            (50, 3) => Some(10.0),
            _ => None,
        };
        let note = match res.objective {
            Some(j) => format!("J = {j:.6}"),
            None => "infeasible".into(),
        };
        rows.push(timed_row(format!("misdp e={budget}, N={robots}"), Unit::Millis, &times, res.nodes, res.proved_optimal, target, note));
        out.push(((robots, budget), median(&times), res.objective));
    }
    Ok(out)
}

/// Agreement of two optima at 1e-6 relative (the SDP solver's accuracy is ≈1e-8).
fn agreement(sdp: Option<f64>, structured: Option<f64>) -> &'static str {
    match (sdp, structured) {
        (Some(a), Some(b)) if (a - b).abs() <= 1e-6 * b.abs() => "same J",
        (None, None) => "both infeasible",
        _ => "J DIFFERS",
    }
}

/// The SDP B&B playing the exact policy on the paper decisions that need a reconfiguration.
fn sdp_paper_rows(model: &TeamModel, decisions: &[PaperDecision], exact: &[Duration], sizes: &Sizes, rows: &mut Vec<BenchRow>) -> Result<(), BenchError> {
    let opts = SdpBnbOptions::default();
    let needing = decisions.iter().zip(exact).filter(|(d, _)| !d.losing_oho.is_empty()).take(sizes.sdp_paper_decisions);
    for (d, &exact_median) in needing {
        let (times, out) = measure(sizes.sdp_runs, || Ok(plan_by_sdp_branch_and_bound(model, &d.resources, &d.graph_before, SDP_MAX_CHANGES, &opts)?))?;
        let sdp_j = out.last.as_ref().and_then(|o| o.objective);
        let structured_j = model.objective(&d.graph_after, &d.resources);
        let note = format!("{} relaxations, {} changes, {}", out.relaxations, out.changes.map_or("-".into(), |c| c.to_string()), agreement(sdp_j, structured_j));
        rows.push(timed_row(format!("paper failure {}: SDP B&B (exact policy)", d.failure), Unit::Seconds, &times, out.nodes, out.proved_optimal, None, note));
        rows.push(ratio_row(format!("paper failure {}: SDP B&B / exact", d.failure), median(&times), exact_median, Some(1000.0), String::new()));
    }
    Ok(())
}

/// The SDP B&B on the N = 9 MISDP instances, against `solve_misdp`'s medians.
fn sdp_misdp_rows(structured: &[MisdpMedian], sizes: &Sizes, rows: &mut Vec<BenchRow>) -> Result<(), BenchError> {
    let opts = SdpBnbOptions::default();
    let inst = misdp_instance(9)?;
    for &budget in sizes.sdp_misdp_budgets {
        let (times, out) = measure(sizes.sdp_runs, || Ok(solve_misdp_by_sdp_branch_and_bound(&inst.model, &inst.resources, &inst.graph, budget, &opts)?))?;
        let reference = structured.iter().find(|(key, ..)| *key == (9, budget));
        let note = format!("{} relaxations, {}", out.relaxations, agreement(out.objective, reference.and_then(|r| r.2)));
        rows.push(timed_row(format!("misdp e={budget}, N=9: SDP B&B"), Unit::Seconds, &times, out.nodes, out.proved_optimal, None, note));
        if let Some(&(_, fast, _)) = reference {
            rows.push(ratio_row(format!("misdp e={budget}, N=9: SDP B&B / structured"), median(&times), fast, None, String::new()));
        }
    }
    Ok(())
}

/// CPU model (first "model name" in /proc/cpuinfo) and the available parallelism.
fn machine() -> (String, usize) {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split_once(':')).map(|(_, v)| v.trim().to_string()))
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    (cpu, cores)
}

impl fmt::Display for BenchTable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "resmon planner benchmark ({}, {} build)", if self.quick { "quick" } else { "full" }, if self.optimised { "optimised" } else { "debug" })?;
        writeln!(f, "CPU: {} ({} cores available); one thread, OpenBLAS limited to 1 thread", self.cpu, self.cores)?;
        writeln!(f, "{:<52} {:>12} {:>12} {:>5} {:>9} {:>6} {:>11} {:>4}  note", "row", "median", "p90", "runs", "nodes", "proved", "target", "met")?;
        for r in &self.rows {
            let s = r.unit.suffix();
            let target = r.target.map_or("-".into(), |t| format!("{}{}{s}", if t.at_least { "≥" } else { "≤" }, fmt_figure(t.value)));
            writeln!(
                f,
                "{:<52} {:>12} {:>12} {:>5} {:>9} {:>6} {:>11} {:>4}  {}",
                r.name,
                format!("{}{s}", fmt_figure(r.median)),
                format!("{}{s}", fmt_figure(r.p90)),
                r.runs,
                r.nodes.map_or("-".into(), |n| n.to_string()),
                r.proved.map_or("-", |p| if p { "yes" } else { "NO" }),
                target,
                r.met.map_or("-", |m| if m { "yes" } else { "no" }),
                r.note
            )?;
        }
        Ok(())
    }
}

/// Three significant digits, without exponent for the usual ranges.
fn fmt_figure(v: f64) -> String {
    if !v.is_finite() {
        return v.to_string();
    }
    let a = v.abs();
    if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_use_nearest_rank() {
        let times: Vec<Duration> = (1..=10).map(Duration::from_millis).collect();
        assert_eq!(median(&times), Duration::from_millis(5));
        assert_eq!(p90(&times), Duration::from_millis(9));
        assert_eq!(p90(&times[..1]), Duration::from_millis(1));
    }

    #[test]
    fn targets_compare_in_their_direction() {
        assert!(Target { value: 1.0, at_least: false }.met_by(0.5));
        assert!(!Target { value: 1.0, at_least: false }.met_by(1.5));
        assert!(Target { value: 1000.0, at_least: true }.met_by(2000.0));
    }
}
