//! The agent's per-tick logic, free of IPC: fault detection from missing sensor data, the choice of
//! fused neighbours, the Kalman update with own and shared rows, the robot's effective one-hop
//! observability, and the FCBF command. The `robot_agent` process is a thin shell around it.
//!
//! A robot's *position* for the Δ-disk graph is its controller's projection point (body centre plus
//! `projection_distance` along the heading), everywhere in resmon, so that the FCBF's guarantee
//! on projection points is exactly the communication condition.

use crate::controller::{
    projection_point, si_to_unicycle, Arena, ControlMode, FcbfController, FcbfParams, UnicycleLimits,
};
use crate::estimator::KalmanFilter;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::collections::HashMap;
use nalgebra::{DMatrix, DVector};
use team_model::graph::{bits, distance};
use team_model::linalg::{lambda_min, stack_rows};
use team_model::sensors::{set_members, SensorSet};
use team_model::{Graph, Scenario, TeamModel};
use thiserror::Error;

/// A healthy sensor without data this many ticks in a row is declared failed.
pub const FAULT_DEBOUNCE_TICKS: u64 = 3;
/// An unacknowledged fault report is sent again after this many ticks.
pub const REPORT_RETRY_TICKS: u64 = 10;

/// Robot `me`'s Kalman prior (0-based): x̂₀ drawn from N(x₀, σ₀² I) and P₀ = σ₀² I, σ₀ the
/// scenario's `team.initial_estimate_std`. The draw is fixed by the scenario's seed and the robot
/// (its own ChaCha stream, apart from the world's stream 0), so a run is reproducible and each
/// robot starts from its own guess of the swarm.
pub fn kalman_prior(s: &Scenario, me: usize) -> (DVector<f64>, DMatrix<f64>) {
    let std = s.file.team.initial_estimate_std;
    let mut rng = ChaCha8Rng::seed_from_u64(s.file.team.seed);
    rng.set_stream(1 + me as u64);
    let x0 = DVector::from_iterator(s.initial_state.len(), s.initial_state.iter().map(|&x| x + std * rng.sample::<f64, _>(StandardNormal)));
    let n = x0.len();
    (x0, prior_covariance(std, n))
}

/// P₀ = σ₀² I, also the covariance a restarted estimator starts from.
fn prior_covariance(std: f64, n: usize) -> DMatrix<f64> {
    DMatrix::identity(n, n) * std.powi(2)
}

/// Robot `me`'s Kalman filter at the start of a run: the process discretised at the scenario's
/// time step, Q = σ_w² I, and the prior of [`kalman_prior`].
pub fn kalman_filter(s: &Scenario, me: usize) -> Result<KalmanFilter, AgentError> {
    let (ad, bd) = s.exogenous.discretise(s.file.team.time_step)?;
    let n = s.team.state_dim();
    let q = DMatrix::identity(n, n) * s.file.exogenous.process_noise_std.powi(2);
    let (x0, p0) = kalman_prior(s, me);
    Ok(KalmanFilter::new(ad, bd, q, x0, p0)?)
}

/// The measurement noise σ the filter assumes: a noiseless scenario still needs a positive R.
pub fn measurement_std(s: &Scenario) -> f64 {
    s.file.exogenous.measurement_noise_std.max(1e-6)
}

/// The FCBF controller for the scenario's Δ and arena.
pub fn fcbf_controller(s: &Scenario) -> Result<FcbfController, AgentError> {
    let t = &s.file.team;
    let [x_min, x_max, y_min, y_max] = t.arena;
    let params = FcbfParams { delta: t.communication_range, arena: Arena { x_min, x_max, y_min, y_max }, ..FcbfParams::default() };
    Ok(FcbfController::new(params)?)
}

