//! One process per robot: it detects its own sensor failures, shares its measurements with its
//! neighbours, fuses them in a Kalman filter and drives with the FCBF controller.

pub mod agent;
pub mod controller;
pub mod estimator;
pub mod protocol;
