//! The least-cost cover of a few robots by partners, each robot served by exactly one partner and
//! a partner's cost depending on the whole set it serves: a dynamic programme over the subsets
//! of robots, partner by partner. The structured search uses it when every robot without OHO
//! needs exactly one new partner and the budget has no edge to spare, so that every completion
//! is such a cover; a partner serving several of them is charged its exact joint change of
//! trace(O⁻¹), which the search's bounds can only approximate (the gains of two new partners are
//! not bounded by the sum of their single gains).

/// What one partner can do: the robots it may serve (bit k = robot k) and the cost of serving
/// each subset of them (`cost[t]`, for every t ⊆ `members`; other entries unused).
#[derive(Debug, Clone)]
pub(crate) struct PartnerCosts {
    pub members: u32,
    pub cost: Vec<f64>,
}

/// The most subset-pairs the programme examines (Σ over partners of 2^(r − m)·3^m for r robots
/// and m members): above it the search does without the cover.
pub(crate) const MAX_COVER_WORK: u64 = 200_000_000;

/// The most bytes its tables may take (per partner 2^r costs and 2^r choices): above it the
/// search does without the cover.
pub(crate) const MAX_COVER_BYTES: u64 = 64 << 20;

/// The most robots a cover handles (subsets are u32 bitsets and tables have 2^r entries).
pub(crate) const MAX_COVER_ROBOTS: usize = 16;

/// Whether `min_cost_cover` for `robots` robots and partners with these `members` stays within
/// `MAX_COVER_ROBOTS`, `MAX_COVER_WORK` and `MAX_COVER_BYTES`.
pub(crate) fn cover_fits(robots: usize, members: &[u32]) -> bool {
    let bytes = (members.len() as u64).saturating_mul(1 << robots.min(63)).saturating_mul((size_of::<f64>() + size_of::<u32>()) as u64);
    robots <= MAX_COVER_ROBOTS && cover_work(robots, members) <= MAX_COVER_WORK && bytes <= MAX_COVER_BYTES
}

/// The work `min_cost_cover` would do for `robots` robots and partners with these `members`.
fn cover_work(robots: usize, members: &[u32]) -> u64 {
    members
        .iter()
        .map(|m| {
            let m = m.count_ones();
            (1u64 << (robots as u32 - m)).saturating_mul(3u64.saturating_pow(m))
        })
        .fold(0, u64::saturating_add)
}

