//! Undirected communication graphs as neighbour bitsets (64 robots a word), and sets of robots.
//!
//! A graph has at most `MAX_PLANNER_ROBOTS` robots: the planner plans teams that large. The
//! runtime's teams have at most `MAX_ROBOTS`, the size of its wire bitsets (`neighbour_bits`,
//! `all_robots`, `bits` work on those `u128` masks).

use nalgebra::DMatrix;
use thiserror::Error;

pub use capacities::{MAX_PLANNER_ROBOTS, MAX_ROBOTS};

const WORD_BITS: usize = 64;

#[derive(Debug, Error, PartialEq)]
pub enum GraphError {
    #[error("a graph has at most {MAX_PLANNER_ROBOTS} robots, got {0}")]
    TooManyRobots(usize),
    #[error("edge ({0}, {1}) names a robot outside 1..={2}")]
    OutOfRange(usize, usize, usize),
    #[error("edge ({0}, {0}) is a self-loop")]
    SelfLoop(usize),
}

/// Indices of the set bits of a word slice, ascending.
pub fn ones(words: &[u64]) -> impl Iterator<Item = usize> + '_ {
    words.iter().enumerate().flat_map(|(w, &word)| {
        let mut b = word;
        std::iter::from_fn(move || {
            if b == 0 {
                None
            } else {
                let i = b.trailing_zeros() as usize;
                b &= b - 1;
                Some(w * WORD_BITS + i)
            }
        })
    })
}

/// A set of robot indices of any size (0-based).
#[derive(Debug, Clone, Default)]
pub struct RobotSet {
    words: Vec<u64>,
}

impl RobotSet {
    pub fn new() -> Self {
        Self::default()
    }

    /// Robots 0..count.
    pub fn all(count: usize) -> Self {
        let mut words = vec![u64::MAX; count / WORD_BITS];
        if count % WORD_BITS != 0 {
            words.push((1u64 << (count % WORD_BITS)) - 1);
        }
        Self { words }
    }

    pub fn contains(&self, i: usize) -> bool {
        self.words.get(i / WORD_BITS).is_some_and(|w| w >> (i % WORD_BITS) & 1 == 1)
    }

    pub fn insert(&mut self, i: usize) {
        let w = i / WORD_BITS;
        if w >= self.words.len() {
            self.words.resize(w + 1, 0);
        }
        self.words[w] |= 1u64 << (i % WORD_BITS);
    }

    pub fn remove(&mut self, i: usize) {
        if let Some(w) = self.words.get_mut(i / WORD_BITS) {
            *w &= !(1u64 << (i % WORD_BITS));
        }
    }

    pub fn len(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.words.iter().all(|&w| w == 0)
    }

    /// Members, ascending.
    pub fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        ones(&self.words)
    }

    /// Members that are also in `other`.
    pub fn intersection(&self, other: &RobotSet) -> RobotSet {
        Self { words: self.words.iter().zip(&other.words).map(|(a, b)| a & b).collect() }
    }

    /// The members below `MAX_ROBOTS` as the runtime's `u128` mask.
    pub fn to_mask(&self) -> u128 {
        self.words.iter().take(2).enumerate().fold(0u128, |m, (w, &word)| m | (word as u128) << (w * WORD_BITS))
    }
}

/// The robots of a runtime mask (bit i = robot i).
impl From<u128> for RobotSet {
    fn from(mask: u128) -> Self {
        Self { words: vec![mask as u64, (mask >> WORD_BITS) as u64] }
    }
}

impl FromIterator<usize> for RobotSet {
    fn from_iter<I: IntoIterator<Item = usize>>(iter: I) -> Self {
        let mut s = Self::new();
        for i in iter {
            s.insert(i);
        }
        s
    }
}

/// Equal members (trailing empty words do not count).
impl PartialEq for RobotSet {
    fn eq(&self, other: &Self) -> bool {
        let len = self.words.len().max(other.words.len());
        (0..len).all(|w| self.words.get(w).copied().unwrap_or(0) == other.words.get(w).copied().unwrap_or(0))
    }
}

impl Eq for RobotSet {}

/// An undirected simple graph; robots are 0-based here. Row i (`words` words) is robot i's
/// neighbour bitset, all rows in one allocation.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Graph {
    n: usize,
    words: usize,
    rows: Vec<u64>,
}