#[derive(Debug, Error)]
pub enum AgentError {
    #[error("robot {robot} is not in the scenario's team 1..={count}")]
    UnknownRobot { robot: usize, count: usize },
    #[error("cannot set up the estimator: {0}")]
    Estimator(#[from] crate::estimator::EstimatorError),
    #[error("cannot set up the controller: {0}")]
    Controller(#[from] crate::controller::ControllerError),
    #[error("cannot discretise the process: {0}")]
    Process(#[from] team_model::exogenous::ExogenousError),
}

/// Rows one robot measured in one tick (its own, or a neighbour's shared ones).
#[derive(Debug, Clone, PartialEq)]
pub struct Rows {
    pub robot: usize,
    pub sensors: SensorSet,
    pub values: Vec<f64>,
}

/// The desired graph in force, as the base station last published it.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphInForce {
    pub epoch: u64,
    pub graph: Graph,
    pub resources: Vec<SensorSet>,
    pub alive: u128,
}

/// A fault report to send (again).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct OutgoingReport {
    pub sensor: usize,
    pub detected_tick: u64,
    pub report_id: u64,
}

#[derive(Debug, Clone, Copy)]
struct PendingReport {
    report: OutgoingReport,
    last_sent: Option<u64>,
}

/// What an agent must not forget across a crash: its fault detection and the reports the base
/// station has not acknowledged (saved under RUN_DIR/data/ whenever it changes).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AgentState {
    pub robot: usize,
    pub believed_healthy: SensorSet,
    pub missing_for: Vec<u64>,
    pub pending: Vec<OutgoingReport>,
    pub next_report_id: u64,
}

/// What an agent does at the end of a tick.
#[derive(Debug, Clone, PartialEq)]
pub struct TickOutcome {
    pub v: f64,
    pub omega: f64,
    pub mode: ControlMode,
    pub oho: bool,
    pub lambda_min: f64,
    pub neighbours_heard: u128,
    pub reports: Vec<OutgoingReport>,
}

pub struct AgentCore {
    me: usize,
    /// σ₀ of the Kalman prior, for a restart.
    prior_std: f64,
    delta: f64,
    dt: f64,
    meas_std: f64,
    leader: team_model::scenario::LeaderInput,
    model: TeamModel,
    kf: KalmanFilter,
    controller: FcbfController,
    limits: UnicycleLimits,
    believed_healthy: SensorSet,
    missing_for: Vec<u64>,
    pending: Vec<PendingReport>,
    next_report_id: u64,
    in_force: GraphInForce,
    last_tick: Option<u64>,
    qp_fallbacks: u64,
    /// λ_min(O_i) by the count of each sensor type fused: the set of fused sensors changes
    /// rarely, and the eigenvalue solve was a fifth of `finish_tick`.
    lambda_min_by_counts: HashMap<Vec<u32>, f64>,
}

/// Entries of the λ_min cache before it is cleared (a team sees a handful of sensor counts).
const LAMBDA_CACHE_CAPACITY: usize = 1024;

impl AgentCore {
    /// The agent of robot `me` (0-based) in scenario `s`, starting from the scenario's graph.
    pub fn new(s: &Scenario, me: usize) -> Result<Self, AgentError> {
        let count = s.robot_count();
        if me >= count {
            return Err(AgentError::UnknownRobot { robot: me + 1, count });
        }
        let t = &s.file.team;
        let sensor_count = s.team.sensor_count();
        Ok(Self {
            me,
            prior_std: t.initial_estimate_std,
            delta: t.communication_range,
            dt: t.time_step,
            meas_std: measurement_std(s),
            leader: s.leader_input(),
            model: s.team.clone(),
            kf: kalman_filter(s, me)?,
            controller: fcbf_controller(s)?,
            limits: UnicycleLimits::default(),
            believed_healthy: s.initial_resources[me],
            missing_for: vec![0; sensor_count],
            pending: Vec::new(),
            next_report_id: 1,
            in_force: GraphInForce { epoch: 0, graph: s.initial_graph.clone(), resources: s.initial_resources.clone(), alive: all_robots(count) },
            last_tick: None,
            qp_fallbacks: 0,
            lambda_min_by_counts: HashMap::new(),
        })
    }

    pub fn robot(&self) -> usize {
        self.me
    }

    pub fn epoch(&self) -> u64 {
        self.in_force.epoch
    }

    pub fn estimate(&self) -> &DVector<f64> {
        self.kf.state()
    }

    pub fn believed_healthy(&self) -> SensorSet {
        self.believed_healthy
    }

    pub fn qp_fallbacks(&self) -> u64 {
        self.qp_fallbacks
    }

    pub fn unacked_reports(&self) -> usize {
        self.pending.len()
    }

    /// Adopts a newer desired graph; older or equal epochs are ignored. The base station's Γ
    /// also tells a restarted agent which of its sensors have already been declared failed.
    pub fn adopt_graph(&mut self, g: GraphInForce) -> bool {
        if !self.would_adopt(g.epoch) {
            return false;
        }
        if let Some(&mine) = g.resources.get(self.me) {
            self.believed_healthy &= mine;
        }
        self.in_force = g;
        true
    }

