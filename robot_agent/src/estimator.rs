//! The robot's standard (centralised-form) Kalman filter for the monitored process
//! `x[k+1] = Ad x[k] + Bd u[k] + w`, `w ~ N(0, Qd)`, observed through whatever measurement
//! rows are available this tick (own sensors plus neighbours' shared ones):
//! `z = C x + v`, `v ~ N(0, r² I)`. `C` changes from tick to tick and may be empty.

use nalgebra::{DMatrix, DVector};

/// Relative tolerance for the symmetry check of covariance inputs (`|M - Mᵀ| <= tol * max|M|`).
const SYMMETRY_TOLERANCE: f64 = 1e-9;
/// Relative tolerance for the PSD check of covariance inputs (`λ_min >= -tol * max|λ|`).
const PSD_TOLERANCE: f64 = 1e-9;

/// What is wrong with the data handed to the filter.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    #[error(
        "{name} has shape {actual_rows}x{actual_cols}, expected {expected_rows}x{expected_cols}"
    )]
    Dimension {
        name: &'static str,
        expected_rows: usize,
        expected_cols: usize,
        actual_rows: usize,
        actual_cols: usize,
    },
    #[error("{name} contains a non-finite value (NaN or infinity)")]
    NonFinite { name: &'static str },
    #[error("{name} is not a symmetric positive semidefinite matrix")]
    NotSymmetricPsd { name: &'static str },
    #[error("measurement standard deviation must be finite and > 0, got {0}")]
    BadMeasurementStd(f64),
    #[error("innovation covariance C P Cᵀ + r² I is not positive definite")]
    SingularInnovation,
}

/// Discrete-time linear Kalman filter with a time-varying measurement matrix.
#[derive(Debug, Clone)]
pub struct KalmanFilter {
    ad: DMatrix<f64>,
    bd: DMatrix<f64>,
    q: DMatrix<f64>,
    x: DVector<f64>,
    p: DMatrix<f64>,
}

impl KalmanFilter {
    /// `ad`: n×n state transition, `bd`: n×m input matrix (m may be 0), `q`: n×n process noise
    /// covariance, `x0`/`p0`: initial estimate and covariance.
    pub fn new(
        ad: DMatrix<f64>,
        bd: DMatrix<f64>,
        q: DMatrix<f64>,
        x0: DVector<f64>,
        p0: DMatrix<f64>,
    ) -> Result<Self, EstimatorError> {
        let n = ad.nrows();
        check_shape("Ad", &ad, n, n)?;
        check_finite("Ad", ad.as_slice())?;
        check_shape("Bd", &bd, n, bd.ncols())?;
        check_finite("Bd", bd.as_slice())?;
        check_covariance("Q", &q, n)?;
        check_vector_len("x0", &x0, n)?;
        check_finite("x0", x0.as_slice())?;
        check_covariance("P0", &p0, n)?;
        Ok(Self {
            ad,
            bd,
            q,
            x: x0,
            p: symmetrised(p0),
        })
    }

    /// Dimension of the process state.
    pub fn state_dim(&self) -> usize {
        self.ad.nrows()
    }

    /// Dimension of the process input.
    pub fn input_dim(&self) -> usize {
        self.bd.ncols()
    }

    /// Current state estimate.
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }

    /// Current estimate covariance (symmetric PSD).
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.p
    }

    /// Restarts the filter from a new prior (same dimension checks as [`KalmanFilter::new`]).
    pub fn reset(&mut self, x0: DVector<f64>, p0: DMatrix<f64>) -> Result<(), EstimatorError> {
        let n = self.state_dim();
        check_vector_len("x0", &x0, n)?;
        check_finite("x0", x0.as_slice())?;
        check_covariance("P0", &p0, n)?;
        self.x = x0;
        self.p = symmetrised(p0);
        Ok(())
    }

    /// Time update with the known process input `u` (length m).
    pub fn predict(&mut self, u: &DVector<f64>) -> Result<(), EstimatorError> {
        check_vector_len("u", u, self.input_dim())?;
        check_finite("u", u.as_slice())?;
        self.x = &self.ad * &self.x + &self.bd * u;
        self.p = symmetrised(&self.ad * &self.p * self.ad.transpose() + &self.q);
        Ok(())
    }

    /// Measurement update with the rows `C` (k×n, k may be 0: no-op), measurements `z` (length
    /// k) and a common measurement noise standard deviation. Uses the Joseph form, so `P` stays
    /// symmetric PSD even with a poorly conditioned gain. On error the filter is unchanged.
    pub fn update(
        &mut self,
        rows: &DMatrix<f64>,
        z: &DVector<f64>,
        meas_std: f64,
    ) -> Result<(), EstimatorError> {
        let n = self.state_dim();
        let k = rows.nrows();
        check_shape("measurement rows", rows, k, n)?;
        check_vector_len("measurements z", z, k)?;
        if k == 0 {
            return Ok(());
        }
        if !(meas_std.is_finite() && meas_std > 0.0) {
            return Err(EstimatorError::BadMeasurementStd(meas_std));
        }
        check_finite("measurement rows", rows.as_slice())?;
        check_finite("measurements z", z.as_slice())?;

        let r = meas_std * meas_std;
        // With more rows than states (a robot fusing its neighbours: 60 rows for 15 states in
        // the paper) the information form is several times cheaper: it factors n×n matrices
        // instead of the k×k innovation covariance. It needs P positive definite.
        let (x_new, p_new) = match (k > n).then(|| information_update(&self.x, &self.p, rows, z, r)).flatten() {
            Some(updated) => updated,
            None => joseph_update(&self.x, &self.p, rows, z, r)?,
        };
        if x_new.iter().chain(p_new.iter()).any(|v| !v.is_finite()) {
            return Err(EstimatorError::SingularInnovation);
        }
        self.x = x_new;
        self.p = symmetrised(p_new);
        Ok(())
    }
}

