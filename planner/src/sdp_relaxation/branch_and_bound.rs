//! Best-first branch and bound over the SDP relaxation.

use super::relaxation::{MisdpData, RelaxationOutcome};
use super::{SdpBnbError, SdpBnbOptions, SdpBnbOutcome};
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::time::{Duration, Instant};
use team_model::{Graph, SensorSet, TeamModel};

/// An open node: its pair fixings and the bound it inherited from its parent.
struct Node {
    bound: f64,
    depth: usize,
    fixed: Vec<Option<bool>>,
}

impl PartialEq for Node {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Node {}
impl PartialOrd for Node {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Node {
    /// Max-heap order: the smallest bound first, deeper nodes first among equal bounds.
    fn cmp(&self, other: &Self) -> Ordering {
        other.bound.total_cmp(&self.bound).then(self.depth.cmp(&other.depth))
    }
}

struct Search<'a> {
    data: MisdpData<'a>,
    opts: &'a SdpBnbOptions,
    started: Instant,
    incumbent: Option<(f64, Graph)>,
    nodes: u64,
    relaxations: u64,
    solver_failures: u64,
}

impl Search<'_> {
    /// A bound that cannot beat the incumbent by more than the relative gap.
    fn prunable(&self, bound: f64) -> bool {
        match &self.incumbent {
            Some((best, _)) => bound >= best - self.opts.rel_gap * best.abs(),
            None => false,
        }
    }

    fn offer(&mut self, g: Graph) {
        if let Some(j) = self.data.evaluate(&g)
            && self.incumbent.as_ref().is_none_or(|(best, _)| j < *best)
        {
            self.incumbent = Some((j, g));
        }
    }

    fn time_left(&self) -> Option<Duration> {
        self.opts.time_limit.map(|t| t.saturating_sub(self.started.elapsed()))
    }

    fn out_of_limits(&self) -> bool {
        self.nodes >= self.opts.max_nodes || self.time_left().is_some_and(|t| t.is_zero())
    }

    /// Processes one node; returns its children.
    fn process(&mut self, node: Node) -> Result<Vec<Node>, SdpBnbError> {
        self.nodes += 1;
        let remaining = self.data.budget as i64 - self.data.fixed_changes(&node.fixed) as i64;
        if remaining < 0 {
            return Ok(vec![]);
        }
        // A leaf (every pair fixed, or no budget left so every free pair keeps its Ā value) has a
        // single binary completion: evaluate it exactly instead of solving an SDP.
        if remaining == 0 || node.fixed.iter().all(Option::is_some) {
            let g = self.data.graph_with(&node.fixed, |e| self.data.was_edge(e));
            self.offer(g);
            return Ok(vec![]);
        }
        if self.data.node_is_infeasible(&node.fixed) {
            return Ok(vec![]);
        }
        self.relaxations += 1;
        let (bound, branch_on) = match self.data.solve(&node.fixed, self.time_left())? {
            RelaxationOutcome::Infeasible => return Ok(vec![]),
            RelaxationOutcome::Failed(_) => {
                // No usable bound: split on the first free pair, keeping the parent's bound.
                self.solver_failures += 1;
                (node.bound, node.fixed.iter().position(Option::is_none))
            }
            RelaxationOutcome::Solved { bound, p, .. } => {
                for g in self.roundings(&node.fixed, &p, remaining as usize) {
                    self.offer(g);
                }
                (bound.max(node.bound), most_fractional(&node.fixed, &p))
            }
        };
        if self.prunable(bound) {
            return Ok(vec![]);
        }
        let Some(e) = branch_on else { return Ok(vec![]) };
        Ok([false, true]
            .into_iter()
            .map(|v| {
                let mut fixed = node.fixed.clone();
                fixed[e] = Some(v);
                Node { bound, depth: node.depth + 1, fixed }
            })
            .collect())
    }

    /// Binary graphs from a relaxed p: thresholding at ½, and the "top-budget" graphs that apply
    /// the k largest moves |p_e − a_e| among free pairs, k = 1 … remaining budget.
    fn roundings(&self, fixed: &[Option<bool>], p: &[f64], remaining: usize) -> Vec<Graph> {
        let mut graphs = vec![self.data.graph_with(fixed, |e| p[e] >= 0.5)];
        let mut moves: Vec<usize> = (0..p.len()).filter(|&e| fixed[e].is_none()).collect();
        let pull = |e: usize| (p[e] - if self.data.was_edge(e) { 1.0 } else { 0.0 }).abs();
        moves.sort_by(|&a, &b| pull(b).total_cmp(&pull(a)));
        for k in 1..=remaining.min(moves.len()) {
            let chosen = &moves[..k];
            graphs.push(self.data.graph_with(fixed, |e| self.data.was_edge(e) != chosen.contains(&e)));
        }
        graphs
    }
}