    /// Whether [`Self::adopt_graph`] would adopt a graph of `epoch` (newer than the one in
    /// force, or anything while the scenario's initial graph is in force). The base station
    /// republishes the graph every tick; only a new epoch is worth converting.
    pub fn would_adopt(&self, epoch: u64) -> bool {
        epoch > self.in_force.epoch || self.in_force.epoch == 0
    }

    /// The state to persist; `restore` brings it back after a restart.
    pub fn state(&self) -> AgentState {
        AgentState {
            robot: self.me,
            believed_healthy: self.believed_healthy,
            missing_for: self.missing_for.clone(),
            pending: self.pending.iter().map(|p| p.report).collect(),
            next_report_id: self.next_report_id,
        }
    }

    /// Restores a saved state (ignored if it belongs to another robot or catalogue). Pending
    /// reports are sent again at the next tick.
    pub fn restore(&mut self, st: &AgentState) -> bool {
        if st.robot != self.me || st.missing_for.len() != self.missing_for.len() {
            return false;
        }
        self.believed_healthy &= st.believed_healthy;
        self.missing_for = st.missing_for.clone();
        self.pending = st.pending.iter().map(|&report| PendingReport { report, last_sent: None }).collect();
        self.next_report_id = self.next_report_id.max(st.next_report_id);
        true
    }

    /// Restarts the estimator from an estimate recorded at `tick` (the prior covariance again).
    pub fn restore_estimate(&mut self, tick: u64, estimate: &[f64]) -> bool {
        if estimate.len() != self.model.state_dim() || estimate.iter().any(|v| !v.is_finite()) {
            return false;
        }
        let n = estimate.len();
        let p0 = prior_covariance(self.prior_std, n);
        if self.kf.reset(DVector::from_column_slice(estimate), p0).is_err() {
            return false;
        }
        self.last_tick = Some(tick);
        true
    }

    /// The base station acknowledged a report.
    pub fn acknowledge(&mut self, sensor: usize, report_id: u64) {
        self.pending.retain(|p| !(p.report.sensor == sensor && p.report.report_id == report_id));
    }

    /// The rows this robot shares this tick: the data of the sensors it still believes healthy.
    /// Also runs fault detection on the readings (a sensor silent for `FAULT_DEBOUNCE_TICKS`).
    pub fn observe_own(&mut self, tick: u64, with_data: SensorSet, rows: &[f64]) -> Rows {
        for k in set_members(self.believed_healthy) {
            if with_data & (1 << k) != 0 {
                self.missing_for[k] = 0;
                continue;
            }
            self.missing_for[k] += 1;
            if self.missing_for[k] >= FAULT_DEBOUNCE_TICKS {
                self.believed_healthy &= !(1 << k);
                let report = OutgoingReport { sensor: k, detected_tick: tick + 1 - FAULT_DEBOUNCE_TICKS, report_id: self.next_report_id };
                self.next_report_id += 1;
                self.pending.push(PendingReport { report, last_sent: None });
            }
        }
        // Keep only the rows of sensors both producing data and believed healthy.
        let share = with_data & self.believed_healthy;
        let mut values = Vec::new();
        let mut offset = 0;
        for k in set_members(with_data) {
            let r = self.model.sensor_matrix(k).nrows();
            if share & (1 << k) != 0 {
                if let Some(chunk) = rows.get(offset..offset + r) {
                    values.extend_from_slice(chunk);
                }
            }
            offset += r;
        }
        Rows { robot: self.me, sensors: share, values }
    }

    /// This robot's neighbours in the desired graph in force (bit j = robot index j): the only
    /// robots whose measurements it may fuse.
    pub fn graph_neighbours(&self) -> u128 {
        self.in_force.graph.neighbours(self.me).fold(0u128, |m, j| m | 1u128 << j)
    }

    /// Neighbours whose measurements this robot fuses at these poses: neighbours in the desired
    /// graph in force, within Δ of it, and alive.
    pub fn fused_neighbours(&self, poses: &[[f64; 3]]) -> Vec<usize> {
        let d = self.controller.params().projection_distance;
        let me = projection_point(poses[self.me], d);
        self.in_force
            .graph
            .neighbours(self.me)
            .filter(|&j| j < poses.len() && self.in_force.alive & (1u128 << j) != 0)
            .filter(|&j| distance(me, projection_point(poses[j], d)) <= self.delta)
            .collect()
    }