/// The Joseph-form update with noise covariance `r I`: `K = P Cᵀ S⁻¹`,
/// `P⁺ = (I - K C) P (I - K C)ᵀ + r K Kᵀ`; factors the k×k `S = C P Cᵀ + r I`.
fn joseph_update(
    x: &DVector<f64>,
    p: &DMatrix<f64>,
    rows: &DMatrix<f64>,
    z: &DVector<f64>,
    r: f64,
) -> Result<(DVector<f64>, DMatrix<f64>), EstimatorError> {
    let n = p.nrows();
    let pct = p * rows.transpose();
    let mut s = rows * &pct;
    for i in 0..rows.nrows() {
        s[(i, i)] += r;
    }
    let s_chol = symmetrised(s)
        .cholesky()
        .ok_or(EstimatorError::SingularInnovation)?;
    // K = P Cᵀ S⁻¹, computed as (S⁻¹ C P)ᵀ since S and P are symmetric.
    let gain = s_chol.solve(&pct.transpose()).transpose();
    let innovation = z - rows * x;
    let x_new = x + &gain * innovation;
    let i_kc = DMatrix::<f64>::identity(n, n) - &gain * rows;
    let p_new = &i_kc * p * i_kc.transpose() + (&gain * gain.transpose()) * r;
    Ok((x_new, p_new))
}

/// The information-form update with noise covariance `r I`: `P⁺ = (P⁻¹ + CᵀC / r)⁻¹`,
/// `x⁺ = x + P⁺ Cᵀ (z - C x) / r`; factors only n×n matrices. `None` when P or the
/// information matrix is not numerically positive definite.
fn information_update(
    x: &DVector<f64>,
    p: &DMatrix<f64>,
    rows: &DMatrix<f64>,
    z: &DVector<f64>,
    r: f64,
) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let information = p.clone().cholesky()?.inverse() + rows.tr_mul(rows) / r;
    let p_new = symmetrised(information).cholesky()?.inverse();
    let x_new = x + &p_new * (rows.tr_mul(&(z - rows * x)) / r);
    Some((x_new, p_new))
}

