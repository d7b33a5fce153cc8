//! The structured branch-and-bound shared by the `exact`, `misdp` and `paper` policies.
//!
//! It minimises J'(T) = (1/N) Σ_i trace(O_i(T)⁻¹) + Σ_{ε∈T} cost(ε) over sets T of added edges
//! drawn from a candidate list, |T| ≤ budget, subject to every alive robot being OHO and the
//! alive robots being connected. Only additions are searched: adding edge (u, v) changes only
//! O_u += S_v and O_v += S_u (both PSD), trace(X⁻¹) is operator-monotone decreasing and
//! connectivity and OHO are monotone in the edge set, so removing a previous edge never helps.
//!
//! The search tree partitions the feasible sets exactly once:
//! - at a node where some robot i is not OHO, every feasible superset contains an edge at i whose
//!   partner brings a sensor type i's neighbourhood lacks ("useful" edge); child t adds the t-th
//!   useful edge and forbids the earlier ones;
//! - at a feasible node that is disconnected (only when the base graph is), the same with the
//!   edges leaving the smallest component;
//! - at a feasible node with budget left, supersets are enumerated as combinations in the
//!   candidates' global order (ascending single-edge change of J'), children after the last
//!   improvement edge only.
//!
//! Bounds: per robot, `lb[i][c]` is a lower bound on trace(O_i⁻¹) after at most c new partners
//! (exact for c = 1 by evaluating every distinct partner sensor set; for c ≥ 2 the larger of the
//! PSD-majorant bound O_i + Σ_k min(c, n_ik) Θ_k and the convexity bound trace(O⁻¹) − Σ top-c
//! ⟨O⁻², S_j⟩), infinite when no c partners can make i OHO (exact combinatorial test on sensor
//! masks). A node's bound combines the robots by a small DP over how the 2·(budget left) new
//! edge endpoints are shared out (each robot at most budget-left of them): this drops the
//! requirement that both endpoints of an edge agree, so it is a valid relaxation. A node is also
//! infeasible when the non-OHO robots need more new edges than are left: robot i needs c_i
//! partners bringing a sensor its neighbourhood lacks, and one edge serves two of them only if
//! it joins two non-OHO robots that each bring the other such a sensor, so at least
//! Σ_{unpaired} c_i + ⌈Σ_{paired} c_i / 2⌉ edges are needed.
//!
//! With one edge left at a node where every robot is OHO, the robot-by-robot bound lets two
//! robots gain as if one edge joined each to its best partner; `one_edge_bound` bounds the best
//! single edge instead (exact keys between robots without new partners, per-robot bounds only at
//! the few robots with new partners) and prunes by it. The leaves below it (no edge left) are
//! screened by their J' from the endpoints' cached changes before the full evaluation.
//!
//! When every robot without OHO needs exactly one new partner, the others of them together
//! cannot make one of them OHO and the budget equals their number, every completion of the root
//! is a cover of them by partners (one each, nothing else added), and its exact optimum comes
//! from `cover`: the search then stops as soon as its incumbent reaches that optimum, and if its
//! node limit comes first the cover's optimum is the answer. The search still runs first so that
//! its choice among equally good sets is the one it always made.

use super::cover::{cover_fits, min_cost_cover, PartnerCosts};
use nalgebra::DMatrix;
use std::collections::{BTreeMap, HashMap};
use std::hash::{BuildHasherDefault, Hasher};
use team_model::linalg::trace_of_inverse;
use team_model::{Graph, RobotSet, SensorSet, TeamModel};

/// A node is pruned when its bound is within this relative distance of the incumbent: the
/// optimum is proven to this relative tolerance (far below the 1e-9 the tests demand) and ties
/// between equally good sets are not explored.
pub(crate) const PRUNE_RELATIVE_TOLERANCE: f64 = 1e-12;

/// A last edge is evaluated in full unless its J' from the per-robot changes exceeds the
/// threshold by this relative margin: the two sums differ only by rounding (≈ N·ε relative),
/// so nothing the full bound would accept is skipped.
const SCREEN_RELATIVE_MARGIN: f64 = 1e-9;

/// Nodes the search may take to reach the cover's optimum (its own choice among equally good
/// sets) before the cover's set is the answer.
const COVER_SEARCH_NODES: u64 = 64;

/// The multiply-rotate hash of rustc (FxHash): the caches are keyed by small integers and sensor
/// masks, for which SipHash's DoS resistance is not needed and its cost showed in profiles.
#[derive(Default, Clone, Copy)]
struct FxHasher(u64);

impl Hasher for FxHasher {
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(word));
        }
    }

    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }

    fn write_u32(&mut self, v: u32) {
        self.write_u64(v.into());
    }

    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }

    fn finish(&self) -> u64 {
        self.0
    }
}

type FastMap<K, V> = HashMap<K, V, BuildHasherDefault<FxHasher>>;

/// Components of the base graph merged by added edges: a union-find over the base components,
/// so a node's connectivity costs O(added edges), not a graph search.
struct Merged {
    parent: Vec<usize>,
}

impl Merged {
    fn new(count: usize) -> Self {
        Self { parent: (0..count).collect() }
    }

    fn find(&mut self, c: usize) -> usize {
        let mut c = c;
        while self.parent[c] != c {
            self.parent[c] = self.parent[self.parent[c]];
            c = self.parent[c];
        }
        c
    }

    /// Joins the classes of a and b (the smaller root becomes the root); true if they differed.
    fn union(&mut self, a: usize, b: usize) -> bool {
        let (a, b) = (self.find(a), self.find(b));
        if a == b {
            return false;
        }
        self.parent[a.max(b)] = a.min(b);
        true
    }
}

/// A candidate edge (u < v) with its key, distance cost and per-endpoint changes (see `Evaluator`).
struct Keyed {
    key: f64,
    edge: (usize, usize),
    cost: f64,
    half: [f64; 2],
}

