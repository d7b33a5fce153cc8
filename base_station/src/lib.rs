//! Fault handling, one-hop observability checks, the reconfiguration planners and the desired
//! communication graph.
