//! The simulated world, free of IPC: the quadrotor swarm (exact discretisation of A_e, B_e, the
//! leader's sinusoidal input, process noise), the ground robots' unicycle bodies with the
//! Robotarium's limits and a command watchdog, and the simulated sensors with their failures.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use team_model::sensors::{set_members, SensorSet};
use team_model::scenario::{LeaderInput, ROBOTARIUM_MAX_ANGULAR_VELOCITY, ROBOTARIUM_MAX_LINEAR_VELOCITY};
use team_model::Scenario;
use thiserror::Error;

/// A body whose last command is older than this many ticks stops, as a real robot's watchdog.
pub const COMMAND_WATCHDOG_TICKS: u64 = 5;

#[derive(Debug, Error)]
pub enum WorldError {
    #[error("cannot discretise the process: {0}")]
    Process(#[from] team_model::exogenous::ExogenousError),
    #[error("robot {0} is outside the team 1..={1}")]
    UnknownRobot(usize, usize),
    #[error("velocity command for robot {robot} is not finite: v = {v}, ω = {omega}")]
    NonFiniteCommand { robot: usize, v: f64, omega: f64 },
}

/// Sensor data one robot produces in one tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Readings {
    /// Sensors that produced data (the healthy ones).
    pub sensors: SensorSet,
    /// Their rows r_k e + noise, concatenated in ascending sensor order.
    pub rows: Vec<f64>,
}

#[derive(Debug, Clone, Copy)]
struct Command {
    v: f64,
    omega: f64,
    tick: u64,
}

pub struct World {
    tick: u64,
    dt: f64,
    ad: DMatrix<f64>,
    bd: DMatrix<f64>,
    leader: LeaderInput,
    state: DVector<f64>,
    process_noise: Normal<f64>,
    measurement_noise: Normal<f64>,
    sensors: Vec<DMatrix<f64>>,
    healthy: Vec<SensorSet>,
    failures: Vec<(u64, usize, usize)>,
    poses: Vec<[f64; 3]>,
    commands: Vec<Option<Command>>,
    rng: ChaCha8Rng,
}

impl World {
    pub fn from_scenario(s: &Scenario) -> Result<Self, WorldError> {
        let dt = s.file.team.time_step;
        let (ad, bd) = s.exogenous.discretise(dt)?;
        let p = &s.file.exogenous;
        let n = s.robot_count();
        Ok(Self {
            tick: 0,
            dt,
            ad,
            bd,
            leader: s.leader_input(),
            state: DVector::from_vec(s.initial_state.clone()),
            // Validated non-negative and finite, so Normal::new cannot fail; fall back to noiseless.
            process_noise: Normal::new(0.0, p.process_noise_std).unwrap_or(Normal::new(0.0, 0.0).expect("σ = 0")),
            measurement_noise: Normal::new(0.0, p.measurement_noise_std).unwrap_or(Normal::new(0.0, 0.0).expect("σ = 0")),
            sensors: (0..s.team.sensor_count()).map(|k| s.team.sensor_matrix(k).clone()).collect(),
            healthy: s.initial_resources.clone(),
            failures: s.failures(),
            poses: s.initial_poses(),
            commands: vec![None; n],
            rng: ChaCha8Rng::seed_from_u64(s.file.team.seed),
        })
    }

    pub fn tick(&self) -> u64 {
        self.tick
    }

    pub fn time(&self) -> f64 {
        self.tick as f64 * self.dt
    }

    pub fn state(&self) -> &DVector<f64> {
        &self.state
    }

    pub fn poses(&self) -> &[[f64; 3]] {
        &self.poses
    }

    pub fn healthy_sensors(&self) -> &[SensorSet] {
        &self.healthy
    }

    /// The leader's vertical speed u_e(t).
    pub fn leader_input(&self, t: f64) -> f64 {
        self.leader.at(t)
    }

    /// Switches off every sensor whose scheduled failure tick has come.
    fn apply_due_failures(&mut self) {
        for &(tick, robot, sensor) in &self.failures {
            if tick <= self.tick {
                self.healthy[robot] &= !(1 << sensor);
            }
        }
    }

    /// Every robot's readings for the current tick (failed sensors yield nothing). Draws the
    /// measurement noise in robot, then sensor, then row order, so a seed fixes every value.
    pub fn sense(&mut self) -> Vec<Readings> {
        self.apply_due_failures();
        let mut out = Vec::with_capacity(self.healthy.len());
        for i in 0..self.healthy.len() {
            let mut rows = Vec::new();
            for k in set_members(self.healthy[i]) {
                let clean = &self.sensors[k] * &self.state;
                rows.extend(clean.iter().map(|v| v + self.measurement_noise.sample(&mut self.rng)));
            }
            out.push(Readings { sensors: self.healthy[i], rows });
        }
        out
    }

    /// Records robot `robot`'s velocity command for tick `tick`.
    pub fn command(&mut self, robot: usize, tick: u64, v: f64, omega: f64) -> Result<(), WorldError> {
        let n = self.commands.len();
        let slot = self.commands.get_mut(robot).ok_or(WorldError::UnknownRobot(robot + 1, n))?;
        if !(v.is_finite() && omega.is_finite()) {
            return Err(WorldError::NonFiniteCommand { robot: robot + 1, v, omega });
        }
        *slot = Some(Command { v, omega, tick });
        Ok(())
    }