impl Graph {
    pub fn empty(n: usize) -> Result<Self, GraphError> {
        if n > MAX_PLANNER_ROBOTS {
            return Err(GraphError::TooManyRobots(n));
        }
        let words = n.div_ceil(WORD_BITS);
        Ok(Self { n, words, rows: vec![0; n * words] })
    }

    /// From 0-based edges. Errors name the edge 1-based, as users write it.
    pub fn from_edges(n: usize, edges: &[(usize, usize)]) -> Result<Self, GraphError> {
        let mut g = Self::empty(n)?;
        for &(i, j) in edges {
            if i >= n || j >= n {
                return Err(GraphError::OutOfRange(i + 1, j + 1, n));
            }
            if i == j {
                return Err(GraphError::SelfLoop(i + 1));
            }
            g.add_edge(i, j);
        }
        Ok(g)
    }

    /// The complete graph.
    pub fn complete(n: usize) -> Result<Self, GraphError> {
        let mut g = Self::empty(n)?;
        for i in 0..n {
            for j in i + 1..n {
                g.add_edge(i, j);
            }
        }
        Ok(g)
    }

    /// The Δ-disk graph of eq. (proximitygraph): an edge wherever ‖x_i − x_j‖ ≤ Δ.
    pub fn disk(positions: &[[f64; 2]], delta: f64) -> Result<Self, GraphError> {
        let mut g = Self::empty(positions.len())?;
        for i in 0..positions.len() {
            for j in i + 1..positions.len() {
                if distance(positions[i], positions[j]) <= delta {
                    g.add_edge(i, j);
                }
            }
        }
        Ok(g)
    }

    pub fn n(&self) -> usize {
        self.n
    }

    pub fn has_edge(&self, i: usize, j: usize) -> bool {
        i != j && self.row(i)[j / WORD_BITS] >> (j % WORD_BITS) & 1 == 1
    }

    /// Adds edge i–j (no-op for i == j).
    pub fn add_edge(&mut self, i: usize, j: usize) {
        if i != j {
            self.rows[i * self.words + j / WORD_BITS] |= 1u64 << (j % WORD_BITS);
            self.rows[j * self.words + i / WORD_BITS] |= 1u64 << (i % WORD_BITS);
        }
    }

    pub fn remove_edge(&mut self, i: usize, j: usize) {
        self.rows[i * self.words + j / WORD_BITS] &= !(1u64 << (j % WORD_BITS));
        self.rows[j * self.words + i / WORD_BITS] &= !(1u64 << (i % WORD_BITS));
    }

    /// Robot i's neighbour bitset (bit j of word j / 64 set for each neighbour j).
    pub fn row(&self, i: usize) -> &[u64] {
        &self.rows[i * self.words..(i + 1) * self.words]
    }

    /// Neighbour bitset of robot i as the runtime's `u128` mask. The runtime's graphs have at
    /// most `MAX_ROBOTS` robots; of a larger graph only neighbours below `MAX_ROBOTS` show.
    pub fn neighbour_bits(&self, i: usize) -> u128 {
        debug_assert!(self.n <= MAX_ROBOTS, "a {}-robot graph has no u128 rows", self.n);
        self.row(i).iter().take(2).enumerate().fold(0u128, |m, (w, &word)| m | (word as u128) << (w * WORD_BITS))
    }

    /// Open neighbourhood N(i), ascending.
    pub fn neighbours(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        ones(self.row(i))
    }

    /// Closed neighbourhood N̄(i) = N(i) ∪ {i}, ascending.
    pub fn closed_neighbourhood(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        let below = self.neighbours(i).take_while(move |&j| j < i);
        let above = self.neighbours(i).skip_while(move |&j| j < i);
        below.chain(std::iter::once(i)).chain(above)
    }

    pub fn degree(&self, i: usize) -> usize {
        self.row(i).iter().map(|w| w.count_ones() as usize).sum()
    }

    /// Edges (i, j) with i < j, sorted.
    pub fn edges(&self) -> Vec<(usize, usize)> {
        (0..self.n).flat_map(|i| self.neighbours(i).filter(move |&j| j > i).map(move |j| (i, j))).collect()
    }