    /// Number of measurement rows a message with this sensor set must carry.
    pub fn rows_for(&self, sensors: SensorSet) -> usize {
        set_members(sensors).filter(|&k| k < self.model.sensor_count()).map(|k| self.model.sensor_matrix(k).nrows()).sum()
    }

    /// Ends the tick: Kalman predict/update with own and fused rows, effective OHO and λ_min, the
    /// FCBF command for the desired graph, and the fault reports to send now.
    pub fn finish_tick(&mut self, tick: u64, poses: &[[f64; 3]], own: &Rows, fused: &[Rows]) -> TickOutcome {
        if let Some(prev) = self.last_tick {
            // Predict over every tick since the last one (one, unless ticks were missed).
            for k in prev..tick {
                let u = DVector::from_element(1, self.leader.at(k as f64 * self.dt));
                let _ = self.kf.predict(&u);
            }
        }
        self.last_tick = Some(tick);

        let mut fused_set = own.sensors;
        let mut counts = vec![0u32; self.model.sensor_count()];
        let sensor_types = counts.len();
        let mut count = |sensors: SensorSet| set_members(sensors).filter(|&k| k < sensor_types).for_each(|k| counts[k] += 1);
        count(own.sensors);
        let mut heard = 1u128 << self.me;
        let mut blocks: Vec<&DMatrix<f64>> = Vec::new();
        let mut z = Vec::new();
        for r in std::iter::once(own).chain(fused.iter()) {
            if self.rows_for(r.sensors) != r.values.len() {
                continue; // malformed rows never reach the filter
            }
            if r.robot != self.me {
                heard |= 1u128 << r.robot;
                fused_set |= r.sensors;
                count(r.sensors);
            }
            for k in set_members(r.sensors) {
                blocks.push(self.model.sensor_matrix(k));
            }
            z.extend_from_slice(&r.values);
        }
        if !z.is_empty() {
            let h = stack_rows(&blocks, self.model.state_dim());
            let _ = self.kf.update(&h, &DVector::from_vec(z), self.meas_std);
        }
        let oho = self.model.is_set_observable(fused_set);

        let desired: Vec<usize> = self.in_force.graph.neighbours(self.me).filter(|&j| j < poses.len() && self.in_force.alive & (1u128 << j) != 0).collect();
        let (v, omega, mode) = match self.controller.compute(self.me, poses, &desired) {
            Ok(out) => match si_to_unicycle(out.u, poses[self.me][2], self.controller.params().projection_distance, self.limits) {
                Ok((v, w)) => (v, w, out.mode),
                Err(_) => (0.0, 0.0, ControlMode::Stopped),
            },
            Err(_) => (0.0, 0.0, ControlMode::Stopped),
        };
        if mode != ControlMode::Nominal {
            self.qp_fallbacks += 1;
        }

        let mut reports = Vec::new();
        for p in &mut self.pending {
            if p.last_sent.is_none_or(|t| tick >= t + REPORT_RETRY_TICKS) {
                p.last_sent = Some(tick);
                reports.push(p.report);
            }
        }
        let lambda_min = self.fused_lambda_min(counts);
        TickOutcome { v, omega, mode, oho, lambda_min, neighbours_heard: heard & !(1u128 << self.me), reports }
    }

    /// λ_min of O_i = Σ_k counts[k] Θ_k, the Gramian of the sensors fused (cached).
    fn fused_lambda_min(&mut self, counts: Vec<u32>) -> f64 {
        if let Some(&l) = self.lambda_min_by_counts.get(&counts) {
            return l;
        }
        let n = self.model.state_dim();
        let gram = counts.iter().enumerate().fold(DMatrix::zeros(n, n), |acc, (k, &c)| acc + self.model.robot_gramian(1 << k) * c as f64);
        let l = lambda_min(&gram);
        if self.lambda_min_by_counts.len() >= LAMBDA_CACHE_CAPACITY {
            self.lambda_min_by_counts.clear();
        }
        self.lambda_min_by_counts.insert(counts, l);
        l
    }
}

pub use team_model::graph::all_robots;

