//! A team's sensing model: the sensor Gramians Θ_k, one-hop Gramians O_i (eq.
//! one_hop_obser_gram_cnstrct), collective and one-hop observability (OHO), and the objective
//! J = (1/N) Σ_i trace(O_i⁻¹).
//!
//! Γ is held as one `SensorSet` per robot (row i of the binary resource matrix).

use crate::gramian::observability_gramian;
use crate::graph::{Graph, RobotSet};
use crate::linalg::{lambda_min, numerical_rank, stack_rows, trace_of_inverse, RANK_TOLERANCE};
use crate::observability::is_observable;
use crate::sensors::{set_members, SensorSet, MAX_SENSOR_TYPES};
use nalgebra::DMatrix;
use thiserror::Error;

/// Up to this many sensor types the observability of every sensor set is tabulated once.
pub const MAX_TABULATED_SENSOR_TYPES: usize = 16;

#[derive(Debug, Error, PartialEq)]
pub enum TeamError {
    #[error("the catalogue needs 1..={MAX_SENSOR_TYPES} sensors, got {0}")]
    SensorCount(usize),
    #[error("sensor {sensor} has {got} columns, the state dimension is {expected}")]
    SensorColumns { sensor: usize, expected: usize, got: usize },
    #[error("sensor {0} has no measurement rows")]
    EmptySensor(usize),
    #[error("the Gramian horizon T must be positive and finite, got {0}")]
    BadHorizon(f64),
    #[error("A_e must be square, got {0}×{1}")]
    NotSquare(usize, usize),
    #[error("sensor {0} contains a non-finite entry")]
    NonFinite(usize),
    #[error("the Gramian of sensor {sensor} over the horizon T = {horizon:?} cannot be computed in floating point (A_e·T or the sensor's entries are too large)")]
    GramianOverflow { sensor: usize, horizon: f64 },
}

/// The process matrix, the sensor catalogue and its Gramians, and the tabulated observability of
/// every sensor set.
#[derive(Debug, Clone)]
pub struct TeamModel {
    a: DMatrix<f64>,
    sensors: Vec<DMatrix<f64>>,
    gramians: Vec<DMatrix<f64>>,
    horizon: f64,
    /// Orthonormal basis (columns) of each sensor's observable subspace range(Θ_k).
    observable_bases: Vec<DMatrix<f64>>,
    /// `observable[set]` for every set when the catalogue is small enough.
    observable: Option<Vec<bool>>,
}