/// Robot-level data of one base graph and one candidate list, with caches shared by every
/// search over them (the `exact` policy reruns the search with growing budgets).
pub(crate) struct Evaluator<'a> {
    model: &'a TeamModel,
    gamma: &'a [SensorSet],
    /// Alive robots, ascending.
    alive: Vec<usize>,
    alive_count: usize,
    /// Base-graph component of each alive robot, components numbered by their smallest robot.
    base_component: Vec<usize>,
    /// Robots of each base component, ascending.
    base_members: Vec<Vec<usize>>,
    base_disconnected: bool,
    base_mask: Vec<SensorSet>,
    base_gramian: Vec<DMatrix<f64>>,
    /// trace((O_i⁰)⁻¹), infinite when robot i is not OHO in the base graph.
    base_value: Vec<f64>,
    /// Alive robots that are not OHO in the base graph, ascending: the only ones that can be
    /// non-OHO at a node.
    blind: Vec<usize>,
    /// Candidate edges (u < v), sorted by `key` ascending.
    cand: Vec<(usize, usize)>,
    /// Distance cost of each candidate edge, in J units.
    cost: Vec<f64>,
    /// N·(change of J') when the edge alone is added to the base graph; −∞ when an endpoint is
    /// not OHO in the base graph (such edges are always handled as "touched", see `improve`).
    key: Vec<f64>,
    /// Candidate edge indices at each robot, ascending.
    incident: Vec<Vec<usize>>,
    /// Candidate partners' sensor sets at each robot (with multiplicity).
    partner_masks: Vec<Vec<SensorSet>>,
    /// The distinct candidate partners' sensor sets at each robot, ascending.
    distinct_masks: Vec<Vec<SensorSet>>,
    /// Per candidate (u, v): the change of trace(O_u⁻¹) and of trace(O_v⁻¹) when the edge alone
    /// is added to the base graph (−∞ when that endpoint is not OHO in the base graph).
    half: Vec<[f64; 2]>,
    /// Per robot x: the least change N·ΔJ' that the partner of a candidate edge at x brings
    /// alone (its own change of trace(O⁻¹) plus N·cost), over partners OHO in the base graph.
    partner_change_min: Vec<f64>,
    /// Per candidate (u, v): the position of Γ_v in `distinct_masks[u]` and of Γ_u in
    /// `distinct_masks[v]`.
    partner_slot: Vec<[usize; 2]>,
    /// Candidate edges at each robot whose both endpoints are not OHO in the base graph.
    blind_pairs: Vec<Vec<usize>>,
    robot_gramians: FastMap<SensorSet, DMatrix<f64>>,
    /// trace(O_i⁻¹) of robot i with the new partners' sensor sets (sorted) of the key.
    values: Vec<FastMap<Vec<SensorSet>, f64>>,
    min_extra: FastMap<(usize, SensorSet), (Option<usize>, usize)>,
    /// `lb[i][c]` as far as computed (it does not depend on the budget, so it is kept across
    /// searches), and the sorted ⟨O_i⁻², S_j⟩ of robot i's partners that the bound for c ≥ 2 uses.
    lb: Vec<Vec<f64>>,
    linear: Vec<Option<Vec<f64>>>,
    /// Number of trace-of-inverse evaluations (Cholesky factorisations) performed.
    pub factorisations: u64,
}

impl<'a> Evaluator<'a> {
    /// `base` must have no edge at a dead robot; `candidates` are non-edges of `base` between
    /// alive robots; `edge_cost(u, v)` is the distance cost of a new edge in J units (≥ 0).
    pub(crate) fn new(
        model: &'a TeamModel,
        gamma: &'a [SensorSet],
        base: &Graph,
        alive: &RobotSet,
        candidates: &[(usize, usize)],
        edge_cost: &dyn Fn(usize, usize) -> f64,
    ) -> Self {
        let n = base.n();
        let alive_list: Vec<usize> = alive.iter().take_while(|&i| i < n).collect();
        let (component, count) = base.components(alive);
        let mut base_members = vec![Vec::new(); count];
        for &i in &alive_list {
            base_members[component[i].expect("alive robots have a component")].push(i);
        }
        let base_mask: Vec<SensorSet> = (0..n).map(|i| model.neighbourhood_sensors(base, gamma, i)).collect();
        let mut ev = Self {
            model,
            gamma,
            alive_count: alive_list.len(),
            alive: alive_list,
            base_component: component.iter().map(|c| c.unwrap_or(usize::MAX)).collect(),
            base_members,
            base_disconnected: count > 1,
            base_mask,
            base_gramian: Vec::with_capacity(n),
            base_value: vec![f64::INFINITY; n],
            blind: Vec::new(),
            cand: Vec::new(),
            cost: Vec::new(),
            key: Vec::new(),
            incident: vec![Vec::new(); n],
            partner_masks: vec![Vec::new(); n],
            distinct_masks: vec![Vec::new(); n],
            half: Vec::new(),
            partner_change_min: vec![f64::INFINITY; n],
            partner_slot: Vec::new(),
            blind_pairs: vec![Vec::new(); n],
            robot_gramians: FastMap::default(),
            values: vec![FastMap::default(); n],
            min_extra: FastMap::default(),
            lb: vec![Vec::new(); n],
            linear: vec![None; n],
            factorisations: 0,
        };
        for i in 0..n {
            let g = if alive.contains(i) {
                let mut acc = DMatrix::zeros(model.state_dim(), model.state_dim());
                for j in base.closed_neighbourhood(i) {
                    ev.add_robot_gramian(&mut acc, gamma[j]);
                }
                acc
            } else {
                DMatrix::zeros(0, 0)
            };
            ev.base_gramian.push(g);
        }
        for idx in 0..ev.alive.len() {
            let i = ev.alive[idx];
            if model.is_set_observable(ev.base_mask[i]) {
                ev.factorisations += 1;
                ev.base_value[i] = trace_of_inverse(&ev.base_gramian[i]).unwrap_or(f64::INFINITY);
            }
        }
        ev.blind = ev.alive.iter().copied().filter(|&i| ev.base_value[i].is_infinite()).collect();
        let mut keyed: Vec<Keyed> = candidates
            .iter()
            .map(|&(u, v)| {
                let (u, v) = (u.min(v), u.max(v));
                let cost = edge_cost(u, v);
                if ev.base_value[u].is_finite() && ev.base_value[v].is_finite() {
                    let du = ev.value(u, &[gamma[v]]) - ev.base_value[u];
                    let dv = ev.value(v, &[gamma[u]]) - ev.base_value[v];
                    Keyed { key: du + dv + ev.alive_count as f64 * cost, edge: (u, v), cost, half: [du, dv] }
                } else {
                    Keyed { key: f64::NEG_INFINITY, edge: (u, v), cost, half: [f64::NEG_INFINITY; 2] }
                }
            })
            .collect();
        keyed.sort_by(|a, b| a.key.total_cmp(&b.key).then(a.edge.cmp(&b.edge)));
        for &Keyed { edge: (u, v), .. } in &keyed {
            ev.distinct_masks[u].push(gamma[v]);
            ev.distinct_masks[v].push(gamma[u]);
        }
        for masks in &mut ev.distinct_masks {
            masks.sort_unstable();
            masks.dedup();
        }
        for (idx, Keyed { key, edge: (u, v), cost: c, half }) in keyed.into_iter().enumerate() {
            ev.cand.push((u, v));
            ev.cost.push(c);
            ev.key.push(key);
            ev.half.push(half);
            let slot = |i: usize, p: SensorSet| ev.distinct_masks[i].binary_search(&p).expect("every partner's set is listed");
            ev.partner_slot.push([slot(u, gamma[v]), slot(v, gamma[u])]);
            ev.incident[u].push(idx);
            ev.incident[v].push(idx);
            ev.partner_masks[u].push(gamma[v]);
            ev.partner_masks[v].push(gamma[u]);
            if ev.base_value[u].is_infinite() && ev.base_value[v].is_infinite() {
                ev.blind_pairs[u].push(idx);
                ev.blind_pairs[v].push(idx);
            }
            let scaled_cost = ev.alive_count as f64 * c;
            for (x, partner_half) in [(u, half[1]), (v, half[0])] {
                if partner_half.is_finite() {
                    ev.partner_change_min[x] = ev.partner_change_min[x].min(partner_half + scaled_cost);
                }
            }
        }
        ev
    }

