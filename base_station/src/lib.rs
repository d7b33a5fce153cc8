//! The base station: fault handling, one-hop observability checks, the desired communication
//! graph and its journal ([`station`], [`journal`]), and the rules of its side of the protocol as
//! a sans-IO state machine ([`protocol`]). The planning itself is the `planner` crate's.
pub mod journal;
pub mod protocol;
pub mod station;