    /// Whether robot `robot`'s body is being commanded (its last command is recent enough).
    pub fn is_commanded(&self, robot: usize) -> bool {
        matches!(self.commands[robot], Some(c) if self.tick.saturating_sub(c.tick) < COMMAND_WATCHDOG_TICKS)
    }

    /// Advances one tick: e ← A_d e + B_d u_e(t) + w, and each body by the Robotarium's Euler
    /// unicycle step with clipped speeds; a body without recent commands stays still.
    pub fn step(&mut self) {
        let u = self.leader_input(self.time());
        let mut next = &self.ad * &self.state + &self.bd * u;
        for v in next.iter_mut() {
            *v += self.process_noise.sample(&mut self.rng);
        }
        self.state = next;
        for i in 0..self.poses.len() {
            let (v, omega) = match self.commands[i] {
                Some(c) if self.is_commanded(i) => (
                    c.v.clamp(-ROBOTARIUM_MAX_LINEAR_VELOCITY, ROBOTARIUM_MAX_LINEAR_VELOCITY),
                    c.omega.clamp(-ROBOTARIUM_MAX_ANGULAR_VELOCITY, ROBOTARIUM_MAX_ANGULAR_VELOCITY),
                ),
                _ => (0.0, 0.0),
            };
            let p = &mut self.poses[i];
            p[0] += v * p[2].cos() * self.dt;
            p[1] += v * p[2].sin() * self.dt;
            let heading = p[2] + omega * self.dt;
            p[2] = heading.sin().atan2(heading.cos());
        }
        self.tick += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Scenario {
        team_model::embedded::paper()
    }

    fn noiseless() -> Scenario {
        let mut f = paper().file;
        f.exogenous.process_noise_std = 0.0;
        f.exogenous.measurement_noise_std = 0.0;
        Scenario::from_file(f, "noiseless").unwrap()
    }

    #[test]
    fn swarm_follows_the_continuous_dynamics() {
        // Without noise, 30 ticks of the exact discretisation equal a fine RK4 integration of
        // ė = A e + B u_e(t) with the input held over each tick (zero-order hold).
        let s = noiseless();
        let mut w = World::from_scenario(&s).unwrap();
        let mut e = DVector::from_vec(s.initial_state.clone());
        let dt = s.file.team.time_step;
        for k in 0..30 {
            let u = 0.2 * (k as f64 * dt).sin();
            let h = dt / 200.0;
            for _ in 0..200 {
                let f = |x: &DVector<f64>| &s.exogenous.a * x + &s.exogenous.b * u;
                let k1 = f(&e);
                let k2 = f(&(&e + &k1 * (h / 2.0)));
                let k3 = f(&(&e + &k2 * (h / 2.0)));
                let k4 = f(&(&e + &k3 * h));
                e += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
            }
            w.sense();
            w.step();
        }
        let gap = (w.state() - &e).norm();
        assert!(gap < 1e-10, "{gap}");
    }

    #[test]
    fn failed_sensors_yield_no_data_from_their_tick() {
        let s = noiseless();
        let mut w = World::from_scenario(&s).unwrap();
        for _ in 0..150 {
            let r = w.sense();
            assert_eq!(r[6].sensors, 1 << 3, "robot 7 still has sensor 4 before tick 150");
            w.step();
        }
        let r = w.sense();
        assert_eq!(r[6].sensors, 0);
        assert!(r[6].rows.is_empty());
        // Noiseless rows are exactly r_k e: robot 4 has sensors 3 and 4 (5 rows each).
        let e = w.state().clone();
        assert_eq!(r[3].sensors, 0b1100);
        let expected: Vec<f64> = (s.team.sensor_matrix(2) * &e).iter().chain((s.team.sensor_matrix(3) * &e).iter()).cloned().collect();
        assert_eq!(r[3].rows, expected);
    }

    #[test]
    fn bodies_obey_limits_and_the_watchdog() {
        let s = paper();
        let mut w = World::from_scenario(&s).unwrap();
        let start = w.poses()[0];
        w.command(0, 0, 5.0, 0.0).unwrap(); // clipped to 0.2 m/s, heading 0 → +x
        w.step();
        assert!((w.poses()[0][0] - (start[0] + 0.2 * 0.033)).abs() < 1e-15);
        // No further commands: the body keeps the last one for a few ticks, then stops.
        for _ in 0..10 {
            w.step();
        }
        let stopped = w.poses()[0];
        w.step();
        assert_eq!(w.poses()[0], stopped);
        assert!(w.command(0, 11, f64::NAN, 0.0).is_err());
        assert!(w.command(42, 11, 0.0, 0.0).is_err());
    }

    #[test]
    fn same_seed_same_world() {
        let s = paper();
        let run = || {
            let mut w = World::from_scenario(&s).unwrap();
            let mut all = Vec::new();
            for _ in 0..20 {
                all.push(w.sense());
                w.step();
            }
            (all, w.state().clone())
        };
        assert_eq!(run(), run());
    }
}