    fn robot_gramian(&mut self, mask: SensorSet) -> DMatrix<f64> {
        let model = self.model;
        self.robot_gramians.entry(mask).or_insert_with(|| model.robot_gramian(mask)).clone()
    }

    fn add_robot_gramian(&mut self, m: &mut DMatrix<f64>, mask: SensorSet) {
        let model = self.model;
        *m += &*self.robot_gramians.entry(mask).or_insert_with(|| model.robot_gramian(mask));
    }

    /// trace(O_i⁻¹) with the given new partners' sensor sets (sorted), ∞ when i is not OHO.
    fn value(&mut self, i: usize, extra: &[SensorSet]) -> f64 {
        if extra.is_empty() {
            return self.base_value[i];
        }
        let mask = extra.iter().fold(self.base_mask[i], |m, &p| m | p);
        if !self.model.is_set_observable(mask) {
            return f64::INFINITY;
        }
        if let Some(&v) = self.values[i].get(extra) {
            return v;
        }
        let mut m = self.base_gramian[i].clone();
        for &p in extra {
            self.add_robot_gramian(&mut m, p);
        }
        self.factorisations += 1;
        let v = trace_of_inverse(&m).unwrap_or(f64::INFINITY);
        self.values[i].insert(extra.to_vec(), v);
        v
    }

    /// The fewest further candidate partners that make robot i (neighbourhood sensors `mask`)
    /// OHO, if at most `limit` suffice: breadth-first over unions of partner sensor sets.
    fn min_extra_partners(&mut self, i: usize, mask: SensorSet, limit: usize) -> Option<usize> {
        if self.model.is_set_observable(mask) {
            return Some(0);
        }
        if let Some(&(found, searched)) = self.min_extra.get(&(i, mask))
            && (found.is_some() || searched >= limit)
        {
            return found.filter(|&c| c <= limit);
        }
        let mut fresh: Vec<SensorSet> = self.partner_masks[i].iter().map(|p| p & !mask).filter(|&p| p != 0).collect();
        fresh.sort_unstable();
        fresh.dedup();
        let mut level = vec![mask];
        let mut found = None;
        for c in 1..=limit.min(self.partner_masks[i].len()) {
            let mut next: Vec<SensorSet> = level.iter().flat_map(|&m| fresh.iter().map(move |&p| m | p)).filter(|m| level.binary_search(m).is_err()).collect();
            next.sort_unstable();
            next.dedup();
            if next.iter().any(|&m| self.model.is_set_observable(m)) {
                found = Some(c);
                break;
            }
            if next.is_empty() {
                break;
            }
            level = next;
        }
        self.min_extra.insert((i, mask), (found, limit));
        found
    }

    /// Per-robot lower bounds `lb[i][c]`, c = 0..=cmax at least (see the module doc), extended
    /// from the cached tables.
    fn lower_bound_tables(&mut self, cmax: usize) -> Vec<Vec<f64>> {
        for idx in 0..self.alive.len() {
            let i = self.alive[idx];
            if self.lb[i].len() > cmax {
                continue;
            }
            if self.partner_masks[i].is_empty() {
                self.lb[i] = vec![self.base_value[i]; cmax + 1];
                continue;
            }
            let mut lb = std::mem::take(&mut self.lb[i]);
            if lb.is_empty() {
                lb.push(self.base_value[i]);
            }
            for c in lb.len()..=cmax {
                let value = self.lower_bound(i, c, lb[c - 1]);
                lb.push(value);
            }
            self.lb[i] = lb;
        }
        self.lb.clone()
    }

    /// `lb[i][c]` for c ≥ 1, given `lb[i][c − 1]`.
    fn lower_bound(&mut self, i: usize, c: usize, previous: f64) -> f64 {
        let model = self.model;
        let partners = self.partner_masks[i].len();
        if c > partners {
            return previous;
        }
        if self.min_extra_partners(i, self.base_mask[i], c).is_none() {
            return f64::INFINITY;
        }
        if c == 1 {
            let distinct = std::mem::take(&mut self.distinct_masks[i]);
            let best = distinct.iter().map(|&p| self.value(i, &[p])).fold(f64::INFINITY, f64::min);
            self.distinct_masks[i] = distinct;
            return best;
        }
        let mut m = self.base_gramian[i].clone();
        for k in 0..model.sensor_count() {
            let holders = self.partner_masks[i].iter().filter(|&&p| p & (1 << k) != 0).count();
            if holders > 0 {
                m += model.sensor_gramian(k) * (holders.min(c) as f64);
            }
        }
        self.factorisations += 1;
        let majorant = trace_of_inverse(&m).unwrap_or(f64::INFINITY);
        let linear = self.convexity_terms(i);
        let convex = if linear.is_empty() { 0.0 } else { self.base_value[i] - linear.iter().take(c).sum::<f64>() };
        majorant.max(convex)
    }

    /// Convexity: trace((O+Δ)⁻¹) ≥ trace(O⁻¹) − ⟨O⁻², Δ⟩; the ⟨O⁻², S_j⟩ of each partner of
    /// robot i, largest first (empty when O_i is singular).
    fn convexity_terms(&mut self, i: usize) -> Vec<f64> {
        if let Some(linear) = &self.linear[i] {
            return linear.clone();
        }
        let mut linear: Vec<f64> = Vec::new();
        if self.base_value[i].is_finite()
            && let Some(inv) = self.base_gramian[i].clone().cholesky().map(|c| c.inverse())
        {
            let inv_sq = &inv * &inv;
            let distinct = std::mem::take(&mut self.distinct_masks[i]);
            let per_mask: FastMap<SensorSet, f64> = distinct.iter().map(|&p| (p, inv_sq.dot(&self.robot_gramian(p)))).collect();
            self.distinct_masks[i] = distinct;
            linear = self.partner_masks[i].iter().map(|p| per_mask[p]).collect();
            linear.sort_by(|a, b| b.total_cmp(a));
        }
        self.linear[i] = Some(linear.clone());
        linear
    }
}

