//! Fault-tolerance studies of the paper's Figs. 8 and 9: how many resource faults in a row each
//! reconfiguration policy tolerates, against the collective-observability bound.
//!
//! Semantics (one fault sequence, one policy):
//! - A fault sequence removes every resource (robot i, sensor k) of the start Γ exactly once, in a
//!   random order (`random_fault_sequence`).
//! - After each fault the policy reacts: `planner::plan` with the current Γ, the current graph
//!   and `faulty_robot` = the robot that lost the sensor (greedy connects that robot). The graph
//!   the policy returns carries over to the next fault of the same sequence; Γ only shrinks.
//! - `tolerated` counts faults from the start of the sequence: fault t counts when, after the
//!   policy's reaction, every robot is OHO (judged by `TeamModel::team_oho`, not by the planner's
//!   own flags) and the planner did not report `Infeasible`. Counting stops at the first fault that
//!   fails this (the policy is not consulted afterwards). Connectivity is not part of the count:
//!   the paper's criterion is observability of every (A_e, H_N̄(i)), and the one-edge baselines
//!   ignore connectivity.
//! - The collective bound counts the faults after each of which the team is still collectively
//!   observable (every robot's sensors stacked). Collective observability only gets lost as
//!   resources go, so this is the length of a prefix, and no policy can exceed it: every policy
//!   reports `Infeasible` once the team is not collectively observable. The exact and the paper
//!   policy restore OHO whenever the team is collectively observable, so they reach the bound;
//!   the baselines add one edge per fault and may stop earlier.
//! - Start graph: the exact policy first makes the start graph team-OHO (`team_oho_start`); this
//!   decision is not a fault and is not counted. For the paper scenario's Γ and graph it keeps the
//!   graph (they are team-OHO already); for the density study's random Γ it usually adds edges.
//!
//! Density study (Fig. 9): for a requested mean of d resources per robot, the start Γ has
//! `round(d·N)` resources (the nearest achievable mean, `resource_total`) and is drawn uniformly
//! among the Γ with that many resources in which every robot carries at least one sensor and the
//! team is collectively observable (`random_resources`, by rejection). The "at least one sensor
//! per robot" choice follows the paper's Fig. 5(a), where every robot carries a sensor; it limits
//! the densities to 1..=r (r sensor types).
//!
//! Determinism: every random draw comes from a ChaCha8 generator seeded by `derive_seed` from the
//! study seed and the draw's purpose and indices, so sequence s of a study does not depend on how
//! many sequences are run. The random policy gets a fresh seed for every decision, derived from
//! the study seed, the sequence and the fault index (a fixed seed per sequence would repeat the
//! same pick index whenever the number of non-edges repeats).

use crate::{plan, BaselineTrigger, PlanError, PlanRequest, PlanStatus, Policy};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt;
use std::str::FromStr;
use std::time::Duration;
use team_model::sensors::set_members;
use team_model::{Graph, SensorSet, TeamModel};
use thiserror::Error;

/// The policies the studies compare, in the order they are reported. `Greedy` and `Random` act
/// upon every fault, as the paper's baselines do; the `OhoLost` variants only upon a fault that
/// breaks team OHO (`BaselineTrigger`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StudyPolicy {
    Exact,
    Paper,
    Greedy,
    Random,
    GreedyOhoLost,
    RandomOhoLost,
}

impl StudyPolicy {
    /// The paper's four strategies (Figs. 8 and 9), the default of the studies.
    pub const PAPER: [StudyPolicy; 4] = [StudyPolicy::Exact, StudyPolicy::Paper, StudyPolicy::Greedy, StudyPolicy::Random];
    pub const ALL: [StudyPolicy; 6] =
        [StudyPolicy::Exact, StudyPolicy::Paper, StudyPolicy::Greedy, StudyPolicy::Random, StudyPolicy::GreedyOhoLost, StudyPolicy::RandomOhoLost];

