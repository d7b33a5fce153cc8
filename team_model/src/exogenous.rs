//! The exogenous process (Section "Application"): a swarm of N_d quadrotors whose horizontal
//! motion is cyclic pursuit rotated by R(θ) and whose vertical motion is leader–follower, the
//! leader (drone 1) climbing at u_e(t) = a·sin(ωt). State e = [x1,y1,z1, …, x_Nd,y_Nd,z_Nd].

use nalgebra::DMatrix;
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum ExogenousError {
    #[error("a cyclic-pursuit swarm needs at least 2 drones, got {0}")]
    TooFewDrones(usize),
    #[error("θ must be finite, got {0}")]
    BadTheta(f64),
    #[error("A_e must be square and non-empty, got {0}×{1}")]
    NotSquare(usize, usize),
    #[error("B_e must have {expected} rows (the state dimension), got {got}")]
    BadInputRows { expected: usize, got: usize },
    #[error("{0} contains a non-finite entry")]
    NonFinite(&'static str),
    #[error("the time step must be positive and finite, got {0}")]
    BadTimeStep(f64),
    #[error("exp(A_e·dt) cannot be computed in floating point for the time step {0:?} (too long for this process)")]
    DiscretisationOverflow(f64),
}

/// Continuous-time linear process ė = A_e e + B_e u_e (+ noise).
#[derive(Debug, Clone, PartialEq)]
pub struct ExogenousModel {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
}

impl ExogenousModel {
    /// An explicit (A_e, B_e), checked for shape and finiteness.
    pub fn explicit(a: DMatrix<f64>, b: DMatrix<f64>) -> Result<Self, ExogenousError> {
        if a.nrows() != a.ncols() || a.nrows() == 0 {
            return Err(ExogenousError::NotSquare(a.nrows(), a.ncols()));
        }
        if b.nrows() != a.nrows() {
            return Err(ExogenousError::BadInputRows { expected: a.nrows(), got: b.nrows() });
        }
        if a.iter().any(|v| !v.is_finite()) {
            return Err(ExogenousError::NonFinite("A_e"));
        }
        if b.iter().any(|v| !v.is_finite()) {
            return Err(ExogenousError::NonFinite("B_e"));
        }
        Ok(Self { a, b })
    }

    /// The paper's swarm, eqs. (follower) and (leader): drone i pursues drone i−1 in the plane
    /// through R(θ) and follows its height; the leader pursues drone N_d in the plane and its
    /// height is driven by the scalar input u_e (B_e = unit vector on z_1).
    pub fn cyclic_pursuit(drones: usize, theta: f64) -> Result<Self, ExogenousError> {
        if drones < 2 {
            return Err(ExogenousError::TooFewDrones(drones));
        }
        if !theta.is_finite() {
            return Err(ExogenousError::BadTheta(theta));
        }
        let n = 3 * drones;
        let (s, c) = theta.sin_cos();
        let r = [[c, -s], [s, c]];
        let mut a = DMatrix::zeros(n, n);
        for i in 0..drones {
            let pred = if i == 0 { drones - 1 } else { i - 1 };
            for row in 0..2 {
                for col in 0..2 {
                    a[(3 * i + row, 3 * pred + col)] += r[row][col];
                    a[(3 * i + row, 3 * i + col)] -= r[row][col];
                }
            }
            if i > 0 {
                a[(3 * i + 2, 3 * pred + 2)] = 1.0;
                a[(3 * i + 2, 3 * i + 2)] = -1.0;
            }
        }
        let mut b = DMatrix::zeros(n, 1);
        b[(2, 0)] = 1.0;
        Ok(Self { a, b })
    }

    pub fn state_dim(&self) -> usize {
        self.a.nrows()
    }

    pub fn input_dim(&self) -> usize {
        self.b.ncols()
    }

    /// Exact zero-order-hold discretisation: exp([[A, B], [0, 0]]·dt) = [[A_d, B_d], [0, I]].
    pub fn discretise(&self, dt: f64) -> Result<(DMatrix<f64>, DMatrix<f64>), ExogenousError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ExogenousError::BadTimeStep(dt));
        }
        let n = self.state_dim();
        let m = self.input_dim();
        let mut block = DMatrix::zeros(n + m, n + m);
        block.view_mut((0, 0), (n, n)).copy_from(&(&self.a * dt));
        block.view_mut((0, n), (n, m)).copy_from(&(&self.b * dt));
        let e = crate::linalg::checked_exp(&block).ok_or(ExogenousError::DiscretisationOverflow(dt))?;
        Ok((e.view((0, 0), (n, n)).into_owned(), e.view((0, n), (n, m)).into_owned()))
    }
}

