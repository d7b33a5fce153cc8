//! The pure mathematical core of resmon (no IPC): the exogenous process (quadrotor swarm),
//! the sensor catalogue, observability Gramians, communication graphs, one-hop observability
//! (OHO) and the team objective, plus the scenario file format.
//!
//! Indices are 0-based inside the library; every user-facing file and output is 1-based.