/// What one search found.
#[derive(Debug, Clone)]
pub(crate) struct SearchResult {
    /// Candidate edges of the best set and its J' (J plus distance cost).
    pub best: Option<(Vec<(usize, usize)>, f64)>,
    pub nodes: u64,
    pub proved: bool,
    /// Incumbent minus the smallest bound of a node left open (0 when proven, ∞ without one).
    pub gap: f64,
}

/// Search state: the added edges and every robot's current neighbourhood.
struct State {
    added: Vec<usize>,
    extra: Vec<Vec<SensorSet>>,
    mask: Vec<SensorSet>,
    value: Vec<f64>,
    /// Whether each candidate edge is in the set.
    in_set: Vec<bool>,
    forbidden: Vec<u64>,
    dist: f64,
    last_improvement: Option<usize>,
}

pub(crate) struct Searcher<'e, 'a> {
    ev: &'e mut Evaluator<'a>,
    budget: usize,
    lb: Vec<Vec<f64>>,
    /// top[s]: root-OHO robots by decreasing gain base − lb[s] (only positive gains).
    top: Vec<Vec<usize>>,
    st: State,
    node_limit: u64,
    nodes: u64,
    aborted: bool,
    open_min: f64,
    incumbent: f64,
    best: Option<Vec<usize>>,
    items: Vec<f64>,
    /// Scratch list of the untouched robots a bound uses.
    chosen: Vec<usize>,
    /// Scratch rows of the allocation DP.
    dp: [Vec<f64>; 2],
    /// Scratch list of `active` robots.
    active_scratch: Vec<usize>,
    /// Scratch list for `touched_changes`.
    touched_scratch: Vec<(f64, f64)>,
    /// Scratch per-robot changes of trace(O⁻¹) by partner sensor set (`screen_last_edges`).
    changes: Vec<Vec<f64>>,
    /// Scratch sorted partner sets of one value lookup.
    extra_scratch: Vec<SensorSet>,
    /// The optimum J' and its candidate edges when the root is a cover (`cover_optimum`).
    cover: Option<(f64, Vec<usize>)>,
    /// The incumbent has reached `cover`'s optimum: nothing is left to explore.
    done: bool,
    /// gainers[m]: untouched-at-the-root OHO robots that m + 1 new partners could improve
    /// (base − lb[1 + m] > 0), ascending.
    gainers: Vec<Vec<usize>>,
}

impl<'e, 'a> Searcher<'e, 'a> {
    pub(crate) fn new(ev: &'e mut Evaluator<'a>, budget: usize, node_limit: u64) -> Self {
        let lb = ev.lower_bound_tables(budget + 1);
        let n = ev.base_mask.len();
        let mut top = vec![Vec::new(); budget + 1];
        for (s, list) in top.iter_mut().enumerate().skip(1) {
            let mut robots: Vec<(f64, usize)> = ev
                .alive
                .iter()
                .copied()
                .filter(|&i| ev.base_value[i].is_finite())
                .map(|i| (ev.base_value[i] - lb[i][s], i))
                .filter(|&(g, _)| g > 0.0)
                .collect();
            robots.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            *list = robots.into_iter().map(|(_, i)| i).collect();
        }
        let gainers = (0..=budget)
            .map(|m| ev.alive.iter().copied().filter(|&i| ev.base_value[i].is_finite() && ev.base_value[i] - lb[i][(1 + m).min(budget + 1)] > 0.0).collect())
            .collect();
        let st = State {
            added: Vec::new(),
            extra: vec![Vec::new(); n],
            mask: ev.base_mask.clone(),
            value: ev.base_value.clone(),
            in_set: vec![false; ev.cand.len()],
            forbidden: vec![0; ev.cand.len().div_ceil(64)],
            dist: 0.0,
            last_improvement: None,
        };
        Self { ev, budget, lb, top, st, node_limit, nodes: 0, aborted: false, open_min: f64::INFINITY, incumbent: f64::INFINITY, best: None, items: Vec::new(), chosen: Vec::new(), dp: [Vec::new(), Vec::new()], gainers, active_scratch: Vec::new(), changes: Vec::new(), extra_scratch: Vec::new(), touched_scratch: Vec::new(), cover: None, done: false }
    }

    pub(crate) fn run(mut self) -> SearchResult {
        let root = self.bound(self.budget);
        if root.is_finite() {
            self.cover = self.cover_optimum();
            if self.cover.is_some() {
                self.node_limit = self.node_limit.min(COVER_SEARCH_NODES);
            }
            self.explore(root, self.budget);
        }
        if self.aborted
            && let Some((optimum, edges)) = self.cover.take()
        {
            if !self.reached(optimum) {
                self.incumbent = optimum;
                self.best = Some(edges);
            }
            self.aborted = false;
        }
        let best = self.best.take().map(|edges| (edges.iter().map(|&e| self.ev.cand[e]).collect(), self.incumbent));
        let gap = if !self.aborted {
            0.0
        } else if self.incumbent.is_finite() {
            (self.incumbent - self.open_min).max(0.0)
        } else {
            f64::INFINITY
        };
        SearchResult { best, nodes: self.nodes, proved: !self.aborted, gap }
    }

    /// Whether the incumbent is the cover's optimum, to the search's own tolerance.
    fn reached(&self, optimum: f64) -> bool {
        self.incumbent.is_finite() && self.incumbent - optimum <= PRUNE_RELATIVE_TOLERANCE * self.incumbent.abs()
    }