/// Mean absolute estimation error per axis (x, y, z over the drones), or over the whole state
/// (all three the same) for an explicit process.
pub fn axis_errors(estimate: &[f64], truth: &[f64], drones: Option<usize>) -> [f64; 3] {
    let n = estimate.len().min(truth.len());
    match drones {
        Some(d) if d > 0 && n == 3 * d => {
            let mut e = [0.0; 3];
            for k in 0..n {
                e[k % 3] += (estimate[k] - truth[k]).abs() / d as f64;
            }
            e
        }
        _ => {
            let m = (0..n).map(|k| (estimate[k] - truth[k]).abs()).sum::<f64>() / n.max(1) as f64;
            [m; 3]
        }
    }
}

/// Initial drone state of the paper's experiment: drones evenly spaced on a circle (drone 1 at
/// angle 0), all at the same height.
pub fn circle_formation(drones: usize, radius: f64, center: [f64; 2], height: f64) -> Vec<f64> {
    let mut e = Vec::with_capacity(3 * drones);
    for i in 0..drones {
        let phi = 2.0 * std::f64::consts::PI * i as f64 / drones as f64;
        e.extend([center[0] + radius * phi.cos(), center[1] + radius * phi.sin(), height]);
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    #[test]
    fn pursuit_matrix_matches_equations() {
        let p = ExogenousModel::cyclic_pursuit(3, 0.3).unwrap();
        let e = DVector::from_vec(vec![1.0, 2.0, 3.0, -1.0, 0.5, 2.0, 0.0, -2.0, 1.0]);
        let de = &p.a * &e;
        let (s, c) = 0.3f64.sin_cos();
        // drone 2 (index 1) pursues drone 1
        let (dx, dy) = (1.0 - -1.0, 2.0 - 0.5);
        assert!((de[3] - (c * dx - s * dy)).abs() < 1e-15);
        assert!((de[4] - (s * dx + c * dy)).abs() < 1e-15);
        assert!((de[5] - (3.0 - 2.0)).abs() < 1e-15);
        // leader pursues drone 3 in the plane; its height only moves with the input
        let (dx, dy) = (0.0 - 1.0, -2.0 - 2.0);
        assert!((de[0] - (c * dx - s * dy)).abs() < 1e-15);
        assert!((de[1] - (s * dx + c * dy)).abs() < 1e-15);
        assert_eq!(de[2], 0.0);
        assert_eq!(p.b[(2, 0)], 1.0);
        assert_eq!(p.b.iter().filter(|&&v| v != 0.0).count(), 1);
    }

    #[test]
    fn discretisation_matches_fine_euler_integration() {
        let p = ExogenousModel::cyclic_pursuit(5, std::f64::consts::PI / 5.0).unwrap();
        let dt = 0.033;
        let (ad, bd) = p.discretise(dt).unwrap();
        // Integrate ė = A e + B u with a constant input by RK4 with 2000 sub-steps.
        let n = p.state_dim();
        let mut e = DVector::from_fn(n, |i, _| (i as f64 * 0.37).sin());
        let e0 = e.clone();
        let u = 0.7;
        let steps = 2000;
        let h = dt / steps as f64;
        let f = |x: &DVector<f64>| &p.a * x + &p.b * u;
        for _ in 0..steps {
            let k1 = f(&e);
            let k2 = f(&(&e + &k1 * (h / 2.0)));
            let k3 = f(&(&e + &k2 * (h / 2.0)));
            let k4 = f(&(&e + &k3 * h));
            e += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        let exact = &ad * e0 + &bd * u;
        assert!((exact - e).norm() < 1e-12);
    }

    #[test]
    fn rejects_bad_inputs() {
        assert_eq!(ExogenousModel::cyclic_pursuit(1, 0.1), Err(ExogenousError::TooFewDrones(1)));
        assert!(ExogenousModel::cyclic_pursuit(3, f64::NAN).is_err());
        assert!(ExogenousModel::explicit(DMatrix::zeros(2, 3), DMatrix::zeros(2, 1)).is_err());
        assert!(ExogenousModel::explicit(DMatrix::zeros(2, 2), DMatrix::zeros(3, 1)).is_err());
        let p = ExogenousModel::cyclic_pursuit(2, 0.1).unwrap();
        assert_eq!(p.discretise(0.0), Err(ExogenousError::BadTimeStep(0.0)));
    }

    #[test]
    fn circle_formation_places_leader_at_angle_zero() {
        let e = circle_formation(4, 0.85, [0.1, -0.2], 1.0);
        assert_eq!(e.len(), 12);
        assert!((e[0] - 0.95).abs() < 1e-15 && (e[1] + 0.2).abs() < 1e-15 && e[2] == 1.0);
        assert!((e[4] - (-0.2 + 0.85)).abs() < 1e-12);
    }
}