fn symmetrised(m: DMatrix<f64>) -> DMatrix<f64> {
    (&m + m.transpose()) * 0.5
}

fn check_shape(
    name: &'static str,
    m: &DMatrix<f64>,
    rows: usize,
    cols: usize,
) -> Result<(), EstimatorError> {
    if m.nrows() == rows && m.ncols() == cols {
        Ok(())
    } else {
        Err(EstimatorError::Dimension {
            name,
            expected_rows: rows,
            expected_cols: cols,
            actual_rows: m.nrows(),
            actual_cols: m.ncols(),
        })
    }
}

fn check_vector_len(
    name: &'static str,
    v: &DVector<f64>,
    len: usize,
) -> Result<(), EstimatorError> {
    if v.len() == len {
        Ok(())
    } else {
        Err(EstimatorError::Dimension {
            name,
            expected_rows: len,
            expected_cols: 1,
            actual_rows: v.len(),
            actual_cols: 1,
        })
    }
}

fn check_finite(name: &'static str, values: &[f64]) -> Result<(), EstimatorError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(EstimatorError::NonFinite { name })
    }
}

fn check_covariance(name: &'static str, m: &DMatrix<f64>, n: usize) -> Result<(), EstimatorError> {
    check_shape(name, m, n, n)?;
    check_finite(name, m.as_slice())?;
    let scale = m.amax();
    if (m - m.transpose()).amax() > SYMMETRY_TOLERANCE * scale {
        return Err(EstimatorError::NotSymmetricPsd { name });
    }
    if n == 0 || scale == 0.0 {
        return Ok(());
    }
    let eigenvalues = symmetrised(m.clone()).symmetric_eigenvalues();
    if eigenvalues.min() < -PSD_TOLERANCE * eigenvalues.amax() {
        return Err(EstimatorError::NotSymmetricPsd { name });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::StandardNormal;

    fn gaussian_vector(rng: &mut ChaCha8Rng, n: usize, std: f64) -> DVector<f64> {
        DVector::from_fn(n, |_, _| std * rng.sample::<f64, _>(StandardNormal))
    }

    fn random_spd(rng: &mut ChaCha8Rng, n: usize) -> DMatrix<f64> {
        let m = DMatrix::from_fn(n, n, |_, _| rng.sample::<f64, _>(StandardNormal));
        &m * m.transpose() + DMatrix::identity(n, n) * 0.1
    }

    fn relative_difference(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).norm() / b.norm()
    }

    #[test]
    fn joseph_update_matches_information_form() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for (n, k) in [(3, 1), (4, 2), (6, 5), (5, 7)] {
            let p0 = random_spd(&mut rng, n);
            let rows = DMatrix::from_fn(k, n, |_, _| rng.sample::<f64, _>(StandardNormal));
            let z = gaussian_vector(&mut rng, k, 1.0);
            let meas_std = 0.3;
            let mut kf = KalmanFilter::new(
                DMatrix::identity(n, n),
                DMatrix::zeros(n, 0),
                DMatrix::zeros(n, n),
                DVector::zeros(n),
                p0.clone(),
            )
            .unwrap();
            kf.update(&rows, &z, meas_std).unwrap();

            let p0_inv = p0.clone().try_inverse().unwrap();
            let info = &p0_inv + rows.transpose() * &rows / (meas_std * meas_std);
            let p_info = info.clone().try_inverse().unwrap();
            // Information-form mean: x⁺ = P⁺ (P⁻¹ x⁻ + Cᵀ z / r²) with x⁻ = 0.
            let x_info = &p_info * (rows.transpose() * &z) / (meas_std * meas_std);
            assert!(
                relative_difference(kf.covariance(), &p_info) < 1e-9,
                "n={n} k={k}"
            );
            assert!(
                (kf.state() - &x_info).norm() / x_info.norm() < 1e-9,
                "n={n} k={k}"
            );
            assert_eq!(kf.covariance(), &kf.covariance().transpose());
        }
    }

    /// Wilson–Hilferty approximation of the chi-square quantile with `dof` degrees of freedom
    /// at the standard-normal quantile `z`.
    fn chi_square_quantile(dof: f64, z: f64) -> f64 {
        let c = 2.0 / (9.0 * dof);
        dof * (1.0 - c + z * c.sqrt()).powi(3)
    }

    #[test]
    fn information_and_joseph_forms_agree_with_fewer_and_more_rows_than_states() {
        // The filter picks the information form when k > n: both forms must give the same
        // posterior (relative 1e-9), for k below, at and above n.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (n, k) in [(15, 5), (15, 15), (15, 60), (15, 120), (4, 9)] {
            let p = random_spd(&mut rng, n);
            let x = gaussian_vector(&mut rng, n, 1.0);
            let rows = DMatrix::from_fn(k, n, |_, _| rng.sample::<f64, _>(StandardNormal));
            let z = gaussian_vector(&mut rng, k, 1.0);
            let r = 0.05f64.powi(2);
            let (xj, pj) = joseph_update(&x, &p, &rows, &z, r).expect("joseph");
            let (xi, pi) = information_update(&x, &p, &rows, &z, r).expect("information");
            let dx = (&xj - &xi).norm() / xj.norm();
            assert!(dx < 1e-9, "n={n} k={k}: x differs by {dx:e}");
            let dp = relative_difference(&pi, &pj);
            assert!(dp < 1e-9, "n={n} k={k}: P differs by {dp:e}");
        }
    }

    #[test]
    fn singular_prior_falls_back_to_the_joseph_form() {
        // A rank-deficient P has no information matrix; with k > n the filter must still update.
        let n = 3;
        let mut p = DMatrix::zeros(n, n);
        p[(0, 0)] = 1.0;
        p[(1, 1)] = 2.0;
        let rows = DMatrix::from_row_slice(4, n, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        let z = DVector::from_row_slice(&[1.0, 2.0, 3.0, 0.5]);
        assert!(information_update(&DVector::zeros(n), &p, &rows, &z, 0.01).is_none());
        let mut kf = KalmanFilter::new(DMatrix::identity(n, n), DMatrix::zeros(n, 0), DMatrix::zeros(n, n), DVector::zeros(n), p.clone()).expect("filter");
        kf.update(&rows, &z, 0.1).expect("update");
        let (xj, _) = joseph_update(&DVector::zeros(n), &p, &rows, &z, 0.01).expect("joseph");
        assert!((kf.state() - xj).norm() < 1e-12);
    }

    #[test]
    fn estimation_error_is_consistent_with_covariance() {
        // Lightly damped 3-D oscillator-plus-drift, observed by a varying set of rows: the first
        // row every tick, a second row every other tick (rows change tick to tick).
        let theta: f64 = 0.1;
        let ad = DMatrix::from_row_slice(
            3,
            3,
            &[
                theta.cos(),
                -theta.sin(),
                0.0,
                theta.sin(),
                theta.cos(),
                0.0,
                0.05,
                0.0,
                0.99,
            ],
        );
        let bd = DMatrix::from_row_slice(3, 1, &[0.0, 0.1, 0.0]);
        let q_std = 0.01;
        let q = DMatrix::identity(3, 3) * (q_std * q_std);
        let meas_std = 0.05;
        let c_always = DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]);
        let c_both = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 0.5, 1.0]);
        let p0 = DMatrix::identity(3, 3);

        let runs = 200;
        let ticks = 300;
        let mut nees_sum = 0.0;
        let mut rng = ChaCha8Rng::seed_from_u64(2024);
        for _ in 0..runs {
            let mut truth = gaussian_vector(&mut rng, 3, 1.0); // drawn from the prior N(0, P0)
            let mut kf = KalmanFilter::new(
                ad.clone(),
                bd.clone(),
                q.clone(),
                DVector::zeros(3),
                p0.clone(),
            )
            .unwrap();
            for tick in 0..ticks {
                let u = DVector::from_element(1, (tick as f64 * 0.05).sin());
                truth = &ad * &truth + &bd * &u + gaussian_vector(&mut rng, 3, q_std);
                kf.predict(&u).unwrap();
                let rows = if tick % 2 == 0 { &c_always } else { &c_both };
                let z = rows * &truth + gaussian_vector(&mut rng, rows.nrows(), meas_std);
                kf.update(rows, &z, meas_std).unwrap();
            }
            let err = &truth - kf.state();
            let p_inv = kf.covariance().clone().try_inverse().unwrap();
            nees_sum += (err.transpose() * p_inv * &err)[(0, 0)];
        }
        // runs * mean NEES ~ chi²(3 runs); two-sided 99.9% band (z = 3.29).
        let dof = 3.0 * runs as f64;
        let low = chi_square_quantile(dof, -3.29);
        let high = chi_square_quantile(dof, 3.29);
        assert!(
            nees_sum > low && nees_sum < high,
            "NEES sum {nees_sum} outside [{low}, {high}]"
        );
    }

    #[test]
    fn unobservable_direction_covariance_grows() {
        let q = 0.01;
        let p0 = 0.5;
        let mut kf = KalmanFilter::new(
            DMatrix::identity(2, 2),
            DMatrix::zeros(2, 0),
            DMatrix::identity(2, 2) * q,
            DVector::zeros(2),
            DMatrix::identity(2, 2) * p0,
        )
        .unwrap();
        let rows = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
        let mut previous = p0;
        for tick in 1..=100 {
            kf.predict(&DVector::zeros(0)).unwrap();
            kf.update(&rows, &DVector::from_element(1, 0.0), 0.1)
                .unwrap();
            let p = kf.covariance();
            // The unobserved axis is decoupled: its variance is exactly P0 + k q.
            let expected = p0 + tick as f64 * q;
            assert!((p[(1, 1)] - expected).abs() <= 1e-12 * expected);
            assert!(p[(1, 1)] > previous);
            previous = p[(1, 1)];
            // The observed axis stays bounded by the measurement variance.
            assert!(p[(0, 0)] < 0.1 * 0.1);
        }
    }

    #[test]
    fn empty_measurement_set_is_a_no_op() {
        let mut kf = KalmanFilter::new(
            DMatrix::identity(2, 2),
            DMatrix::zeros(2, 0),
            DMatrix::identity(2, 2),
            DVector::from_vec(vec![1.0, 2.0]),
            DMatrix::identity(2, 2),
        )
        .unwrap();
        let before = kf.clone();
        kf.update(&DMatrix::zeros(0, 2), &DVector::zeros(0), 0.05)
            .unwrap();
        assert_eq!(kf.state(), before.state());
        assert_eq!(kf.covariance(), before.covariance());
    }

    fn simple_filter() -> KalmanFilter {
        KalmanFilter::new(
            DMatrix::identity(2, 2),
            DMatrix::identity(2, 1),
            DMatrix::identity(2, 2) * 0.01,
            DVector::zeros(2),
            DMatrix::identity(2, 2),
        )
        .unwrap()
    }

    #[test]
    fn rejects_bad_dimensions_and_non_finite_input() {
        let i2 = DMatrix::<f64>::identity(2, 2);
        let err = KalmanFilter::new(
            DMatrix::zeros(2, 3),
            DMatrix::zeros(2, 1),
            i2.clone(),
            DVector::zeros(2),
            i2.clone(),
        )
        .unwrap_err();
        assert!(err.to_string().starts_with("Ad has shape 2x3"), "{err}");
        let err = KalmanFilter::new(
            i2.clone(),
            DMatrix::zeros(3, 1),
            i2.clone(),
            DVector::zeros(2),
            i2.clone(),
        )
        .unwrap_err();
        assert!(err.to_string().starts_with("Bd has shape 3x1"), "{err}");
        let err = KalmanFilter::new(
            i2.clone(),
            DMatrix::zeros(2, 1),
            i2.clone(),
            DVector::zeros(3),
            i2.clone(),
        )
        .unwrap_err();
        assert!(err.to_string().starts_with("x0 has shape 3x1"), "{err}");
        let mut bad_q = i2.clone();
        bad_q[(0, 1)] = f64::NAN;
        let err = KalmanFilter::new(
            i2.clone(),
            DMatrix::zeros(2, 1),
            bad_q,
            DVector::zeros(2),
            i2.clone(),
        )
        .unwrap_err();
        assert_eq!(err, EstimatorError::NonFinite { name: "Q" });
        let not_psd = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        let err = KalmanFilter::new(
            i2.clone(),
            DMatrix::zeros(2, 1),
            i2.clone(),
            DVector::zeros(2),
            not_psd,
        )
        .unwrap_err();
        assert_eq!(err, EstimatorError::NotSymmetricPsd { name: "P0" });
        let asymmetric = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        let err = KalmanFilter::new(
            i2.clone(),
            DMatrix::zeros(2, 1),
            asymmetric,
            DVector::zeros(2),
            i2.clone(),
        )
        .unwrap_err();
        assert_eq!(err, EstimatorError::NotSymmetricPsd { name: "Q" });

        let mut kf = simple_filter();
        let before = kf.clone();
        let err = kf.predict(&DVector::zeros(2)).unwrap_err();
        assert!(
            err.to_string().starts_with("u has shape 2x1, expected 1x1"),
            "{err}"
        );
        assert_eq!(
            kf.predict(&DVector::from_element(1, f64::INFINITY))
                .unwrap_err(),
            EstimatorError::NonFinite { name: "u" }
        );
        let rows = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
        let err = kf
            .update(&DMatrix::zeros(1, 3), &DVector::zeros(1), 0.1)
            .unwrap_err();
        assert!(
            err.to_string()
                .starts_with("measurement rows has shape 1x3"),
            "{err}"
        );
        let err = kf.update(&rows, &DVector::zeros(2), 0.1).unwrap_err();
        assert!(
            err.to_string().starts_with("measurements z has shape 2x1"),
            "{err}"
        );
        assert_eq!(
            kf.update(&rows, &DVector::from_element(1, f64::NAN), 0.1)
                .unwrap_err(),
            EstimatorError::NonFinite {
                name: "measurements z"
            }
        );
        let nan_rows = DMatrix::from_row_slice(1, 2, &[f64::NAN, 0.0]);
        assert_eq!(
            kf.update(&nan_rows, &DVector::zeros(1), 0.1).unwrap_err(),
            EstimatorError::NonFinite {
                name: "measurement rows"
            }
        );
        for bad_std in [0.0, -1.0, f64::NAN] {
            assert!(matches!(
                kf.update(&rows, &DVector::zeros(1), bad_std).unwrap_err(),
                EstimatorError::BadMeasurementStd(_)
            ));
        }
        assert_eq!(kf.state(), before.state());
        assert_eq!(kf.covariance(), before.covariance());

        let err = kf
            .reset(DVector::zeros(1), DMatrix::identity(2, 2))
            .unwrap_err();
        assert!(err.to_string().starts_with("x0 has shape 1x1"), "{err}");
        kf.reset(
            DVector::from_vec(vec![3.0, 4.0]),
            DMatrix::identity(2, 2) * 2.0,
        )
        .unwrap();
        assert_eq!(kf.state(), &DVector::from_vec(vec![3.0, 4.0]));
        assert_eq!(kf.covariance(), &(DMatrix::identity(2, 2) * 2.0));
    }
}