/// The free pair whose relaxed value is closest to ½.
fn most_fractional(fixed: &[Option<bool>], p: &[f64]) -> Option<usize> {
    (0..p.len()).filter(|&e| fixed[e].is_none()).min_by(|&a, &b| (p[a] - 0.5).abs().total_cmp(&(p[b] - 0.5).abs()))
}

/// Solves the MISDP (eqs. MISDP_obj–topology_near) on Γ, previous graph Ā and change budget e by
/// SDP-relaxation branch and bound.
pub fn solve_misdp_by_sdp_branch_and_bound(
    model: &TeamModel,
    gamma: &[SensorSet],
    previous: &Graph,
    budget: usize,
    opts: &SdpBnbOptions,
) -> Result<SdpBnbOutcome, SdpBnbError> {
    if !(opts.rel_gap.is_finite() && (0.0..1.0).contains(&opts.rel_gap)) {
        return Err(SdpBnbError::BadGap(opts.rel_gap));
    }
    let data = MisdpData::new(model, gamma, previous, budget)?;
    let root = Node { bound: f64::NEG_INFINITY, depth: 0, fixed: vec![None; data.pairs.len()] };
    let mut search = Search { data, opts, started: Instant::now(), incumbent: None, nodes: 0, relaxations: 0, solver_failures: 0 };
    let mut queue = BinaryHeap::from([root]);
    while let Some(node) = queue.pop() {
        if search.prunable(node.bound) {
            continue;
        }
        if search.out_of_limits() {
            queue.push(node);
            break;
        }
        queue.extend(search.process(node)?);
    }
    queue.retain(|n| !search.prunable(n.bound));
    let proved_optimal = queue.is_empty();
    let best = search.incumbent.as_ref().map(|(j, _)| *j);
    let open_bound = queue.iter().map(|n| n.bound).fold(f64::INFINITY, f64::min);
    Ok(SdpBnbOutcome {
        lower_bound: open_bound.min(best.unwrap_or(f64::INFINITY)),
        objective: best,
        graph: search.incumbent.map(|(_, g)| g),
        proved_optimal,
        nodes: search.nodes,
        relaxations: search.relaxations,
        solver_failures: search.solver_failures,
        solve_time: search.started.elapsed(),
    })
}

/// The exact policy run with the generic method: the fewest changes c ≤ `max_changes` that restore
/// team OHO (c = 0 when Ā already is), then the least J among graphs with c changes, found by
/// solving the MISDP with budget c = 1, 2, … until it is feasible.
#[derive(Debug, Clone, PartialEq)]
pub struct SdpPlanOutcome {
    /// The budget of the first feasible MISDP (`None`: none within `max_changes`, or a limit hit).
    pub changes: Option<usize>,
    /// The MISDP solve with that budget (the last one tried when none was feasible).
    pub last: Option<SdpBnbOutcome>,
    /// Totals over every MISDP solved.
    pub nodes: u64,
    pub relaxations: u64,
    pub solve_time: Duration,
    /// Every solve finished its search.
    pub proved_optimal: bool,
}

pub fn plan_by_sdp_branch_and_bound(
    model: &TeamModel,
    gamma: &[SensorSet],
    previous: &Graph,
    max_changes: usize,
    opts: &SdpBnbOptions,
) -> Result<SdpPlanOutcome, SdpBnbError> {
    let started = Instant::now();
    let mut plan = SdpPlanOutcome { changes: None, last: None, nodes: 0, relaxations: 0, solve_time: Duration::ZERO, proved_optimal: true };
    if gamma.len() != previous.n() {
        return Err(SdpBnbError::RobotCount { gamma: gamma.len(), graph: previous.n() });
    }
    if previous.is_connected() && model.team_oho(previous, gamma) {
        plan.changes = Some(0);
        plan.solve_time = started.elapsed();
        return Ok(plan);
    }
    for budget in 1..=max_changes {
        let out = solve_misdp_by_sdp_branch_and_bound(model, gamma, previous, budget, opts)?;
        plan.nodes += out.nodes;
        plan.relaxations += out.relaxations;
        plan.proved_optimal &= out.proved_optimal;
        let found = out.graph.is_some();
        let proved = out.proved_optimal;
        plan.last = Some(out);
        if found {
            plan.changes = Some(budget);
            break;
        }
        if !proved {
            break;
        }
    }
    plan.solve_time = started.elapsed();
    Ok(plan)
}
