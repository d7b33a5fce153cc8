//! Observability of a pair (A, C) by the rank of its observability matrix.

use crate::linalg::numerical_rank;
use nalgebra::DMatrix;

/// [C; CA; …; CA^{n−1}] of the pair (A/‖A‖, C/‖C‖). Scaling changes neither the rank nor the
/// observable subspace but keeps the powers O(1), so the relative rank tolerance is meaningful.
pub fn observability_matrix(a: &DMatrix<f64>, c: &DMatrix<f64>) -> DMatrix<f64> {
    let n = a.nrows();
    let an = a.norm();
    let cn = c.norm();
    let a_s = if an > 0.0 { a / an } else { a.clone() };
    let mut block = if cn > 0.0 { c / cn } else { c.clone() };
    let p = c.nrows();
    let mut out = DMatrix::zeros(p * n, n);
    for k in 0..n {
        out.view_mut((k * p, 0), (p, n)).copy_from(&block);
        block = &block * &a_s;
    }
    out
}

/// (A, C) is observable iff its observability matrix has full column rank, decided with
/// `linalg::RANK_TOLERANCE` relative to the largest singular value.
pub fn is_observable(a: &DMatrix<f64>, c: &DMatrix<f64>) -> bool {
    c.nrows() > 0 && numerical_rank(&observability_matrix(a, c)) == a.nrows()
}

/// Dimension of the observable subspace of (A, C).
pub fn observable_dimension(a: &DMatrix<f64>, c: &DMatrix<f64>) -> usize {
    if c.nrows() == 0 { 0 } else { numerical_rank(&observability_matrix(a, c)) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn double_integrator_position_is_observable_velocity_is_not() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        assert!(is_observable(&a, &DMatrix::from_row_slice(1, 2, &[1.0, 0.0])));
        assert!(!is_observable(&a, &DMatrix::from_row_slice(1, 2, &[0.0, 1.0])));
        assert_eq!(observable_dimension(&a, &DMatrix::from_row_slice(1, 2, &[0.0, 1.0])), 1);
        assert!(!is_observable(&a, &DMatrix::zeros(0, 2)));
    }
}