    pub fn name(&self) -> &'static str {
        match self {
            StudyPolicy::Exact => "exact",
            StudyPolicy::Paper => "paper",
            StudyPolicy::Greedy => "greedy",
            StudyPolicy::Random => "random",
            StudyPolicy::GreedyOhoLost => "greedy:oho-lost",
            StudyPolicy::RandomOhoLost => "random:oho-lost",
        }
    }

    /// The planner policy of one decision; `random_seed` is used by the random baselines only.
    pub fn planner_policy(&self, random_seed: u64) -> Policy {
        match self {
            StudyPolicy::Exact => Policy::Exact,
            StudyPolicy::Paper => Policy::Paper { epsilon: None },
            StudyPolicy::Greedy => Policy::Greedy { trigger: BaselineTrigger::EveryFault },
            StudyPolicy::Random => Policy::Random { seed: random_seed, trigger: BaselineTrigger::EveryFault },
            StudyPolicy::GreedyOhoLost => Policy::Greedy { trigger: BaselineTrigger::OhoLost },
            StudyPolicy::RandomOhoLost => Policy::Random { seed: random_seed, trigger: BaselineTrigger::OhoLost },
        }
    }
}

impl fmt::Display for StudyPolicy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[derive(Debug, Error, PartialEq)]
#[error("unknown study policy `{0}`: expected exact, paper, greedy, random, greedy:oho-lost or random:oho-lost")]
pub struct StudyPolicyParseError(pub String);

impl FromStr for StudyPolicy {
    type Err = StudyPolicyParseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let name = s.trim().to_ascii_lowercase();
        StudyPolicy::ALL.into_iter().find(|p| p.name() == name).ok_or_else(|| StudyPolicyParseError(s.to_string()))
    }
}

/// One resource fault: `sensor` of `robot` (both 0-based) fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Fault {
    pub robot: usize,
    pub sensor: usize,
}

#[derive(Debug, Error, PartialEq)]
pub enum StudyError {
    #[error("{0} must be at least 1")]
    ZeroCount(&'static str),
    #[error("no policy to study")]
    NoPolicies,
    #[error("policy {0} is listed twice")]
    DuplicatePolicy(&'static str),
    #[error("the team has no robots")]
    NoRobots,
    #[error("the start resources have {resources} rows, the graph has {robots} robots")]
    SizeMismatch { resources: usize, robots: usize },
    #[error("the start resources are not collectively observable, so no fault can be tolerated")]
    NotCollectivelyObservable,
    #[error("fault {fault} of the sequence removes sensor {sensor} of robot {robot}, which that robot no longer has")]
    MissingResource { fault: usize, robot: usize, sensor: usize },
    #[error("density {0} is not a finite positive number")]
    BadDensity(f64),
    #[error(
        "density {density} means {total} resources for {robots} robots; with at least one and at most {sensors} sensors per robot the mean must be within 1..={sensors}"
    )]
    DensityOutOfRange { density: f64, total: usize, robots: usize, sensors: usize },
    #[error("no collectively observable resource distribution with {total} resources found in {attempts} random draws")]
    NoObservableResources { total: usize, attempts: usize },
    #[error("the exact planner could not make the start graph one-hop observable")]
    StartNotOho,
    #[error("{policy} policy, fault {fault}: {source}")]
    Plan { policy: &'static str, fault: usize, source: PlanError },
}

/// 64-bit finaliser of SplitMix64: a bijective mix with good avalanche.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed for one purpose of one study: the study seed mixed with the given words in order.
pub fn derive_seed(study_seed: u64, words: &[u64]) -> u64 {
    words.iter().fold(splitmix64(study_seed), |h, &w| splitmix64(h ^ splitmix64(w)))
}

/// What a seed is for (the first word given to `derive_seed`).
mod purpose {
    pub const TOLERANCE_FAULTS: u64 = 1;
    pub const DENSITY_RESOURCES: u64 = 2;
    pub const DENSITY_FAULTS: u64 = 3;
    pub const RANDOM_POLICY: u64 = 4;
}

/// Every resource of Γ as a fault, in ascending (robot, sensor) order.
pub fn resources_of(resources: &[SensorSet]) -> Vec<Fault> {
    resources.iter().enumerate().flat_map(|(robot, &set)| set_members(set).map(move |sensor| Fault { robot, sensor })).collect()
}

/// Every resource of Γ exactly once, in a uniformly random order.
pub fn random_fault_sequence(resources: &[SensorSet], rng: &mut impl Rng) -> Vec<Fault> {
    let mut faults = resources_of(resources);
    faults.shuffle(rng);
    faults
}

/// Removes the fault's resource from Γ; `false` (Γ unchanged) when the robot does not have it.
pub fn apply_fault(resources: &mut [SensorSet], fault: Fault) -> bool {
    let bit = 1u32.checked_shl(fault.sensor as u32).unwrap_or(0);
    match resources.get_mut(fault.robot) {
        Some(set) if *set & bit != 0 => {
            *set &= !bit;
            true
        }
        _ => false,
    }
}

/// Faults after each of which the team is still collectively observable (a prefix length).
pub fn collective_bound(model: &TeamModel, resources: &[SensorSet], faults: &[Fault]) -> usize {
    let mut gamma = resources.to_vec();
    faults.iter().take_while(|&&f| apply_fault(&mut gamma, f) && model.collectively_observable(&gamma)).count()
}

/// The start of every sequence: Γ and a team-OHO graph.
#[derive(Debug, Clone, PartialEq)]
pub struct Start {
    pub resources: Vec<SensorSet>,
    pub graph: Graph,
}

/// Γ with `graph` made team-OHO by the exact policy (no fault; `graph` itself when already OHO).
pub fn team_oho_start(model: &TeamModel, resources: &[SensorSet], graph: &Graph) -> Result<Start, StudyError> {
    if graph.n() == 0 {
        return Err(StudyError::NoRobots);
    }
    if resources.len() != graph.n() {
        return Err(StudyError::SizeMismatch { resources: resources.len(), robots: graph.n() });
    }
    if !model.collectively_observable(resources) {
        return Err(StudyError::NotCollectivelyObservable);
    }
    let outcome = plan(&PlanRequest::new(model, resources, graph), &Policy::Exact).map_err(|source| StudyError::Plan { policy: "exact", fault: 0, source })?;
    if outcome.status == PlanStatus::Infeasible || !model.team_oho(&outcome.graph, resources) {
        return Err(StudyError::StartNotOho);
    }
    Ok(Start { resources: resources.to_vec(), graph: outcome.graph })
}

/// One policy on one fault sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyRun {
    pub policy: StudyPolicy,
    pub tolerated: usize,
    /// Planner calls made (tolerated + 1 unless every fault was tolerated).
    pub decisions: usize,
    pub planning_time: Duration,
    pub slowest_decision: Duration,
}