    /// At the root: when every robot without OHO needs exactly one new partner, the others of
    /// them together cannot make one OHO (so each needs an edge to a robot that has OHO, and one
    /// such edge serves one of them) and the budget is their number, each completion gives each
    /// of them one edge to a partner and adds nothing else, so the optimum is the least-cost
    /// cover of them by partners (a partner charged its exact change of trace(O⁻¹)
    /// for the whole set it serves). That optimum (J') and its edges, when the cover is small
    /// enough to compute.
    fn cover_optimum(&mut self) -> Option<(f64, Vec<usize>)> {
        let blind = self.ev.blind.clone();
        let r = blind.len();
        // With no partners yet, `cover_fits` checks only the number of robots.
        if self.ev.base_disconnected || r == 0 || r != self.budget || !cover_fits(r, &[]) {
            return None;
        }
        let gamma = self.ev.gamma;
        let model = self.ev.model;
        for &i in &blind {
            let others = blind.iter().filter(|&&j| j != i).fold(self.ev.base_mask[i], |m, &j| m | gamma[j]);
            if self.ev.min_extra_partners(i, self.ev.base_mask[i], 1) != Some(1) || model.is_set_observable(others) {
                return None;
            }
        }
        let n = self.ev.alive_count as f64;
        // Per partner: the robots it can make OHO alone, with the edge and its own part of the cost.
        let mut served: BTreeMap<usize, Vec<(usize, usize, f64)>> = BTreeMap::new();
        for (k, &i) in blind.iter().enumerate() {
            for idx in 0..self.ev.incident[i].len() {
                let e = self.ev.incident[i][idx];
                let (u, v) = self.ev.cand[e];
                let p = if u == i { v } else { u };
                let own = self.ev.value(i, &[gamma[p]]);
                if own.is_finite() {
                    served.entry(p).or_default().push((k, e, own + n * self.ev.cost[e]));
                }
            }
        }
        let members: Vec<u32> = served.values().map(|list| list.iter().fold(0, |m, &(k, ..)| m | 1 << k)).collect();
        if !cover_fits(r, &members) {
            return None;
        }
        let mut partners = Vec::with_capacity(served.len());
        let mut edges = Vec::with_capacity(served.len());
        for ((&p, list), &members) in served.iter().zip(&members) {
            let mut cost = vec![f64::INFINITY; 1 << r];
            let mut masks = Vec::with_capacity(r);
            let mut t = members;
            while t != 0 {
                masks.clear();
                let mut own = 0.0;
                for &(k, _, c) in list.iter().filter(|&&(k, ..)| t & (1 << k) != 0) {
                    masks.push(gamma[blind[k]]);
                    own += c;
                }
                masks.sort_unstable();
                cost[t as usize] = own + self.ev.value(p, &masks) - self.ev.base_value[p];
                t = (t - 1) & members;
            }
            partners.push(PartnerCosts { members, cost });
            edges.push(list.iter().map(|&(k, e, _)| (k, e)).collect::<Vec<_>>());
        }
        let (total, sets) = min_cost_cover(r, &partners)?;
        let fixed: f64 = self.ev.alive.iter().map(|&i| self.ev.base_value[i]).filter(|v| v.is_finite()).sum();
        let chosen = sets.iter().zip(&edges).flat_map(|(&t, list)| list.iter().filter(move |&&(k, _)| t & (1 << k) != 0).map(|&(_, e)| e)).collect();
        Some(((fixed + total) / n, chosen))
    }

    fn threshold(&self) -> f64 {
        if self.incumbent.is_infinite() {
            return f64::INFINITY;
        }
        self.incumbent - PRUNE_RELATIVE_TOLERANCE * self.incumbent.abs()
    }

    fn is_forbidden(&self, e: usize) -> bool {
        self.st.forbidden[e / 64] & (1u64 << (e % 64)) != 0
    }

    fn set_forbidden(&mut self, e: usize, on: bool) {
        if on {
            self.st.forbidden[e / 64] |= 1u64 << (e % 64);
        } else {
            self.st.forbidden[e / 64] &= !(1u64 << (e % 64));
        }
    }

    fn is_added(&self, e: usize) -> bool {
        self.st.in_set[e]
    }

    fn allowed(&self, e: usize) -> bool {
        !self.is_forbidden(e) && !self.is_added(e)
    }

    fn attach(&mut self, i: usize, partner_mask: SensorSet) {
        let ex = &mut self.st.extra[i];
        let pos = ex.partition_point(|&p| p <= partner_mask);
        ex.insert(pos, partner_mask);
        self.st.mask[i] |= partner_mask;
        let extra = std::mem::take(&mut self.st.extra[i]);
        self.st.value[i] = self.ev.value(i, &extra);
        self.st.extra[i] = extra;
    }

    fn detach(&mut self, i: usize, partner_mask: SensorSet) {
        let ex = &mut self.st.extra[i];
        if let Some(pos) = ex.iter().position(|&p| p == partner_mask) {
            ex.remove(pos);
        }
        let mask = ex.iter().fold(self.ev.base_mask[i], |m, &p| m | p);
        self.st.mask[i] = mask;
        let extra = std::mem::take(&mut self.st.extra[i]);
        self.st.value[i] = self.ev.value(i, &extra);
        self.st.extra[i] = extra;
    }

    fn apply(&mut self, e: usize) {
        let (u, v) = self.ev.cand[e];
        let gamma = self.ev.gamma;
        self.st.in_set[e] = true;
        self.attach(u, gamma[v]);
        self.attach(v, gamma[u]);
        self.st.dist += self.ev.cost[e];
        self.st.added.push(e);
    }

    fn undo(&mut self, e: usize) {
        let (u, v) = self.ev.cand[e];
        let gamma = self.ev.gamma;
        self.st.in_set[e] = false;
        self.detach(u, gamma[v]);
        self.detach(v, gamma[u]);
        self.st.dist -= self.ev.cost[e];
        self.st.added.pop();
    }

    /// J' of the current set (∞ when some alive robot is not OHO; connectivity not included).
    fn objective(&self) -> f64 {
        let sum: f64 = self.ev.alive.iter().map(|&i| self.st.value[i]).sum();
        sum / self.ev.alive_count as f64 + self.st.dist
    }

    fn lb_at(&self, i: usize, c: usize) -> f64 {
        self.lb[i][c.min(self.budget + 1)]
    }

