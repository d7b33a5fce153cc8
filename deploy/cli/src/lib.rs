//! The subcommands of `resmon` that are not a crate of their own: the team model of a scenario,
//! one plan, the fault-tolerance studies and a journal's listing. Everything else is dispatched
//! to its crate (runner, hosts, reports, bench, chaos).

pub mod cmd_journal;
pub mod cmd_layout;
pub mod cmd_model;
pub mod cmd_plan;
pub mod cmd_study;