/// Runs `policy` along `faults` from `start`; `random_seed(t)` seeds the random policy's decision
/// after fault t (0-based).
pub fn run_policy(model: &TeamModel, start: &Start, faults: &[Fault], policy: StudyPolicy, random_seed: impl Fn(usize) -> u64) -> Result<PolicyRun, StudyError> {
    let mut run = PolicyRun { policy, tolerated: 0, decisions: 0, planning_time: Duration::ZERO, slowest_decision: Duration::ZERO };
    let mut gamma = start.resources.clone();
    let mut graph = start.graph.clone();
    for (t, &fault) in faults.iter().enumerate() {
        if !apply_fault(&mut gamma, fault) {
            return Err(StudyError::MissingResource { fault: t + 1, robot: fault.robot + 1, sensor: fault.sensor + 1 });
        }
        let mut req = PlanRequest::new(model, &gamma, &graph);
        req.faulty_robot = Some(fault.robot);
        let outcome = plan(&req, &policy.planner_policy(random_seed(t))).map_err(|source| StudyError::Plan { policy: policy.name(), fault: t + 1, source })?;
        run.decisions += 1;
        run.planning_time += outcome.solve_time;
        run.slowest_decision = run.slowest_decision.max(outcome.solve_time);
        if outcome.status == PlanStatus::Infeasible || !model.team_oho(&outcome.graph, &gamma) {
            break;
        }
        graph = outcome.graph;
        run.tolerated += 1;
    }
    Ok(run)
}

/// Every policy and the collective bound on one fault sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceOutcome {
    pub collective_bound: usize,
    /// One run per studied policy, in the order given.
    pub runs: Vec<PolicyRun>,
}

impl SequenceOutcome {
    pub fn tolerated(&self, policy: StudyPolicy) -> Option<usize> {
        self.runs.iter().find(|r| r.policy == policy).map(|r| r.tolerated)
    }
}

