//! The sensor catalogue: the paper's five reduced measurement rows ĥ_k of eq. (measurementModels),
//! each applied to every drone (r_k = I_Nd ⊗ ĥ_k, eq. resourceApplications), and sensor sets.

use crate::linalg::identity_kron_row;
use nalgebra::DMatrix;

/// ĥ1 … ĥ5 of eq. (measurementModels), over one drone's [x, y, z].
pub const PAPER_REDUCED_ROWS: [[f64; 3]; 5] = [
    [1.0, 0.5, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.5, 1.0],
    [0.5, 0.0, 1.0],
];

pub use capacities::MAX_SENSOR_TYPES;

/// A set of sensor types as a bitmask: bit k is sensor k (0-based; sensor k+1 for users).
pub type SensorSet = u32;

/// The resource r_k = I_Nd ⊗ ĥ_k: the same reduced row measured on every drone.
pub fn per_drone_sensor(reduced_row: &[f64], drones: usize) -> DMatrix<f64> {
    identity_kron_row(drones, reduced_row)
}

/// The sensors of a set in ascending order (0-based).
pub fn set_members(set: SensorSet) -> impl Iterator<Item = usize> {
    (0..MAX_SENSOR_TYPES).filter(move |k| set & (1 << k) != 0)
}

/// The set of the given 0-based sensor indices.
pub fn set_of(sensors: impl IntoIterator<Item = usize>) -> SensorSet {
    sensors.into_iter().fold(0, |s, k| s | (1 << k))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_round_trip() {
        let s = set_of([0, 3, 4]);
        assert_eq!(s, 0b11001);
        assert_eq!(set_members(s).collect::<Vec<_>>(), vec![0, 3, 4]);
    }

    #[test]
    fn per_drone_sensor_is_kronecker() {
        let r = per_drone_sensor(&PAPER_REDUCED_ROWS[4], 5);
        assert_eq!(r.shape(), (5, 15));
        for d in 0..5 {
            assert_eq!(r[(d, 3 * d)], 0.5);
            assert_eq!(r[(d, 3 * d + 2)], 1.0);
            assert_eq!(r.row(d).iter().filter(|&&v| v != 0.0).count(), 2);
        }
    }
}
