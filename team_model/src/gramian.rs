//! Finite-horizon observability Gramians Θ(0,T) = ∫₀ᵀ exp(Aᵀτ) CᵀC exp(Aτ) dτ (eq. snsr_obs_gram).

use crate::linalg::checked_exp;
use nalgebra::DMatrix;

/// Closed form by Van Loan's block-matrix exponential: with M = [[−Aᵀ, CᵀC], [0, A]],
/// exp(M T) = [[·, G], [0, F]] where F = exp(A T), and Θ(0,T) = Fᵀ G. `None` when the block
/// exponential is out of reach (see [`checked_exp`]) or Θ overflows.
pub fn observability_gramian(a: &DMatrix<f64>, c: &DMatrix<f64>, horizon: f64) -> Option<DMatrix<f64>> {
    van_loan(a, c, horizon).or_else(|| {
        // Θ is quadratic in C: large sensor entries are taken out of the exponential.
        let scale = c.norm();
        let theta = van_loan(a, &(c / scale), horizon)? * (scale * scale);
        (scale > 0.0 && theta.iter().all(|v| v.is_finite())).then_some(theta)
    })
}

fn van_loan(a: &DMatrix<f64>, c: &DMatrix<f64>, horizon: f64) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut m = DMatrix::zeros(2 * n, 2 * n);
    m.view_mut((0, 0), (n, n)).copy_from(&(-a.transpose() * horizon));
    m.view_mut((0, n), (n, n)).copy_from(&(c.transpose() * c * horizon));
    m.view_mut((n, n), (n, n)).copy_from(&(a * horizon));
    let e = checked_exp(&m)?;
    let g = e.view((0, n), (n, n));
    let f = e.view((n, n), (n, n));
    let theta = f.transpose() * g;
    let theta = (&theta + theta.transpose()) * 0.5;
    theta.iter().all(|v| v.is_finite()).then_some(theta)
}

/// Independent check: composite 5-point Gauss–Legendre quadrature over `intervals` panels, with
/// exp(Aτ) advanced by repeated multiplication of one small-step exponential (no Van Loan block).
pub fn observability_gramian_by_quadrature(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    horizon: f64,
    intervals: usize,
) -> DMatrix<f64> {
    const NODES: [f64; 5] = [
        -0.906_179_845_938_664,
        -0.538_469_310_105_683,
        0.0,
        0.538_469_310_105_683,
        0.906_179_845_938_664,
    ];
    const WEIGHTS: [f64; 5] = [
        0.236_926_885_056_189,
        0.478_628_670_499_366,
        0.568_888_888_888_889,
        0.478_628_670_499_366,
        0.236_926_885_056_189,
    ];
    let n = a.nrows();
    let ctc = c.transpose() * c;
    let h = horizon / intervals as f64;
    let panel_step = (a * h).exp();
    let mut panel_start = DMatrix::<f64>::identity(n, n); // exp(A·τ₀) at the panel's left end
    let mut sum = DMatrix::zeros(n, n);
    for _ in 0..intervals {
        for (x, w) in NODES.iter().zip(WEIGHTS) {
            let offset = (a * (h * (x + 1.0) / 2.0)).exp();
            let phi = &offset * &panel_start;
            sum += (phi.transpose() * &ctc * &phi) * (w * h / 2.0);
        }
        panel_start = &panel_step * &panel_start;
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::exogenous::ExogenousModel;
    use crate::sensors::PAPER_REDUCED_ROWS;
    use crate::linalg::identity_kron_row;

    fn rel_err(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).norm() / b.norm()
    }

    #[test]
    fn van_loan_matches_quadrature_for_every_paper_sensor() {
        let p = ExogenousModel::cyclic_pursuit(5, std::f64::consts::PI / 5.0).unwrap();
        for row in PAPER_REDUCED_ROWS {
            let c = identity_kron_row(5, &row);
            let closed = observability_gramian(&p.a, &c, 1.0).unwrap();
            let quad = observability_gramian_by_quadrature(&p.a, &c, 1.0, 64);
            assert!(rel_err(&closed, &quad) < 1e-9, "relative error {}", rel_err(&closed, &quad));
        }
    }

    #[test]
    fn van_loan_matches_quadrature_for_random_systems() {
        // Deterministic pseudo-random entries (no RNG dependency needed here).
        for seed in 1..6u64 {
            let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            let mut next = || {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s % 2001) as f64 / 1000.0 - 1.0
            };
            let n = 4 + seed as usize;
            let a = DMatrix::from_fn(n, n, |_, _| next());
            let c = DMatrix::from_fn(2, n, |_, _| next());
            let closed = observability_gramian(&a, &c, 1.5).unwrap();
            let quad = observability_gramian_by_quadrature(&a, &c, 1.5, 128);
            assert!(rel_err(&closed, &quad) < 1e-9, "seed {seed}: {}", rel_err(&closed, &quad));
        }
    }

    #[test]
    fn large_sensor_entries_scale_quadratically_and_out_of_range_is_none() {
        let p = ExogenousModel::cyclic_pursuit(5, std::f64::consts::PI / 5.0).unwrap();
        let c = identity_kron_row(5, &PAPER_REDUCED_ROWS[0]);
        let base = observability_gramian(&p.a, &c, 1.0).unwrap();
        // CᵀC·T = 1e24 puts the direct block beyond `checked_exp`; Θ(sC) = s²Θ(C).
        let big = observability_gramian(&p.a, &(&c * 1e12), 1.0).unwrap();
        assert!(rel_err(&big, &(&base * 1e24)) < 1e-12, "{}", rel_err(&big, &(&base * 1e24)));
        assert!(observability_gramian(&p.a, &(&c * 1e200), 1.0).is_none(), "Θ ~ 1e400 overflows");
        // nalgebra's exp never returns for this block (its squaring count overflows).
        assert!(observability_gramian(&p.a, &c, 1e40).is_none());
    }

    #[test]
    fn scalar_case_has_known_closed_form() {
        // ẋ = a x, y = x: Θ = (e^{2aT} − 1) / (2a).
        let (a, t) = (-0.4, 2.0);
        let g = observability_gramian(&DMatrix::from_element(1, 1, a), &DMatrix::from_element(1, 1, 1.0), t).unwrap();
        let exact = ((2.0 * a * t).exp() - 1.0) / (2.0 * a);
        assert!((g[(0, 0)] - exact).abs() < 1e-13);
    }
}