    /// Lower bound on J' of every completion of the current set with at most `remaining` more
    /// edges (∞ when none can be feasible).
    fn bound(&mut self, remaining: usize) -> f64 {
        if self.ev.base_disconnected && self.merged_components().1 > remaining + 1 {
            return f64::INFINITY;
        }
        let width = remaining + 1;
        let slots = 2 * remaining;
        let mut items = std::mem::take(&mut self.items);
        items.clear();
        // Only active robots differ from the base graph. The finite values are summed over every
        // alive robot in ascending order, so that a bound is the same to the last bit whatever
        // the node's history (children are ordered by bound, and ties between equally good sets
        // go to the one found first).
        let mut active = std::mem::take(&mut self.active_scratch);
        self.active(&mut active);
        let mut finite = 0.0;
        for &i in &self.ev.alive {
            let v = self.st.value[i];
            if v.is_finite() {
                finite += v;
            }
        }
        // New edges the non-OHO robots need: c_i each, and an edge counts for two only between
        // two such robots that each bring the other a missing sensor.
        let (mut alone, mut shared) = (0, 0);
        for &i in &active {
            let t = self.st.extra[i].len();
            if self.st.value[i].is_infinite() {
                let Some(c) = self.ev.min_extra_partners(i, self.st.mask[i], remaining) else {
                    self.items = items;
                    self.active_scratch = active;
                    return f64::INFINITY;
                };
                if self.pairable(i) {
                    shared += c;
                } else {
                    alone += c;
                }
                for b in 0..width {
                    items.push(if b < c { f64::INFINITY } else { self.lb_at(i, t + b) });
                }
            } else if t > 0 {
                for b in 0..width {
                    items.push(if b == 0 { 0.0 } else { (self.lb_at(i, t + b) - self.st.value[i]).min(0.0) });
                }
            }
        }
        self.active_scratch = active;
        if alone + shared.div_ceil(2) > remaining {
            self.items = items;
            return f64::INFINITY;
        }
        // Untouched OHO robots: for each share s only the `slots` best can matter (exchange argument).
        let mut chosen = std::mem::take(&mut self.chosen);
        chosen.clear();
        for s in 1..width.min(self.top.len()) {
            let mut taken = 0;
            for &i in &self.top[s] {
                if taken == slots {
                    break;
                }
                if self.st.extra[i].is_empty() && self.st.value[i].is_finite() {
                    taken += 1;
                    chosen.push(i);
                }
            }
        }
        chosen.sort_unstable();
        chosen.dedup();
        for &i in &chosen {
            for b in 0..width {
                items.push(if b == 0 { 0.0 } else { (self.lb[i][b.min(self.budget + 1)] - self.ev.base_value[i]).min(0.0) });
            }
        }
        let dp = min_sum_allocation_in(&items, width, slots, &mut self.dp);
        self.items = items;
        self.chosen = chosen;
        (finite + dp) / self.ev.alive_count as f64 + self.st.dist
    }

    /// The robots whose value can differ from the base graph's or that are not OHO: the base's
    /// non-OHO robots and the endpoints of added edges, ascending.
    fn active(&self, out: &mut Vec<usize>) {
        out.clear();
        out.extend_from_slice(&self.ev.blind);
        for &e in &self.st.added {
            let (u, v) = self.ev.cand[e];
            out.push(u);
            out.push(v);
        }
        out.sort_unstable();
        out.dedup();
    }

    /// Whether non-OHO robot i has an allowed candidate edge to another non-OHO robot such that
    /// each brings the other a sensor its neighbourhood lacks.
    fn pairable(&self, i: usize) -> bool {
        let gamma = self.ev.gamma;
        self.ev.blind_pairs[i].iter().any(|&e| {
            let (u, v) = self.ev.cand[e];
            let k = if u == i { v } else { u };
            self.allowed(e) && self.st.value[k].is_infinite() && gamma[k] & !self.st.mask[i] != 0 && gamma[i] & !self.st.mask[k] != 0
        })
    }

    /// The base components merged by the added edges, and how many classes there are.
    fn merged_components(&self) -> (Merged, usize) {
        let mut merged = Merged::new(self.ev.base_members.len());
        let mut count = self.ev.base_members.len();
        for &e in &self.st.added {
            let (u, v) = self.ev.cand[e];
            if merged.union(self.ev.base_component[u], self.ev.base_component[v]) {
                count -= 1;
            }
        }
        (merged, count)
    }

    fn explore(&mut self, node_bound: f64, remaining: usize) {
        if self.done {
            return;
        }
        if self.aborted || self.nodes == self.node_limit {
            self.aborted = true;
            self.open_min = self.open_min.min(node_bound);
            return;
        }
        self.nodes += 1;
        if let Some(i) = self.most_constrained_lost_robot() {
            if remaining == 0 {
                return;
            }
            let mask = self.st.mask[i];
            let gamma = self.ev.gamma;
            let edges: Vec<usize> = self.ev.incident[i]
                .iter()
                .copied()
                .filter(|&e| self.allowed(e) && {
                    let (u, v) = self.ev.cand[e];
                    gamma[if u == i { v } else { u }] & !mask != 0
                })
                .collect();
            self.branch(edges, remaining);
            return;
        }
        let (mut merged, count) = if self.ev.base_disconnected { self.merged_components() } else { (Merged::new(0), 1) };
        if count > 1 {
            if remaining == 0 {
                return;
            }
            // The smallest component (ties: the one holding the smallest robot).
            let base = &self.ev.base_members;
            let mut size = vec![0; base.len()];
            for c in 0..base.len() {
                let root = merged.find(c);
                size[root] += base[c].len();
            }
            let Some(smallest) = (0..base.len()).filter(|&c| merged.find(c) == c).min_by_key(|&c| size[c]) else { return };
            let in_smallest: Vec<bool> = (0..base.len()).map(|c| merged.find(c) == smallest).collect();
            let component = &self.ev.base_component;
            let mut edges: Vec<usize> = (0..base.len())
                .filter(|&c| in_smallest[c])
                .flat_map(|c| base[c].iter().flat_map(|&i| self.ev.incident[i].iter().copied()))
                .filter(|&e| {
                    let (u, v) = self.ev.cand[e];
                    in_smallest[component[u]] != in_smallest[component[v]]
                })
                .filter(|&e| self.allowed(e))
                .collect();
            edges.sort_unstable();
            edges.dedup();
            self.branch(edges, remaining);
            return;
        }
        let value = self.objective();
        if value < self.incumbent {
            self.incumbent = value;
            self.best = Some(self.st.added.clone());
            if let Some((optimum, _)) = self.cover {
                self.done = self.reached(optimum);
            }
        }
        if remaining > 0 {
            self.improve(remaining);
        }
    }

    /// The non-OHO alive robot with the fewest useful allowed edges.
    fn most_constrained_lost_robot(&self) -> Option<usize> {
        let gamma = self.ev.gamma;
        self.ev
            .blind
            .iter()
            .copied()
            .filter(|&i| self.st.value[i].is_infinite())
            .map(|i| {
                let mask = self.st.mask[i];
                let useful = self.ev.incident[i]
                    .iter()
                    .filter(|&&e| self.allowed(e) && {
                        let (u, v) = self.ev.cand[e];
                        gamma[if u == i { v } else { u }] & !mask != 0
                    })
                    .count();
                (useful, i)
            })
            .min()
            .map(|(_, i)| i)
    }

