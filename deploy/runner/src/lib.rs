//! One resmon run on this host: the run directory and scenario copy, the launch file's variables,
//! the supervisor started on the expanded process set, progress or the live terminal view, and
//! the outputs written from the records ([`run`]); the files a run leaves in shared memory
//! ([`files`]).

pub mod files;
pub mod live_view;
pub mod run;

pub use run::{RunArgs, RunError, DEFAULT_LAUNCH_TOML};