/// Evaluates `policies` on `faults`; `random_key` identifies the sequence for the random
/// policy's seeds (see `derive_seed`).
pub fn evaluate_sequence(model: &TeamModel, start: &Start, faults: &[Fault], policies: &[StudyPolicy], study_seed: u64, random_key: &[u64]) -> Result<SequenceOutcome, StudyError> {
    let random_seed = |t: usize| {
        let mut words = vec![purpose::RANDOM_POLICY];
        words.extend_from_slice(random_key);
        words.push(t as u64);
        derive_seed(study_seed, &words)
    };
    let runs = policies.iter().map(|&p| run_policy(model, start, faults, p, random_seed)).collect::<Result<_, _>>()?;
    Ok(SequenceOutcome { collective_bound: collective_bound(model, &start.resources, faults), runs })
}

fn check_policies(policies: &[StudyPolicy]) -> Result<(), StudyError> {
    if policies.is_empty() {
        return Err(StudyError::NoPolicies);
    }
    match policies.iter().enumerate().find(|(i, p)| policies[..*i].contains(p)) {
        Some((_, p)) => Err(StudyError::DuplicatePolicy(p.name())),
        None => Ok(()),
    }
}

/// Where a study is; passed to the progress callback after each sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Sequences finished so far, over all densities.
    pub completed: usize,
    pub total: usize,
    /// 1-based index of the sequence just finished (within its density for the density study).
    pub sequence: usize,
    pub sequences: usize,
    /// The requested density (density study only).
    pub density: Option<f64>,
}

/// Fig. 8: `sequences` random fault sequences from one start.
#[derive(Debug, Clone, PartialEq)]
pub struct ToleranceConfig {
    pub sequences: usize,
    pub seed: u64,
    pub policies: Vec<StudyPolicy>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ToleranceRecord {
    /// 1-based.
    pub sequence: usize,
    pub faults: Vec<Fault>,
    pub outcome: SequenceOutcome,
}

/// The fault sequence `sequence` (0-based) of a tolerance study.
pub fn tolerance_fault_sequence(resources: &[SensorSet], study_seed: u64, sequence: usize) -> Vec<Fault> {
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(study_seed, &[purpose::TOLERANCE_FAULTS, sequence as u64]));
    random_fault_sequence(resources, &mut rng)
}

/// Runs the tolerance study from Γ and `graph` (made team-OHO first, see `team_oho_start`).
pub fn tolerance_study(model: &TeamModel, resources: &[SensorSet], graph: &Graph, config: &ToleranceConfig, progress: &mut dyn FnMut(Progress)) -> Result<Vec<ToleranceRecord>, StudyError> {
    if config.sequences == 0 {
        return Err(StudyError::ZeroCount("the number of sequences"));
    }
    check_policies(&config.policies)?;
    let start = team_oho_start(model, resources, graph)?;
    let mut records = Vec::with_capacity(config.sequences);
    for s in 0..config.sequences {
        let faults = tolerance_fault_sequence(&start.resources, config.seed, s);
        let outcome = evaluate_sequence(model, &start, &faults, &config.policies, config.seed, &[purpose::TOLERANCE_FAULTS, s as u64])?;
        records.push(ToleranceRecord { sequence: s + 1, faults, outcome });
        progress(Progress { completed: s + 1, total: config.sequences, sequence: s + 1, sequences: config.sequences, density: None });
    }
    Ok(records)
}

/// The paper's densities: 1.2, 1.6, …, 4.0 mean resources per robot.
pub fn paper_densities() -> Vec<f64> {
    // 1.2 + 0.4·i, rounded to remove the binary representation error of the sums.
    (0..8).map(|i| ((1.2 + 0.4 * i as f64) * 1e9).round() / 1e9).collect()
}

/// The number of resources closest to `density` per robot: round(density · robots), which must
/// allow at least one and at most `sensors` sensors per robot.
pub fn resource_total(density: f64, robots: usize, sensors: usize) -> Result<usize, StudyError> {
    if !(density.is_finite() && density > 0.0) {
        return Err(StudyError::BadDensity(density));
    }
    let total = (density * robots as f64).round();
    let total = if total > (robots * sensors) as f64 { usize::MAX } else { total as usize };
    if total < robots || total > robots * sensors {
        return Err(StudyError::DensityOutOfRange { density, total: total.min(robots * sensors + 1), robots, sensors });
    }
    Ok(total)
}

