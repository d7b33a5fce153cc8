//! Helpers for the multi-process integration and chaos tests of the resmon process set: each
//! test isolates itself under a unique service prefix and cleans up every process it starts.
