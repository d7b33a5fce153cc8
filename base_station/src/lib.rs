//! Fault handling, one-hop observability checks, the reconfiguration planners and the desired
//! communication graph.
pub mod sdp_relaxation;
pub mod instances;
pub mod planner;
pub mod bench;
pub mod station;
pub mod study;
pub mod journal;
pub mod protocol;