/// Robots of a bitmask, ascending.
pub fn robots_of(mask: u128) -> impl Iterator<Item = usize> {
    bits(mask)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Scenario {
        team_model::embedded::paper()
    }

    #[test]
    fn each_robot_starts_from_its_own_draw_of_the_prior_with_the_prior_spread() {
        let s = paper();
        let x0 = DVector::from_vec(s.initial_state.clone());
        let priors: Vec<_> = (0..s.robot_count()).map(|me| kalman_prior(&s, me)).collect();
        let errors: Vec<f64> = priors.iter().flat_map(|(x, _)| (x - &x0).iter().copied().collect::<Vec<_>>()).collect();
        // 9 robots × 15 states: the sample spread of N(0, 0.1²) is within ±25 % with near certainty.
        let spread = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        assert!((spread - 0.1).abs() < 0.025, "spread {spread}");
        assert!(priors[0].0 != priors[1].0, "two robots drew the same prior");
        assert_eq!(kalman_prior(&s, 3).0, priors[3].0, "the seed and the robot fix the draw");
        assert_eq!(priors[0].1, DMatrix::identity(x0.len(), x0.len()) * (0.1 * 0.1), "P₀ = σ₀² I");
        let mut other = s.clone();
        other.file.team.seed += 1;
        assert!(kalman_prior(&other, 0).0 != priors[0].0, "another seed, another draw");
        other.file.team.initial_estimate_std = 0.0;
        assert_eq!(kalman_prior(&other, 0).0, x0, "σ₀ = 0 starts at the truth");
    }

    #[test]
    fn detects_a_silent_sensor_after_the_debounce_and_retries_until_acknowledged() {
        let s = paper();
        let mut a = AgentCore::new(&s, 6).unwrap(); // robot 7, sensor 4 only
        let poses = s.initial_poses();
        let rows = vec![0.0; 5];
        for t in 0..150 {
            let own = a.observe_own(t, 1 << 3, &rows);
            assert_eq!(own.sensors, 1 << 3);
            assert!(a.finish_tick(t, &poses, &own, &[]).reports.is_empty());
        }
        let mut sent = Vec::new();
        for t in 150..175 {
            let own = a.observe_own(t, 0, &[]);
            sent.extend(a.finish_tick(t, &poses, &own, &[]).reports.into_iter().map(|r| (t, r)));
        }
        // Declared at tick 152 (third silent tick), dated 150, re-sent every 10 ticks.
        assert_eq!(sent.iter().map(|(t, _)| *t).collect::<Vec<_>>(), vec![152, 162, 172]);
        assert!(sent.iter().all(|(_, r)| r.sensor == 3 && r.detected_tick == 150 && r.report_id == 1));
        assert_eq!(a.believed_healthy(), 0);
        a.acknowledge(3, 1);
        let own = a.observe_own(182, 0, &[]);
        assert!(a.finish_tick(182, &poses, &own, &[]).reports.is_empty());
        assert_eq!(a.unacked_reports(), 0);
    }

    #[test]
    fn fuses_only_desired_neighbours_within_range() {
        let s = paper();
        let a = AgentCore::new(&s, 7).unwrap(); // robot 8: neighbours 1, 2, 7
        let mut poses = s.initial_poses();
        assert_eq!(a.fused_neighbours(&poses), vec![0, 1, 6]);
        poses[6] = [1.5, -0.9, 0.0]; // robot 7 drives out of range
        assert_eq!(a.fused_neighbours(&poses), vec![0, 1]);
    }

    #[test]
    fn lambda_min_is_that_of_the_fused_robots_gramians_every_tick() {
        // Independent computation: the sum of each fused robot's Gramian over its sensor set,
        // as eq. (one_hop_obser_gram_cnstrct) builds O_i; the cached value must stay equal.
        let s = paper();
        let mut a = AgentCore::new(&s, 7).unwrap(); // robot 8 has sensor 1
        let poses = s.initial_poses();
        let robot7 = Rows { robot: 6, sensors: 1 << 3, values: vec![1.0; 5] };
        let robot2 = Rows { robot: 1, sensors: 1 << 2, values: vec![1.0; 5] };
        let expected = |sets: &[SensorSet]| lambda_min(&sets.iter().fold(DMatrix::zeros(15, 15), |acc, &set| acc + s.team.robot_gramian(set)));
        for t in 0..3 {
            let own = a.observe_own(t, 0b1, &[0.0; 5]);
            let got = a.finish_tick(t, &poses, &own, &[robot7.clone(), robot2.clone()]).lambda_min;
            let want = expected(&[0b1, 1 << 3, 1 << 2]);
            assert!(want > 0.0, "robots 2, 7 and 8 together observe the process");
            assert!((got - want).abs() <= 1e-12 * want.abs().max(1.0), "tick {t}: {got} vs {want}");
        }
        let own = a.observe_own(3, 0b1, &[0.0; 5]);
        let alone = a.finish_tick(3, &poses, &own, &[]).lambda_min;
        assert!((alone - expected(&[0b1])).abs() <= 1e-12, "{alone}");
    }

    #[test]
    fn effective_oho_follows_what_was_fused() {
        let s = paper();
        let mut a = AgentCore::new(&s, 7).unwrap(); // robot 8 has sensor 1
        let poses = s.initial_poses();
        let own = a.observe_own(0, 0b1, &[0.0; 5]);
        let alone = a.finish_tick(0, &poses, &own, &[]);
        assert!(!alone.oho, "sensor 1 alone does not observe heights");
        let robot7 = Rows { robot: 6, sensors: 1 << 3, values: vec![1.0; 5] };
        let robot2 = Rows { robot: 1, sensors: 1 << 2, values: vec![1.0; 5] };
        let own = a.observe_own(1, 0b1, &[0.0; 5]);
        let both = a.finish_tick(1, &poses, &own, &[robot7, robot2.clone()]);
        assert!(both.oho && both.lambda_min > 0.0);
        assert_eq!(both.neighbours_heard, (1 << 6) | (1 << 1));
        // Malformed rows (wrong length) are not fused: sensors 1 and 3 (robots 8, 2) are not enough,
        // as after the paper's failure 1.
        let bad = Rows { robot: 6, sensors: 1 << 3, values: vec![1.0; 4] };
        let own = a.observe_own(2, 0b1, &[0.0; 5]);
        assert!(!a.finish_tick(2, &poses, &own, &[bad, robot2]).oho);
    }

    #[test]
    fn a_restored_agent_resends_unacknowledged_reports_with_their_original_tick() {
        let s = paper();
        let poses = s.initial_poses();
        let mut a = AgentCore::new(&s, 6).unwrap();
        for t in 150..153 {
            let own = a.observe_own(t, 0, &[]);
            let _ = a.finish_tick(t, &poses, &own, &[]);
        }
        let saved = serde_json::to_string(&a.state()).unwrap();
        // The process dies; a new one restores the saved state.
        let mut b = AgentCore::new(&s, 6).unwrap();
        assert!(b.restore(&serde_json::from_str(&saved).unwrap()));
        assert!(b.restore_estimate(152, a.estimate().as_slice()));
        let own = b.observe_own(153, 0, &[]);
        let out = b.finish_tick(153, &poses, &own, &[]);
        assert_eq!(out.reports, vec![OutgoingReport { sensor: 3, detected_tick: 150, report_id: 1 }]);
        assert_eq!(b.believed_healthy(), 0);
        assert!(!AgentCore::new(&s, 5).unwrap().restore(&b.state()), "another robot's state is refused");
    }

    #[test]
    fn the_base_stations_resources_tell_a_restarted_agent_its_failed_sensors() {
        let s = paper();
        let mut a = AgentCore::new(&s, 2).unwrap(); // robot 3: sensors 2, 3, 5
        let mut resources = s.initial_resources.clone();
        resources[2] = 0b10100; // sensor 2 failed
        a.adopt_graph(GraphInForce { epoch: 5, graph: s.initial_graph.clone(), resources, alive: all_robots(9) });
        assert_eq!(a.believed_healthy(), 0b10100);
    }

    #[test]
    fn newer_graphs_replace_older_ones_only() {
        let s = paper();
        let mut a = AgentCore::new(&s, 0).unwrap();
        let g = |epoch| GraphInForce { epoch, graph: Graph::complete(9).unwrap(), resources: s.initial_resources.clone(), alive: all_robots(9) };
        assert!(a.adopt_graph(g(3)));
        assert!(!a.adopt_graph(g(2)));
        assert!(!a.adopt_graph(g(3)));
        assert_eq!(a.epoch(), 3);
        assert!(AgentCore::new(&s, 9).is_err());
    }
}

#[cfg(test)]
mod reference_point_tests {
    #[test]
    fn controller_projection_is_the_team_reference_point() {
        let d = crate::controller::FcbfParams::default().projection_distance;
        assert_eq!(d, team_model::graph::ROBOT_REFERENCE_OFFSET);
        let pose = [0.3, -0.2, 1.1];
        assert_eq!(crate::controller::projection_point(pose, d), team_model::graph::reference_point(pose));
    }
}
