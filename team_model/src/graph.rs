//! Undirected communication graphs on at most `MAX_ROBOTS` robots, as neighbour bitsets.

use nalgebra::DMatrix;
use thiserror::Error;

pub use capacities::MAX_ROBOTS;

#[derive(Debug, Error, PartialEq)]
pub enum GraphError {
    #[error("a graph has at most {MAX_ROBOTS} robots, got {0}")]
    TooManyRobots(usize),
    #[error("edge ({0}, {1}) names a robot outside 1..={2}")]
    OutOfRange(usize, usize, usize),
    #[error("edge ({0}, {0}) is a self-loop")]
    SelfLoop(usize),
}

/// An undirected simple graph; robots are 0-based here.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Graph {
    n: usize,
    neighbours: Vec<u128>,
}

impl Graph {
    pub fn empty(n: usize) -> Result<Self, GraphError> {
        if n > MAX_ROBOTS {
            return Err(GraphError::TooManyRobots(n));
        }
        Ok(Self { n, neighbours: vec![0; n] })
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
        i != j && self.neighbours[i] & (1u128 << j) != 0
    }

    /// Adds edge i–j (no-op for i == j).
    pub fn add_edge(&mut self, i: usize, j: usize) {
        if i != j {
            self.neighbours[i] |= 1u128 << j;
            self.neighbours[j] |= 1u128 << i;
        }
    }

    pub fn remove_edge(&mut self, i: usize, j: usize) {
        self.neighbours[i] &= !(1u128 << j);
        self.neighbours[j] &= !(1u128 << i);
    }

    /// Neighbour bitset of robot i (bit j set for each neighbour j).
    pub fn neighbour_bits(&self, i: usize) -> u128 {
        self.neighbours[i]
    }

    /// Open neighbourhood N(i), ascending.
    pub fn neighbours(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        bits(self.neighbours[i])
    }

    /// Closed neighbourhood N̄(i) = N(i) ∪ {i}, ascending.
    pub fn closed_neighbourhood(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        bits(self.neighbours[i] | (1u128 << i))
    }

    pub fn degree(&self, i: usize) -> usize {
        self.neighbours[i].count_ones() as usize
    }

    /// Edges (i, j) with i < j, sorted.
    pub fn edges(&self) -> Vec<(usize, usize)> {
        (0..self.n)
            .flat_map(|i| bits(self.neighbours[i]).filter(move |&j| j > i).map(move |j| (i, j)))
            .collect()
    }

    pub fn edge_count(&self) -> usize {
        self.neighbours.iter().map(|b| b.count_ones() as usize).sum::<usize>() / 2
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

    /// Connectivity by breadth-first search (exact; agrees with λ_c > 0, eq. property_cnnct).
    pub fn is_connected(&self) -> bool {
        if self.n <= 1 {
            return true;
        }
        let all = all_robots(self.n);
        let mut seen = 1u128;
        let mut frontier = 1u128;
        while frontier != 0 {
            let mut next = 0u128;
            for i in bits(frontier) {
                next |= self.neighbours[i];
            }
            frontier = next & !seen;
            seen |= next;
        }
        seen & all == all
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

/// Bitmask of robots 0..count (bit i = robot index i; at most 128 robots).
pub fn all_robots(count: usize) -> u128 {
    if count >= 128 { u128::MAX } else { (1u128 << count) - 1 }
}

/// Indices of the set bits, ascending.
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
        assert_eq!(Graph::empty(129), Err(GraphError::TooManyRobots(129)));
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