/// Draws this many Γ at most before giving up (at the paper's lowest density about 1 draw in 33
/// gives every robot a sensor, so a failure means the request is practically unsatisfiable).
pub const RESOURCE_DRAW_ATTEMPTS: usize = 100_000;

/// A Γ with exactly `total` resources, uniform among those in which every robot has at least one
/// sensor and the team is collectively observable (rejection sampling of uniform subsets of the
/// robots × sensors cells).
pub fn random_resources(model: &TeamModel, robots: usize, total: usize, rng: &mut impl Rng) -> Result<Vec<SensorSet>, StudyError> {
    let sensors = model.sensor_count();
    if robots == 0 {
        return Err(StudyError::NoRobots);
    }
    if total < robots || total > robots * sensors {
        let density = total as f64 / robots as f64;
        return Err(StudyError::DensityOutOfRange { density, total, robots, sensors });
    }
    let mut cells: Vec<usize> = (0..robots * sensors).collect();
    for _ in 0..RESOURCE_DRAW_ATTEMPTS {
        let (chosen, _) = cells.partial_shuffle(rng, total);
        let mut gamma = vec![0 as SensorSet; robots];
        for &c in chosen.iter() {
            gamma[c / sensors] |= 1 << (c % sensors);
        }
        if gamma.iter().all(|&g| g != 0) && model.collectively_observable(&gamma) {
            return Ok(gamma);
        }
    }
    Err(StudyError::NoObservableResources { total, attempts: RESOURCE_DRAW_ATTEMPTS })
}

/// Fig. 9: `per_density` random starts per density, one random fault sequence each.
#[derive(Debug, Clone, PartialEq)]
pub struct DensityConfig {
    pub densities: Vec<f64>,
    pub per_density: usize,
    pub seed: u64,
    pub policies: Vec<StudyPolicy>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DensityRecord {
    /// The requested mean resources per robot.
    pub density: f64,
    /// Index of `density` in the configuration.
    pub density_index: usize,
    /// resources / robots of the drawn Γ.
    pub realised_density: f64,
    /// 1-based within its density.
    pub sequence: usize,
    /// The drawn Γ and the exact policy's team-OHO graph for it.
    pub start: Start,
    pub faults: Vec<Fault>,
    pub outcome: SequenceOutcome,
}

/// Runs the density study on the given base graph (each start: a random Γ, then the base graph
/// made team-OHO for it).
pub fn density_study(model: &TeamModel, graph: &Graph, config: &DensityConfig, progress: &mut dyn FnMut(Progress)) -> Result<Vec<DensityRecord>, StudyError> {
    if config.per_density == 0 {
        return Err(StudyError::ZeroCount("the number of sequences per density"));
    }
    if config.densities.is_empty() {
        return Err(StudyError::ZeroCount("the number of densities"));
    }
    check_policies(&config.policies)?;
    let robots = graph.n();
    if robots == 0 {
        return Err(StudyError::NoRobots);
    }
    let totals = config.densities.iter().map(|&d| resource_total(d, robots, model.sensor_count())).collect::<Result<Vec<_>, _>>()?;
    let total_sequences = config.densities.len() * config.per_density;
    let mut records = Vec::with_capacity(total_sequences);
    for (di, (&density, &total)) in config.densities.iter().zip(&totals).enumerate() {
        for s in 0..config.per_density {
            let key = [di as u64, s as u64];
            let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, &[purpose::DENSITY_RESOURCES, key[0], key[1]]));
            let gamma = random_resources(model, robots, total, &mut rng)?;
            let start = team_oho_start(model, &gamma, graph)?;
            let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, &[purpose::DENSITY_FAULTS, key[0], key[1]]));
            let faults = random_fault_sequence(&start.resources, &mut rng);
            let outcome = evaluate_sequence(model, &start, &faults, &config.policies, config.seed, &[purpose::DENSITY_FAULTS, key[0], key[1]])?;
            records.push(DensityRecord { density, density_index: di, realised_density: total as f64 / robots as f64, sequence: s + 1, start, faults, outcome });
            progress(Progress { completed: records.len(), total: total_sequences, sequence: s + 1, sequences: config.per_density, density: Some(density) });
        }
    }
    Ok(records)
}