impl TeamModel {
    pub fn new(a: DMatrix<f64>, sensors: Vec<DMatrix<f64>>, horizon: f64) -> Result<Self, TeamError> {
        if a.nrows() != a.ncols() {
            return Err(TeamError::NotSquare(a.nrows(), a.ncols()));
        }
        if sensors.is_empty() || sensors.len() > MAX_SENSOR_TYPES {
            return Err(TeamError::SensorCount(sensors.len()));
        }
        if !(horizon.is_finite() && horizon > 0.0) {
            return Err(TeamError::BadHorizon(horizon));
        }
        let n = a.nrows();
        for (k, s) in sensors.iter().enumerate() {
            if s.ncols() != n {
                return Err(TeamError::SensorColumns { sensor: k + 1, expected: n, got: s.ncols() });
            }
            if s.nrows() == 0 {
                return Err(TeamError::EmptySensor(k + 1));
            }
            if s.iter().any(|v| !v.is_finite()) {
                return Err(TeamError::NonFinite(k + 1));
            }
        }
        let gramians = sensors
            .iter()
            .enumerate()
            .map(|(k, c)| observability_gramian(&a, c, horizon).ok_or(TeamError::GramianOverflow { sensor: k + 1, horizon }))
            .collect::<Result<Vec<_>, _>>()?;
        let observable_bases = sensors.iter().map(|c| observable_subspace_basis(&a, c)).collect();
        let mut model = Self { a, sensors, gramians, horizon, observable_bases, observable: None };
        if model.sensor_count() <= MAX_TABULATED_SENSOR_TYPES {
            let table = (0..1u32 << model.sensor_count()).map(|s| model.spans_state(s)).collect();
            model.observable = Some(table);
        }
        Ok(model)
    }

    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }

    pub fn state_dim(&self) -> usize {
        self.a.nrows()
    }

    pub fn sensor_count(&self) -> usize {
        self.sensors.len()
    }

    pub fn horizon(&self) -> f64 {
        self.horizon
    }

    /// The measurement matrix r_k of sensor k (0-based).
    pub fn sensor_matrix(&self, k: usize) -> &DMatrix<f64> {
        &self.sensors[k]
    }

    /// Θ_k(0, T) of sensor k (0-based).
    pub fn sensor_gramian(&self, k: usize) -> &DMatrix<f64> {
        &self.gramians[k]
    }

    /// The set of every sensor in the catalogue.
    pub fn all_sensors(&self) -> SensorSet {
        if self.sensor_count() == 32 { u32::MAX } else { (1u32 << self.sensor_count()) - 1 }
    }

    /// Whether the stacked rows of `set` make (A_e, ·) observable: a table look-up (computed once
    /// from the sum of the sensors' observable subspaces), or that sum for large catalogues.
    pub fn is_set_observable(&self, set: SensorSet) -> bool {
        match &self.observable {
            Some(table) => table[(set & self.all_sensors()) as usize],
            None => self.spans_state(set),
        }
    }

    /// The direct test: rank of the observability matrix of (A_e, [r_k; k ∈ set]).
    pub fn is_set_observable_direct(&self, set: SensorSet) -> bool {
        let blocks: Vec<&DMatrix<f64>> = set_members(set).filter(|&k| k < self.sensor_count()).map(|k| &self.sensors[k]).collect();
        is_observable(&self.a, &stack_rows(&blocks, self.state_dim()))
    }

    /// Every observable subset of the catalogue, sorted by size then lexicographically.
    pub fn observable_sensor_sets(&self) -> Vec<SensorSet> {
        let mut sets: Vec<SensorSet> = (1..=self.all_sensors()).filter(|&s| self.is_set_observable(s)).collect();
        sets.sort_by_key(|&s| (s.count_ones(), set_members(s).collect::<Vec<_>>()));
        sets
    }

    /// S_j = Σ_{k ∈ Γ_j} Θ_k: what robot j contributes to its neighbours' Gramians.
    pub fn robot_gramian(&self, sensors: SensorSet) -> DMatrix<f64> {
        let n = self.state_dim();
        set_members(sensors).filter(|&k| k < self.sensor_count()).fold(DMatrix::zeros(n, n), |acc, k| acc + &self.gramians[k])
    }

    /// The sensor types available in robot i's closed neighbourhood.
    pub fn neighbourhood_sensors(&self, graph: &Graph, gamma: &[SensorSet], i: usize) -> SensorSet {
        graph.closed_neighbourhood(i).fold(0, |s, j| s | gamma[j])
    }

    /// O_i = Σ_k [ĀΓ]_ik Θ_k (eq. one_hop_obser_gram_cnstrct): each neighbour's sensor counts.
    pub fn one_hop_gramian(&self, graph: &Graph, gamma: &[SensorSet], i: usize) -> DMatrix<f64> {
        let n = self.state_dim();
        graph.closed_neighbourhood(i).fold(DMatrix::zeros(n, n), |acc, j| acc + self.robot_gramian(gamma[j]))
    }

    /// Robot i is OHO iff (A_e, H_N̄(i)) is observable, i.e. its neighbourhood's sensor set is.
    pub fn robot_oho(&self, graph: &Graph, gamma: &[SensorSet], i: usize) -> bool {
        self.is_set_observable(self.neighbourhood_sensors(graph, gamma, i))
    }

    /// Robots (0-based) that are not OHO.
    pub fn robots_without_oho(&self, graph: &Graph, gamma: &[SensorSet]) -> Vec<usize> {
        (0..graph.n()).filter(|&i| !self.robot_oho(graph, gamma, i)).collect()
    }

    pub fn team_oho(&self, graph: &Graph, gamma: &[SensorSet]) -> bool {
        (0..graph.n()).all(|i| self.robot_oho(graph, gamma, i))
    }

    /// (A_e, H) observable with H the stack of every robot's sensors.
    pub fn collectively_observable(&self, gamma: &[SensorSet]) -> bool {
        self.is_set_observable(gamma.iter().fold(0, |s, g| s | g))
    }

    /// trace(O_i⁻¹), `None` when robot i is not OHO.
    pub fn robot_trace_inverse(&self, graph: &Graph, gamma: &[SensorSet], i: usize) -> Option<f64> {
        if !self.robot_oho(graph, gamma, i) {
            return None;
        }
        trace_of_inverse(&self.one_hop_gramian(graph, gamma, i))
    }

    /// λ_min(O_i).
    pub fn robot_lambda_min(&self, graph: &Graph, gamma: &[SensorSet], i: usize) -> f64 {
        lambda_min(&self.one_hop_gramian(graph, gamma, i))
    }

    /// J = (1/N) Σ_i trace(O_i⁻¹); `None` (infinite) when some O_i is singular.
    pub fn objective(&self, graph: &Graph, gamma: &[SensorSet]) -> Option<f64> {
        self.objective_over(graph, gamma, &RobotSet::all(graph.n()))
    }

    /// J over the robots of the mask `robots` (the alive ones, when robots are lost; dead robots
    /// must have no edges); `None` if the mask is empty or one of them is not OHO.
    pub fn objective_over(&self, graph: &Graph, gamma: &[SensorSet], robots: &RobotSet) -> Option<f64> {
        let robots: Vec<usize> = robots.iter().take_while(|&i| i < graph.n()).collect();
        let count = robots.len();
        if count == 0 {
            return None;
        }
        let mut sum = 0.0;
        for &i in &robots {
            sum += self.robot_trace_inverse(graph, gamma, i)?;
        }
        Some(sum / count as f64)
    }

    /// range(Σ_{k∈set} Θ_k) = Σ_k range(Θ_k) = ℝⁿ, by the rank of the stacked subspace bases.
    fn spans_state(&self, set: SensorSet) -> bool {
        let n = self.state_dim();
        let cols: usize = set_members(set).filter(|&k| k < self.sensor_count()).map(|k| self.observable_bases[k].ncols()).sum();
        if cols < n {
            return false;
        }
        let mut m = DMatrix::zeros(n, cols);
        let mut c = 0;
        for k in set_members(set).filter(|&k| k < self.sensor_count()) {
            let b = &self.observable_bases[k];
            m.view_mut((0, c), (n, b.ncols())).copy_from(b);
            c += b.ncols();
        }
        numerical_rank(&m) == n
    }
}

