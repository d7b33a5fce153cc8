//! Small dense linear-algebra helpers shared by the core (nalgebra underneath).

use nalgebra::DMatrix;

/// Relative tolerance for numerical rank decisions: a singular value counts when it exceeds
/// `RANK_TOLERANCE * σ_max`. The matrices here are O(1)-scaled (see `observability`), so 1e-9
/// separates structural zeros (≈1e-15) from genuine directions (≥1e-6 in every catalogue we ship).
pub const RANK_TOLERANCE: f64 = 1e-9;

/// Largest 1-norm [`checked_exp`] takes. nalgebra's scaling-and-squaring squares the Padé
/// approximant about log2(‖M‖) times, and an overflowing norm makes that count u64::MAX (a
/// hang); below this bound the count stays under 70.
pub const MAX_EXP_NORM: f64 = 1e20;

/// exp(M), or `None` when M has a non-finite entry, a 1-norm above [`MAX_EXP_NORM`], or an
/// exponential that overflows.
pub fn checked_exp(m: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let norm = m.column_iter().map(|c| c.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max);
    // `!(x <= max)` also refuses NaN.
    if !(norm <= MAX_EXP_NORM) {
        return None;
    }
    let e = m.exp();
    e.iter().all(|v| v.is_finite()).then_some(e)
}

/// Numerical rank with the crate's relative tolerance.
pub fn numerical_rank(m: &DMatrix<f64>) -> usize {
    if m.nrows() == 0 || m.ncols() == 0 {
        return 0;
    }
    let sv = m.clone().svd(false, false).singular_values;
    let max = sv.iter().cloned().fold(0.0, f64::max);
    if max == 0.0 || !max.is_finite() {
        return 0;
    }
    sv.iter().filter(|&&s| s > RANK_TOLERANCE * max).count()
}

/// Smallest eigenvalue of a symmetric matrix (NaN for an empty matrix).
pub fn lambda_min(m: &DMatrix<f64>) -> f64 {
    symmetric_eigenvalues(m).iter().cloned().fold(f64::NAN, f64::min)
}

/// Largest eigenvalue of a symmetric matrix (NaN for an empty matrix).
pub fn lambda_max(m: &DMatrix<f64>) -> f64 {
    symmetric_eigenvalues(m).iter().cloned().fold(f64::NAN, f64::max)
}

/// Eigenvalues of a symmetric matrix, ascending.
pub fn symmetric_eigenvalues(m: &DMatrix<f64>) -> Vec<f64> {
    let sym = (m + m.transpose()) * 0.5;
    let mut ev: Vec<f64> = sym.symmetric_eigenvalues().iter().cloned().collect();
    ev.sort_by(|a, b| a.total_cmp(b));
    ev
}

/// trace(M⁻¹) of a symmetric positive-definite matrix, via Cholesky (trace(M⁻¹) = ‖L⁻¹‖²_F);
/// `None` when M is not numerically positive definite.
pub fn trace_of_inverse(m: &DMatrix<f64>) -> Option<f64> {
    let n = m.nrows();
    let sym = DMatrix::from_fn(n, n, |i, j| (m[(i, j)] + m[(j, i)]) * 0.5);
    let chol = sym.cholesky()?;
    let l = chol.l_dirty();
    // Column j of L⁻¹ is zero above row j, so only its trailing system is solved: the steps a
    // full forward substitution of e_j takes above row j only add signed zeros (same bits).
    let mut l_inv = DMatrix::zeros(n, n);
    for j in 0..n {
        l_inv[(j, j)] = 1.0;
        if !l.view_range(j.., j..).solve_lower_triangular_mut(&mut l_inv.view_range_mut(j.., j..=j)) {
            return None;
        }
    }
    let t = l_inv.norm_squared();
    t.is_finite().then_some(t)
}

/// Kronecker product `I_k ⊗ row` as a k × (k·len) matrix.
pub fn identity_kron_row(k: usize, row: &[f64]) -> DMatrix<f64> {
    let w = row.len();
    let mut m = DMatrix::zeros(k, k * w);
    for i in 0..k {
        for (c, &v) in row.iter().enumerate() {
            m[(i, i * w + c)] = v;
        }
    }
    m
}

/// Stacks matrices with the same column count vertically.
pub fn stack_rows(blocks: &[&DMatrix<f64>], ncols: usize) -> DMatrix<f64> {
    let rows: usize = blocks.iter().map(|b| b.nrows()).sum();
    let mut out = DMatrix::zeros(rows, ncols);
    let mut r = 0;
    for b in blocks {
        out.view_mut((r, 0), (b.nrows(), ncols)).copy_from(*b);
        r += b.nrows();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trace_of_inverse_matches_explicit_inverse() {
        let m = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let direct = m.clone().try_inverse().unwrap().trace();
        let t = trace_of_inverse(&m).unwrap();
        assert!((t - direct).abs() <= 1e-12 * direct);
    }

    #[test]
    fn trace_of_inverse_has_the_bits_of_the_full_triangular_solve() {
        // The full forward substitution of the identity, as a reference for the trailing solves.
        let full = |m: &DMatrix<f64>| {
            let sym = (m + m.transpose()) * 0.5;
            let l_inv = sym.cholesky()?.l().solve_lower_triangular(&DMatrix::identity(m.nrows(), m.nrows()))?;
            Some(l_inv.norm_squared())
        };
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for n in 1..=20 {
            for _ in 0..5 {
                let b = DMatrix::from_fn(n, n + 2, |_, _| next());
                let m = &b * b.transpose() + DMatrix::from_fn(n, n, |i, j| if i == j { 1e-3 } else { 1e-9 * (i as f64 - j as f64) });
                let fast = trace_of_inverse(&m).unwrap();
                assert_eq!(fast.to_bits(), full(&m).unwrap().to_bits(), "n = {n}");
                let direct = m.clone().try_inverse().unwrap().trace();
                assert!((fast - direct).abs() <= 1e-9 * direct, "n = {n}: {fast} vs {direct}");
            }
        }
    }

    #[test]
    fn singular_matrix_has_no_trace_of_inverse() {
        let m = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        assert!(trace_of_inverse(&m).is_none());
        assert_eq!(numerical_rank(&m), 1);
    }

    #[test]
    fn kron_row_layout() {
        let m = identity_kron_row(2, &[1.0, 0.5, 0.0]);
        assert_eq!(m.shape(), (2, 6));
        assert_eq!(m[(1, 3)], 1.0);
        assert_eq!(m[(1, 4)], 0.5);
        assert_eq!(m[(0, 3)], 0.0);
    }

    #[test]
    fn checked_exp_refuses_what_would_hang_or_overflow() {
        let m = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        let e = checked_exp(&m).unwrap();
        assert!((e[(0, 0)] - 1f64.cos()).abs() < 1e-14 && (e[(0, 1)] - 1f64.sin()).abs() < 1e-14);
        assert!(checked_exp(&(&m * 1e300)).is_none(), "norm beyond the bound");
        assert!(checked_exp(&(&m * f64::NAN)).is_none());
        assert!(checked_exp(&DMatrix::from_diagonal_element(2, 2, 1000.0)).is_none(), "e^1000 overflows");
        assert!(checked_exp(&DMatrix::from_diagonal_element(2, 2, -1e6)).is_some(), "a large decaying exponent is fine");
    }

    #[test]
    fn eigen_extremes() {
        let m = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![3.0, -1.0, 2.0]));
        assert_eq!(lambda_min(&m), -1.0);
        assert_eq!(lambda_max(&m), 3.0);
    }
}