    pub fn edge_count(&self) -> usize {
        self.rows.iter().map(|b| b.count_ones() as usize).sum::<usize>() / 2
    }

    /// Connected components of the subgraph induced by `within`: the component index of each
    /// robot (`None` outside `within`), components numbered by their smallest robot, and their
    /// number.
    pub fn components(&self, within: &RobotSet) -> (Vec<Option<usize>>, usize) {
        let mut id = vec![None; self.n];
        let mut count = 0;
        let mut stack = Vec::new();
        for start in within.iter().take_while(|&i| i < self.n) {
            if id[start].is_some() {
                continue;
            }
            id[start] = Some(count);
            stack.push(start);
            while let Some(i) = stack.pop() {
                for j in self.neighbours(i) {
                    if id[j].is_none() && within.contains(j) {
                        id[j] = Some(count);
                        stack.push(j);
                    }
                }
            }
            count += 1;
        }
        (id, count)
    }

    /// The closed adjacency matrix Ā = A + I.
    pub fn closed_adjacency(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.n, self.n, |i, j| if i == j || self.has_edge(i, j) { 1.0 } else { 0.0 })
    }

    /// The Laplacian L = Diag(A·1) − A (eq. laplacian_defin).
    pub fn laplacian(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.n, self.n, |i, j| {
            if i == j {
                self.degree(i) as f64
            } else if self.has_edge(i, j) {
                -1.0
            } else {
                0.0
            }
        })
    }

    /// λ_c, the second-smallest Laplacian eigenvalue (0 for fewer than two robots).
    pub fn algebraic_connectivity(&self) -> f64 {
        if self.n < 2 {
            return 0.0;
        }
        crate::linalg::symmetric_eigenvalues(&self.laplacian())[1]
    }

    /// Connectivity by graph search (exact; agrees with λ_c > 0, eq. property_cnnct).
    pub fn is_connected(&self) -> bool {
        self.components(&RobotSet::all(self.n)).1 <= 1
    }

    /// Edges of `self` that `other` lacks, and edges of `other` that `self` lacks: (added, removed)
    /// going from `self` to `other`.
    pub fn difference(&self, other: &Graph) -> (Vec<(usize, usize)>, Vec<(usize, usize)>) {
        let mine = self.edges();
        let theirs = other.edges();
        let added = theirs.iter().filter(|e| !self.has_edge(e.0, e.1)).cloned().collect();
        let removed = mine.iter().filter(|e| !other.has_edge(e.0, e.1)).cloned().collect();
        (added, removed)
    }
}

/// A ground robot's reference point for communication and control: its body centre moved
/// `ROBOT_REFERENCE_OFFSET` m along its heading (the Robotarium's single-integrator projection
/// point). Δ-disk graphs of robots are taken between these points everywhere in resmon.
pub const ROBOT_REFERENCE_OFFSET: f64 = 0.05;

/// The reference point of a pose (x, y, heading).
pub fn reference_point(pose: [f64; 3]) -> [f64; 2] {
    [pose[0] + ROBOT_REFERENCE_OFFSET * pose[2].cos(), pose[1] + ROBOT_REFERENCE_OFFSET * pose[2].sin()]
}

/// Euclidean distance in the plane.
pub fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// The runtime's bitmask of robots 0..count (bit i = robot index i; at most `MAX_ROBOTS`).
pub fn all_robots(count: usize) -> u128 {
    if count >= 128 { u128::MAX } else { (1u128 << count) - 1 }
}

