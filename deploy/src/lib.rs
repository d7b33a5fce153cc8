//! The user-facing `resmon` command: the supervisor, launch files, the embedded scenarios, the
//! offline studies and the benchmarks.

pub mod cmd_model;
pub mod scenarios;
pub mod launch;
pub mod supervisor;
pub mod cmd_run;
pub mod outputs;
pub mod cmd_plan;
pub mod plotting;
pub mod figures;
pub mod cmd_study;
pub mod bench;
pub mod procs;
pub mod chaos;
pub mod cmd_journal;
pub mod live_view;
pub mod cmd_replay;
pub mod cpu_latency;
pub mod cmd_iceoryx2_config;
pub mod netns;
pub mod hosts;
pub mod cmd_hosts;
