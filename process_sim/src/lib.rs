//! The world: the quadrotor swarm, the ground robots' unicycle bodies, the simulated sensors
//! with their failure schedule, and the tracking system.

pub mod barrier;
pub mod protocol;
pub mod world;
pub mod recorder_gate;
