//! Reference solver: enumerate every set of at most e pair changes (additions and removals) from Ā
//! and evaluate each graph exactly. Only for small instances (C(N(N−1)/2, ≤e) graphs).

use super::relaxation::MisdpData;
use super::SdpBnbError;
use team_model::{Graph, SensorSet, TeamModel};

/// The exact MISDP optimum by enumeration.
#[derive(Debug, Clone, PartialEq)]
pub struct EnumerationOutcome {
    /// The feasible graph with the least J (the first found among equals).
    pub graph: Option<Graph>,
    pub objective: Option<f64>,
    /// Least J among feasible graphs other than `graph` (to tell whether the optimum is unique).
    pub runner_up: Option<f64>,
    /// Graphs evaluated.
    pub candidates: u64,
}

pub fn enumerate_misdp(model: &TeamModel, gamma: &[SensorSet], previous: &Graph, budget: usize) -> Result<EnumerationOutcome, SdpBnbError> {
    let data = MisdpData::new(model, gamma, previous, budget)?;
    let mut out = EnumerationOutcome { graph: None, objective: None, runner_up: None, candidates: 0 };
    let mut chosen = Vec::with_capacity(budget);
    visit(&data, 0, &mut chosen, &mut out);
    Ok(out)
}

/// Depth-first over change sets in lexicographic order: `chosen` holds the toggled pairs so far.
fn visit(data: &MisdpData, from: usize, chosen: &mut Vec<usize>, out: &mut EnumerationOutcome) {
    let g = data.graph_with(&vec![None; data.pairs.len()], |e| data.was_edge(e) != chosen.contains(&e));
    out.candidates += 1;
    if let Some(j) = data.evaluate(&g) {
        match out.objective {
            Some(best) if j >= best => out.runner_up = Some(out.runner_up.map_or(j, |r| r.min(j))),
            _ => {
                out.runner_up = out.objective;
                out.objective = Some(j);
                out.graph = Some(g);
            }
        }
    }
    if chosen.len() == data.budget {
        return;
    }
    for e in from..data.pairs.len() {
        chosen.push(e);
        visit(data, e + 1, chosen, out);
        chosen.pop();
    }
}
