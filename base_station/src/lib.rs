//! The base station: fault handling, one-hop observability checks, the desired communication
//! graph and its journal. The planning itself is the `planner` crate's.
pub mod journal;
pub mod station;