    /// Children "add edges[t], forbid edges[..t]", best bound first.
    fn branch(&mut self, edges: Vec<usize>, remaining: usize) {
        let mut children: Vec<(f64, usize)> = edges
            .into_iter()
            .map(|e| {
                self.apply(e);
                let b = self.bound(remaining - 1);
                self.undo(e);
                (b, e)
            })
            .collect();
        children.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut forbidden_here = Vec::with_capacity(children.len());
        for (b, e) in children {
            if self.done {
                break;
            }
            if b.is_finite() && b < self.threshold() {
                self.apply(e);
                if remaining != 2 || self.one_edge_bound() < self.threshold() {
                    self.explore(b, remaining - 1);
                }
                self.undo(e);
            }
            self.set_forbidden(e, true);
            forbidden_here.push(e);
        }
        for e in forbidden_here {
            self.set_forbidden(e, false);
        }
    }

    /// Supersets of a feasible set: combinations in the global candidate order.
    fn improve(&mut self, remaining: usize) {
        let n = self.ev.alive_count as f64;
        let rest = if remaining >= 2 { self.remaining_gain_after_one_more(remaining - 1) } else { 0.0 };
        let current = self.objective();
        let start = self.st.last_improvement.map_or(0, |l| l + 1);
        let saved_last = self.st.last_improvement;
        let mut touched: Vec<usize> = self.st.added.iter().flat_map(|&e| [self.ev.cand[e].0, self.ev.cand[e].1]).collect();
        touched.sort_unstable();
        touched.dedup();
        let mut changes = std::mem::take(&mut self.touched_scratch);
        if remaining == 2 {
            self.touched_changes(&mut changes);
        }
        let known = changes.len();
        for e in start..self.ev.cand.len() {
            let (u, v) = self.ev.cand[e];
            if self.done {
                break;
            }
            if !self.allowed(e) || !self.st.extra[u].is_empty() || !self.st.extra[v].is_empty() {
                continue;
            }
            // Untouched edges come in ascending exact change of J': the first too-weak one ends them.
            if current + self.ev.key[e] / n - rest / n >= self.threshold() {
                break;
            }
            if remaining == 2 && !self.last_edge_may_follow(e, current, &mut changes, known) {
                continue;
            }
            self.try_improvement(e, remaining);
        }
        self.touched_scratch = changes;
        let mut touched_edges: Vec<usize> = touched.iter().flat_map(|&i| self.ev.incident[i].iter().copied()).filter(|&e| e >= start).collect();
        touched_edges.sort_unstable();
        touched_edges.dedup();
        if remaining == 1 {
            touched_edges = self.screen_last_edges(&touched, touched_edges, current);
        }
        for e in touched_edges {
            if self.done {
                break;
            }
            if self.allowed(e) {
                self.try_improvement(e, remaining);
            }
        }
        self.st.last_improvement = saved_last;
    }

    /// The threshold plus the screens' margin; `None` before there is an incumbent.
    fn screen_limit(&self) -> Option<f64> {
        let threshold = self.threshold();
        threshold.is_finite().then(|| threshold + SCREEN_RELATIVE_MARGIN * threshold.abs().max(1.0))
    }

    /// With two edges left, whether `one_edge_bound` of the child adding untouched edge e could be
    /// below the threshold, from the child's J' (current plus e's key) and the touched robots'
    /// changes (`changes[..known]` this node's, then e's endpoints'), without applying e. Only a
    /// lower estimate of that bound (the first untouched edge after e has a key ≥ e's), so it
    /// skips only children the bound would prune.
    fn last_edge_may_follow(&mut self, e: usize, current: f64, changes: &mut Vec<(f64, f64)>, known: usize) -> bool {
        let Some(limit) = self.screen_limit() else { return true };
        let (u, v) = self.ev.cand[e];
        changes.truncate(known);
        // e is untouched: each endpoint's value with it is its base value plus its half of the
        // key (to rounding, which the margin covers).
        for (side, x) in [u, v].into_iter().enumerate() {
            let value = self.ev.base_value[x] + self.ev.half[e][side];
            changes.push(((self.lb_at(x, 2) - value).min(0.0), self.ev.partner_change_min[x]));
        }
        let n = self.ev.alive_count as f64;
        let key = self.ev.key[e];
        let least = key.min(least_change_at_touched(changes)).min(0.0);
        current + key / n + least / n < limit
    }

    /// With one edge left every child is a leaf whose bound is its J'. Keeps, in their order,
    /// the edges whose J' computed from the endpoints' changes (cached per node and partner
    /// sensor set, instead of the full sum of a bound) is not clearly above the threshold, so
    /// the full evaluation sees every edge it would accept and no other.
    fn screen_last_edges(&mut self, touched: &[usize], edges: Vec<usize>, current: f64) -> Vec<usize> {
        let Some(limit) = self.screen_limit() else { return edges };
        let n = self.ev.alive_count as f64;
        let mut changes = std::mem::take(&mut self.changes);
        changes.resize_with(changes.len().max(touched.len()), Vec::new);
        for (table, &i) in changes.iter_mut().zip(touched) {
            table.clear();
            table.resize(self.ev.distinct_masks[i].len(), f64::NAN);
        }
        let mut kept = Vec::with_capacity(edges.len());
        for e in edges {
            if !self.allowed(e) {
                continue;
            }
            let (u, v) = self.ev.cand[e];
            let du = self.change_with_partner(u, v, e, 0, touched, &mut changes);
            let dv = self.change_with_partner(v, u, e, 1, touched, &mut changes);
            if current + (du + dv) / n + self.ev.cost[e] < limit {
                kept.push(e);
            }
        }
        self.changes = changes;
        kept
    }

    /// The change of trace(O_i⁻¹) when candidate e (side 0: i = u, 1: i = v) joins i to
    /// `partner` at the current node.
    fn change_with_partner(&mut self, i: usize, partner: usize, e: usize, side: usize, touched: &[usize], changes: &mut [Vec<f64>]) -> f64 {
        if self.st.extra[i].is_empty() {
            return self.ev.half[e][side];
        }
        let k = touched.iter().position(|&t| t == i).expect("a robot with new partners is touched");
        let slot = self.ev.partner_slot[e][side];
        if changes[k][slot].is_nan() {
            let p = self.ev.gamma[partner];
            let mut extra = std::mem::take(&mut self.extra_scratch);
            extra.clear();
            extra.extend_from_slice(&self.st.extra[i]);
            extra.insert(extra.partition_point(|&q| q <= p), p);
            changes[k][slot] = self.ev.value(i, &extra) - self.st.value[i];
            self.extra_scratch = extra;
        }
        changes[k][slot]
    }

