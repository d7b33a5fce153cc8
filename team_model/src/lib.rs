//! The pure mathematical core of resmon (no IPC): the exogenous process (quadrotor swarm),
//! the sensor catalogue, observability Gramians, communication graphs, one-hop observability
//! (OHO) and the team objective, plus the scenario file format.
//!
//! Indices are 0-based inside the library; every user-facing file and output is 1-based.
//!
//! Paper symbols in the code: A_e, B_e → `ExogenousModel::{a, b}`; r_k / ĥ_k → `sensors`;
//! Θ_k(0,T) → `TeamModel::sensor_gramian`; Γ → `&[SensorSet]` (one bitmask per robot);
//! Ā → `Graph::closed_adjacency`; O_i → `TeamModel::one_hop_gramian`; J → `TeamModel::objective`.

pub mod embedded;
pub mod gramian;
pub mod graph;
pub mod linalg;
pub mod observability;
pub mod exogenous;
pub mod scenario;
pub mod sensors;
pub mod team;

pub use graph::{Graph, RobotSet, MAX_PLANNER_ROBOTS, MAX_ROBOTS};
pub use exogenous::ExogenousModel;
pub use scenario::{Scenario, ScenarioError};
pub use sensors::SensorSet;
pub use team::TeamModel;
