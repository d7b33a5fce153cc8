//! The paper's comparison strategies. Each adds exactly one edge per triggering fault, even when
//! that does not restore OHO (that is the point of the baselines). With the paper's trigger,
//! `BaselineTrigger::EveryFault`, every fault report triggers it ("upon occurrence of a fault"),
//! and a team change (a robot lost or back, no fault named) only when it breaks OHO; with
//! `OhoLost` only a fault that breaks team OHO does. They ignore connectivity (a node loss that
//! only disconnects the team leaves them idle) and infeasibility is reported, as for every
//! policy, when the alive team is not collectively observable.
//!
//! - greedy: the faulty robot (the request's `faulty_robot` when alive, otherwise the first robot
//!   that lost OHO) connects to the non-neighbour with the largest trace of its one-hop Gramian
//!   trace(O_j) in the previous graph (ties: smallest index).
//! - random: one edge between two distinct non-adjacent alive robots, chosen uniformly among
//!   all such pairs (listed in ascending order) with a ChaCha8 generator seeded by `seed`.

use super::{BaselineTrigger, Decision, PlanRequest, Prepared};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn with_edge(prep: &Prepared, edge: Option<(usize, usize)>) -> Option<Decision> {
    let (u, v) = edge?;
    let mut g = prep.base.clone();
    g.add_edge(u, v);
    Some(Decision::reconfigured(g, true, 1, 0.0))
}

/// The robot whose fault triggers the baseline, or `None` when `trigger` says to keep the graph.
fn triggering_robot(req: &PlanRequest, prep: &Prepared, trigger: BaselineTrigger) -> Option<usize> {
    let faulty = req.faulty_robot.filter(|&f| prep.is_alive(f));
    match (trigger, prep.lost.first()) {
        (_, Some(&first_lost)) => Some(faulty.unwrap_or(first_lost)),
        (BaselineTrigger::EveryFault, None) => faulty,
        (BaselineTrigger::OhoLost, None) => None,
    }
}

pub(crate) fn greedy(req: &PlanRequest, prep: &Prepared, trigger: BaselineTrigger) -> Decision {
    if !prep.collectively_observable {
        return Decision::infeasible(prep, true, 0, 0.0);
    }
    let Some(faulty) = triggering_robot(req, prep, trigger) else {
        return Decision::keep(prep, req.previous);
    };
    let partner = prep
        .alive
        .iter()
        .filter(|&j| j != faulty && !prep.base.has_edge(faulty, j))
        .map(|j| (req.model.one_hop_gramian(&prep.base, req.resources, j).trace(), j))
        .fold(None::<(f64, usize)>, |best, (t, j)| match best {
            Some((bt, _)) if bt >= t => best,
            _ => Some((t, j)),
        });
    with_edge(prep, partner.map(|(_, j)| (faulty.min(j), faulty.max(j)))).unwrap_or_else(|| Decision::keep(prep, req.previous))
}

pub(crate) fn random(req: &PlanRequest, prep: &Prepared, seed: u64, trigger: BaselineTrigger) -> Decision {
    if !prep.collectively_observable {
        return Decision::infeasible(prep, true, 0, 0.0);
    }
    if triggering_robot(req, prep, trigger).is_none() {
        return Decision::keep(prep, req.previous);
    }
    let pairs = prep.non_edges();
    if pairs.is_empty() {
        return Decision::keep(prep, req.previous);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pick = pairs[rng.gen_range(0..pairs.len())];
    with_edge(prep, Some(pick)).unwrap_or_else(|| Decision::keep(prep, req.previous))
}