    fn try_improvement(&mut self, e: usize, remaining: usize) {
        self.apply(e);
        let saved = self.st.last_improvement;
        self.st.last_improvement = Some(e);
        let b = self.bound(remaining - 1);
        if b < self.threshold() && (remaining != 2 || self.one_edge_bound() < self.threshold()) {
            self.explore(b, remaining - 1);
        }
        self.st.last_improvement = saved;
        self.undo(e);
    }

    /// With one edge left, at a node where every alive robot is OHO: a lower bound on J' of
    /// the node and of its children (−∞ elsewhere). It bounds the best one edge directly, not
    /// robot by robot as `bound` does: the first allowed edge after the last improvement between
    /// robots without new partners changes N·J' by its key, the least of those; an edge at a robot
    /// x with t new partners changes x's trace(O⁻¹) by at least lb[x][t + 1] − value, and its
    /// partner's by at least `partner_change_min[x]` (without new partners) or by its own such
    /// bound. Used to prune only, so the children's order (by `bound`) is unchanged.
    fn one_edge_bound(&mut self) -> f64 {
        let current = self.objective();
        if !current.is_finite() {
            return f64::NEG_INFINITY;
        }
        let start = self.st.last_improvement.map_or(0, |l| l + 1);
        let mut least = 0.0f64;
        for e in start..self.ev.cand.len() {
            let (u, v) = self.ev.cand[e];
            if self.allowed(e) && self.st.extra[u].is_empty() && self.st.extra[v].is_empty() {
                least = least.min(self.ev.key[e]);
                break;
            }
        }
        let mut touched = std::mem::take(&mut self.touched_scratch);
        self.touched_changes(&mut touched);
        least = least.min(least_change_at_touched(&touched));
        self.touched_scratch = touched;
        current + least / self.ev.alive_count as f64
    }

    /// (lb[x][t + 1] − value (≤ 0), `partner_change_min[x]`) of every robot x with t ≥ 1 new
    /// partners: what one more edge at x can change.
    fn touched_changes(&mut self, out: &mut Vec<(f64, f64)>) {
        let mut active = std::mem::take(&mut self.active_scratch);
        self.active(&mut active);
        out.clear();
        for &x in &active {
            let t = self.st.extra[x].len();
            if t > 0 {
                out.push(((self.lb_at(x, t + 1) - self.st.value[x]).min(0.0), self.ev.partner_change_min[x]));
            }
        }
        self.active_scratch = active;
    }

    /// Upper bound (numerator units) on what `more` further edges can gain after any one more
    /// edge: robot i's gain from s of them is at most value_i − lb[i][t_i + 1 + s].
    fn remaining_gain_after_one_more(&mut self, more: usize) -> f64 {
        let width = more + 1;
        let mut items = std::mem::take(&mut self.items);
        items.clear();
        // Untouched robots that can gain (precomputed) merged with the active ones, ascending.
        let mut active = std::mem::take(&mut self.active_scratch);
        self.active(&mut active);
        let gainers = std::mem::take(&mut self.gainers);
        let untouched = gainers[more.min(gainers.len() - 1)].iter().copied().filter(|&i| self.st.extra[i].is_empty());
        let mut robots: Vec<usize> = untouched.chain(active.iter().copied().filter(|&i| !self.st.extra[i].is_empty())).collect();
        robots.sort_unstable();
        robots.dedup();
        for &i in &robots {
            let t = self.st.extra[i].len();
            let v = self.st.value[i];
            if v - self.lb_at(i, t + 1 + more) <= 0.0 {
                continue;
            }
            for s in 0..width {
                items.push(if s == 0 { 0.0 } else { (self.lb_at(i, t + 1 + s) - v).min(0.0) });
            }
        }
        self.gainers = gainers;
        self.active_scratch = active;
        let dp = min_sum_allocation_in(&items, width, 2 * more, &mut self.dp);
        self.items = items;
        -dp
    }
}

/// The least change of N·J' one edge at a robot with new partners can make: `touched` holds each
/// such robot's (own least change, least change of a partner without new partners); the partner
/// may also be another such robot, with its own least change.
fn least_change_at_touched(touched: &[(f64, f64)]) -> f64 {
    let mut least = f64::INFINITY;
    for (k, &(own, partner)) in touched.iter().enumerate() {
        let other = touched.iter().enumerate().filter(|&(j, _)| j != k).map(|(_, &(l, _))| l).fold(partner, f64::min);
        least = least.min(own + other);
    }
    least
}

/// min Σ_i cost_i(b_i) subject to Σ b_i ≤ slots, 0 ≤ b_i < width; `items` holds each cost_i as
/// `width` consecutive entries (∞ allowed).
#[cfg(test)]
fn min_sum_allocation(items: &[f64], width: usize, slots: usize) -> f64 {
    min_sum_allocation_in(items, width, slots, &mut [Vec::new(), Vec::new()])
}

/// `min_sum_allocation` with caller-owned scratch rows, so a bound allocates nothing.
fn min_sum_allocation_in(items: &[f64], width: usize, slots: usize, scratch: &mut [Vec<f64>; 2]) -> f64 {
    let [dp, next] = scratch;
    dp.clear();
    dp.resize(slots + 1, f64::INFINITY);
    dp[0] = 0.0;
    next.clear();
    next.resize(slots + 1, f64::INFINITY);
    for cost in items.chunks(width) {
        for (c, slot) in next.iter_mut().enumerate() {
            let mut best = f64::INFINITY;
            for (b, &cb) in cost.iter().enumerate().take(c + 1) {
                let v = dp[c - b] + cb;
                if v < best {
                    best = v;
                }
            }
            *slot = best;
        }
        std::mem::swap(dp, next);
    }
    dp.iter().copied().fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn allocation_dp_matches_enumeration() {
        // Three robots, shares 0..=2, 3 slots.
        let items = [0.0, -1.0, -1.5, f64::INFINITY, 2.0, 1.0, 0.0, -0.7, -3.0];
        let mut best = f64::INFINITY;
        for a in 0..3 {
            for b in 0..3 {
                for c in 0..3 {
                    if a + b + c <= 3 {
                        best = best.min(items[a] + items[3 + b] + items[6 + c]);
                    }
                }
            }
        }
        assert_eq!(min_sum_allocation(&items, 3, 3), best);
    }

    #[test]
    fn merging_joins_classes_under_the_smallest_root() {
        let mut m = Merged::new(4);
        assert!(m.union(3, 1));
        assert!(m.union(2, 3));
        assert!(!m.union(1, 2));
        assert_eq!((m.find(1), m.find(2), m.find(3), m.find(0)), (1, 1, 1, 0));
    }
}