/// Mean, minimum and maximum of a list of counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CountStats {
    pub mean: f64,
    pub min: usize,
    pub max: usize,
}

impl CountStats {
    /// `None` for an empty list.
    pub fn of(values: impl IntoIterator<Item = usize>) -> Option<Self> {
        let values: Vec<usize> = values.into_iter().collect();
        let min = *values.iter().min()?;
        let max = *values.iter().max()?;
        Some(Self { mean: values.iter().sum::<usize>() as f64 / values.len() as f64, min, max })
    }
}

/// One policy over a set of sequences.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicySummary {
    pub policy: StudyPolicy,
    pub sequences: usize,
    pub tolerated: CountStats,
    /// Sequences in which the policy tolerated exactly the collective bound.
    pub equal_to_bound: usize,
    pub decisions: usize,
    pub planning_time: Duration,
    pub slowest_decision: Duration,
}

/// Per policy (in `policies` order) over `outcomes`; policies absent from every outcome are left out.
pub fn summarize<'a>(outcomes: impl IntoIterator<Item = &'a SequenceOutcome>, policies: &[StudyPolicy]) -> Vec<PolicySummary> {
    let outcomes: Vec<&SequenceOutcome> = outcomes.into_iter().collect();
    policies
        .iter()
        .filter_map(|&policy| {
            let runs: Vec<(&PolicyRun, usize)> = outcomes.iter().filter_map(|o| o.runs.iter().find(|r| r.policy == policy).map(|r| (r, o.collective_bound))).collect();
            Some(PolicySummary {
                policy,
                sequences: runs.len(),
                tolerated: CountStats::of(runs.iter().map(|(r, _)| r.tolerated))?,
                equal_to_bound: runs.iter().filter(|(r, b)| r.tolerated == *b).count(),
                decisions: runs.iter().map(|(r, _)| r.decisions).sum(),
                planning_time: runs.iter().map(|(r, _)| r.planning_time).sum(),
                slowest_decision: runs.iter().map(|(r, _)| r.slowest_decision).max().unwrap_or_default(),
            })
        })
        .collect()
}

/// The collective bound over `outcomes` (`None` when empty).
pub fn bound_stats<'a>(outcomes: impl IntoIterator<Item = &'a SequenceOutcome>) -> Option<CountStats> {
    CountStats::of(outcomes.into_iter().map(|o| o.collective_bound))
}

/// Means of one density (a point of Fig. 9).
#[derive(Debug, Clone, PartialEq)]
pub struct DensityPoint {
    pub density: f64,
    pub bound: CountStats,
    /// Per policy, in the order given.
    pub tolerated: Vec<(StudyPolicy, CountStats)>,
}

/// Groups density records by density (in configuration order) and averages each.
pub fn density_points(records: &[DensityRecord], policies: &[StudyPolicy]) -> Vec<DensityPoint> {
    let mut indices: Vec<usize> = records.iter().map(|r| r.density_index).collect();
    indices.sort_unstable();
    indices.dedup();
    indices
        .into_iter()
        .filter_map(|di| {
            let group: Vec<&DensityRecord> = records.iter().filter(|r| r.density_index == di).collect();
            let tolerated = policies
                .iter()
                .filter_map(|&p| CountStats::of(group.iter().filter_map(|r| r.outcome.tolerated(p))).map(|s| (p, s)))
                .collect();
            Some(DensityPoint { density: group.first()?.density, bound: bound_stats(group.iter().map(|r| &r.outcome))?, tolerated })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_seeds_differ_by_purpose_and_index() {
        let a = derive_seed(7, &[1, 0]);
        assert_eq!(a, derive_seed(7, &[1, 0]));
        assert_ne!(a, derive_seed(7, &[1, 1]));
        assert_ne!(a, derive_seed(7, &[2, 0]));
        assert_ne!(a, derive_seed(8, &[1, 0]));
    }

    #[test]
    fn policy_names_round_trip() {
        for p in StudyPolicy::ALL {
            assert_eq!(p.name().parse::<StudyPolicy>(), Ok(p));
        }
        assert!("misdp".parse::<StudyPolicy>().is_err());
    }
}