/// Orthonormal basis of the observable subspace of (A, C): the right singular vectors of the
/// observability matrix with singular values above the rank tolerance.
fn observable_subspace_basis(a: &DMatrix<f64>, c: &DMatrix<f64>) -> DMatrix<f64> {
    let om = crate::observability::observability_matrix(a, c);
    let svd = om.svd(false, true);
    let v_t = svd.v_t.expect("requested V");
    let max = svd.singular_values.iter().cloned().fold(0.0, f64::max);
    let keep: Vec<usize> = (0..svd.singular_values.len()).filter(|&i| max > 0.0 && svd.singular_values[i] > RANK_TOLERANCE * max).collect();
    DMatrix::from_fn(a.nrows(), keep.len(), |r, k| v_t[(keep[k], r)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::lambda_max;
    use crate::exogenous::ExogenousModel;
    use crate::sensors::{per_drone_sensor, set_of, PAPER_REDUCED_ROWS};

    pub(crate) fn paper_model() -> TeamModel {
        let p = ExogenousModel::cyclic_pursuit(5, std::f64::consts::PI / 5.0).unwrap();
        let sensors = PAPER_REDUCED_ROWS.iter().map(|h| per_drone_sensor(h, 5)).collect();
        TeamModel::new(p.a, sensors, 1.0).unwrap()
    }

    #[test]
    fn table_agrees_with_direct_rank_test_and_gramian_definiteness() {
        let m = paper_model();
        for set in 0..32u32 {
            let table = m.is_set_observable(set);
            assert_eq!(table, m.is_set_observable_direct(set), "set {set:05b}");
            // Positive definiteness of Σ Θ_k, with a relative eigenvalue tolerance of 1e-9.
            let g = m.robot_gramian(set);
            let pd = set != 0 && lambda_min(&g) > 1e-9 * lambda_max(&g);
            assert_eq!(table, pd, "set {set:05b}: λ_min = {}", lambda_min(&g));
        }
    }

    #[test]
    fn observability_is_monotone_in_the_sensor_set() {
        let m = paper_model();
        for set in 0..32u32 {
            for k in 0..5 {
                if m.is_set_observable(set) {
                    assert!(m.is_set_observable(set | (1 << k)));
                }
            }
        }
    }

    #[test]
    fn no_single_paper_sensor_is_observable_and_z_rows_need_a_horizontal_partner() {
        let m = paper_model();
        for k in 0..5 {
            assert!(!m.is_set_observable(1 << k), "sensor {}", k + 1);
        }
        // ĥ3 sees only heights; ĥ2 sees only y: together x stays hidden; with ĥ1 all is seen.
        assert!(!m.is_set_observable(set_of([1, 2])));
        assert!(m.is_set_observable(set_of([0, 1, 2])));
        let sets = m.observable_sensor_sets();
        for w in sets.windows(2) {
            assert!(w[0].count_ones() <= w[1].count_ones());
        }
    }

    #[test]
    fn one_hop_gramian_counts_neighbour_multiplicity() {
        let m = paper_model();
        let g = Graph::from_edges(3, &[(0, 1), (1, 2)]).unwrap();
        let gamma = [set_of([0]), set_of([0, 2]), set_of([1])];
        // [ĀΓ]_1· = counts over N̄(1) = {0,1,2}: sensor 0 twice, sensors 1, 2 once.
        let expected = m.sensor_gramian(0) * 2.0 + m.sensor_gramian(1) + m.sensor_gramian(2);
        assert!((m.one_hop_gramian(&g, &gamma, 1) - &expected).norm() < 1e-12 * expected.norm());
        // Kronecker form (ĀΓ ⊗ I)[Θ_1; …] gives the same for every robot.
        let abar = g.closed_adjacency();
        let gamma_m = DMatrix::from_fn(3, 5, |i, k| if gamma[i] & (1 << k) != 0 { 1.0 } else { 0.0 });
        let counts = abar * gamma_m;
        for i in 0..3 {
            let o = (0..5).fold(DMatrix::zeros(15, 15), |acc, k| acc + m.sensor_gramian(k) * counts[(i, k)]);
            assert!((m.one_hop_gramian(&g, &gamma, i) - o).norm() < 1e-12);
        }
        assert!(m.robot_oho(&g, &gamma, 1));
        assert!(!m.robot_oho(&g, &gamma, 0));
        // Robot 2 sees {ĥ1, ĥ3} from robot 1 and ĥ2 itself: observable; robot 0 lacks ĥ2.
        assert_eq!(m.robots_without_oho(&g, &gamma), vec![0]);
        assert!(m.objective(&g, &gamma).is_none());
        assert!(m.collectively_observable(&gamma));
    }

    #[test]
    fn objective_is_mean_trace_of_inverse() {
        let m = paper_model();
        let g = Graph::complete(3).unwrap();
        let gamma = [set_of([0]), set_of([2]), set_of([1, 3])];
        let o = m.one_hop_gramian(&g, &gamma, 0);
        let direct = o.try_inverse().unwrap().trace();
        let j = m.objective(&g, &gamma).unwrap();
        assert!((j - direct).abs() < 1e-9 * direct, "complete graph: every O_i is the same");
        assert!(m.robot_lambda_min(&g, &gamma, 0) > 0.0);
    }

    #[test]
    fn rejects_bad_catalogues() {
        let a = DMatrix::zeros(3, 3);
        assert_eq!(TeamModel::new(a.clone(), vec![], 1.0).unwrap_err(), TeamError::SensorCount(0));
        assert!(matches!(TeamModel::new(a.clone(), vec![DMatrix::zeros(1, 2)], 1.0), Err(TeamError::SensorColumns { .. })));
        assert_eq!(TeamModel::new(a, vec![DMatrix::zeros(1, 3)], -1.0).unwrap_err(), TeamError::BadHorizon(-1.0));
    }
}