/// Indices of the set bits of a runtime mask, ascending.
pub fn bits(mut b: u128) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        if b == 0 {
            None
        } else {
            let i = b.trailing_zeros() as usize;
            b &= b - 1;
            Some(i)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path(n: usize) -> Graph {
        Graph::from_edges(n, &(0..n - 1).map(|i| (i, i + 1)).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn bfs_connectivity_agrees_with_algebraic_connectivity() {
        // Every graph on 5 vertices (2^10 edge sets).
        let pairs: Vec<(usize, usize)> = (0..5).flat_map(|i| (i + 1..5).map(move |j| (i, j))).collect();
        for mask in 0u32..(1 << pairs.len()) {
            let edges: Vec<_> = pairs.iter().enumerate().filter(|(k, _)| mask & (1 << k) != 0).map(|(_, e)| *e).collect();
            let g = Graph::from_edges(5, &edges).unwrap();
            let lc = g.algebraic_connectivity();
            assert_eq!(g.is_connected(), lc > 1e-9, "edges {edges:?}, λ_c = {lc}");
        }
    }

    #[test]
    fn laplacian_properties() {
        let g = path(6);
        let l = g.laplacian();
        for i in 0..6 {
            assert_eq!(l.row(i).sum(), 0.0);
        }
        // Trace(L) = 2·|E| for a simple graph (each edge adds 1 to two degrees).
        assert_eq!(l.trace(), 2.0 * g.edge_count() as f64);
        // λ_c of the path P_n is 2(1 − cos(π/n)).
        let expected = 2.0 * (1.0 - (std::f64::consts::PI / 6.0).cos());
        assert!((g.algebraic_connectivity() - expected).abs() < 1e-12);
    }

    #[test]
    fn edges_sorted_and_closed_neighbourhood() {
        let g = Graph::from_edges(4, &[(2, 0), (3, 1), (1, 0)]).unwrap();
        assert_eq!(g.edges(), vec![(0, 1), (0, 2), (1, 3)]);
        assert_eq!(g.closed_neighbourhood(0).collect::<Vec<_>>(), vec![0, 1, 2]);
        assert_eq!(g.closed_adjacency()[(3, 3)], 1.0);
        assert!(!g.is_connected() || g.edge_count() == 3);
    }

    #[test]
    fn disk_graph_uses_inclusive_range() {
        let g = Graph::disk(&[[0.0, 0.0], [0.8, 0.0], [2.0, 0.0]], 0.8).unwrap();
        assert_eq!(g.edges(), vec![(0, 1)]);
    }

    #[test]
    fn rejects_bad_edges() {
        assert_eq!(Graph::from_edges(3, &[(0, 3)]), Err(GraphError::OutOfRange(1, 4, 3)));
        assert_eq!(Graph::from_edges(3, &[(1, 1)]), Err(GraphError::SelfLoop(2)));
        assert_eq!(Graph::empty(MAX_PLANNER_ROBOTS + 1), Err(GraphError::TooManyRobots(MAX_PLANNER_ROBOTS + 1)));
    }

    #[test]
    fn graphs_beyond_the_runtime_limit() {
        let g = path(1000);
        assert!(g.is_connected());
        assert_eq!(g.edge_count(), 999);
        assert_eq!(g.closed_neighbourhood(640).collect::<Vec<_>>(), vec![639, 640, 641]);
        assert_eq!(g.row(640).len(), 1000usize.div_ceil(64));
        let mut h = g.clone();
        h.remove_edge(700, 701);
        let (component, count) = h.components(&RobotSet::all(1000));
        assert_eq!((count, component[700], component[701], component[999]), (2, Some(0), Some(1), Some(1)));
        // Robot 400 left out: three pieces of the path.
        let mut within = RobotSet::all(1000);
        within.remove(400);
        assert_eq!(h.components(&within).1, 3);
        assert_eq!(h.components(&within).0[400], None);
    }

    #[test]
    fn robot_sets_and_runtime_masks() {
        let mask = (1u128 << 127) | (1u128 << 64) | 0b101;
        let set = RobotSet::from(mask);
        assert_eq!(set.iter().collect::<Vec<_>>(), vec![0, 2, 64, 127]);
        assert_eq!(set.to_mask(), mask);
        assert_eq!(set.len(), 4);
        // Equality ignores trailing empty words.
        let mut wide: RobotSet = [0, 2, 64, 127, 900].into_iter().collect();
        wide.remove(900);
        assert_eq!(wide, set);
        assert_eq!(RobotSet::all(130).intersection(&set), set);
        assert!(!RobotSet::all(3).contains(3) && RobotSet::all(3).contains(2));
        let g = Graph::from_edges(128, &[(0, 127), (0, 64)]).unwrap();
        assert_eq!(g.neighbour_bits(0), (1u128 << 127) | (1u128 << 64));
    }

    #[test]
    fn full_size_graph_connectivity() {
        let g = path(128);
        assert!(g.is_connected());
        let mut h = g.clone();
        h.remove_edge(63, 64);
        assert!(!h.is_connected());
        assert_eq!(g.difference(&h), (vec![], vec![(63, 64)]));
    }
}