/// The least total cost of serving all `robots` robots, each by exactly one partner, and the
/// subset each partner serves (empty when unused); `None` when no cover exists. Ties go to the
/// cover found first (partners in order, subsets in descending order).
pub(crate) fn min_cost_cover(robots: usize, partners: &[PartnerCosts]) -> Option<(f64, Vec<u32>)> {
    assert!(robots <= MAX_COVER_ROBOTS, "a cover handles at most {MAX_COVER_ROBOTS} robots");
    let states = 1usize << robots;
    let full = states - 1;
    let mut dp = vec![f64::INFINITY; states];
    dp[0] = 0.0;
    let mut choices: Vec<Vec<u32>> = Vec::with_capacity(partners.len());
    for p in partners {
        let mut next = dp.clone();
        let mut choice = vec![0u32; states];
        for (s, &here) in dp.iter().enumerate() {
            if here.is_infinite() {
                continue;
            }
            let free = !(s as u32) & p.members & full as u32;
            let mut t = free;
            while t != 0 {
                let v = here + p.cost[t as usize];
                let to = s | t as usize;
                if v < next[to] {
                    next[to] = v;
                    choice[to] = t;
                }
                t = (t - 1) & free;
            }
        }
        dp = next;
        choices.push(choice);
    }
    if dp[full].is_infinite() {
        return None;
    }
    let mut served = vec![0u32; partners.len()];
    let mut state = full;
    for (k, choice) in choices.iter().enumerate().rev() {
        let t = choice[state];
        served[k] = t;
        state &= !(t as usize);
    }
    debug_assert_eq!(state, 0);
    Some((dp[full], served))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every function from robots to partners, by enumeration.
    fn brute_force(robots: usize, partners: &[PartnerCosts]) -> Option<f64> {
        let mut best: Option<f64> = None;
        let count = partners.len();
        let mut pick = vec![0usize; robots];
        loop {
            let mut sets = vec![0u32; count];
            for (k, &p) in pick.iter().enumerate() {
                sets[p] |= 1 << k;
            }
            if sets.iter().zip(partners).all(|(&t, p)| t & !p.members == 0) {
                let total: f64 = sets.iter().zip(partners).filter(|(t, _)| **t != 0).map(|(&t, p)| p.cost[t as usize]).sum();
                best = Some(best.map_or(total, |b: f64| b.min(total)));
            }
            let mut k = 0;
            loop {
                if k == robots {
                    return best;
                }
                pick[k] += 1;
                if pick[k] < count {
                    break;
                }
                pick[k] = 0;
                k += 1;
            }
        }
    }

    fn lcg(state: &mut u64) -> f64 {
        *state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn the_cover_matches_enumeration_with_joint_costs_below_and_above_the_sum() {
        let mut state = 7u64;
        for case in 0..200 {
            let robots = 1 + case % 5;
            let count = 1 + case % 4;
            let partners: Vec<PartnerCosts> = (0..count)
                .map(|_| {
                    let members = (lcg(&mut state) * (1u64 << robots) as f64) as u32 | if lcg(&mut state) < 0.3 { (1 << robots) - 1 } else { 0 };
                    let single: Vec<f64> = (0..robots).map(|_| 1.0 + 3.0 * lcg(&mut state)).collect();
                    // Joint costs from 0.7× to 1.3× the sum of the singles: sharing a partner can be cheaper or dearer.
                    let cost = (0..1u32 << robots)
                        .map(|t| {
                            let sum: f64 = (0..robots).filter(|k| t & (1 << k) != 0).map(|k| single[k]).sum();
                            if t.count_ones() > 1 { sum * (0.7 + 0.6 * lcg(&mut state)) } else { sum }
                        })
                        .collect();
                    PartnerCosts { members, cost }
                })
                .collect();
            let got = min_cost_cover(robots, &partners);
            let want = brute_force(robots, &partners);
            match (got, want) {
                (None, None) => {}
                (Some((v, served)), Some(w)) => {
                    assert!((v - w).abs() <= 1e-12 * w.abs(), "case {case}: {v} vs {w}");
                    let mut all = 0u32;
                    let mut total = 0.0;
                    for (t, p) in served.iter().zip(&partners) {
                        assert_eq!(all & t, 0, "case {case}: a robot served twice");
                        assert_eq!(t & !p.members, 0, "case {case}: a partner serving a robot it may not");
                        all |= t;
                        if *t != 0 {
                            total += p.cost[*t as usize];
                        }
                    }
                    assert_eq!(all, (1 << robots) - 1, "case {case}: every robot served");
                    assert!((total - v).abs() <= 1e-12 * v.abs(), "case {case}: the served sets cost the optimum");
                }
                (g, w) => panic!("case {case}: cover {g:?} vs enumeration {w:?}"),
            }
        }
    }

    #[test]
    fn the_work_estimate_counts_subset_pairs() {
        // 2^(3−2)·3^2 = 18 pairs (s, t ⊆ members ∖ s) over the 8 states, per partner.
        assert_eq!(cover_work(3, &[0b011, 0b011]), 36);
        assert_eq!(cover_work(3, &[0b111]), 27);
    }

    #[test]
    fn a_cover_too_large_for_time_or_memory_is_declined() {
        assert!(cover_fits(10, &[0b11_1111_1111; 190]), "the N = 1,000 case: 190 partners of 10 robots");
        assert!(!cover_fits(MAX_COVER_ROBOTS + 1, &[1]), "too many robots");
        // 16 robots, partners serving one each: little work per partner, but 2^16 table entries each.
        assert!(!cover_fits(16, &[1; 1000]), "tables beyond MAX_COVER_BYTES");
        assert!(!cover_fits(16, &[0xffff; 10]), "3^16 pairs per partner beyond MAX_COVER_WORK");
    }
}
