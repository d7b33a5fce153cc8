//! A process supervisor for one host: a launch file ([`launch`]) expands to process specs, which
//! the [`supervisor`] starts, watches for readiness and heartbeats, restarts by policy and stops
//! in order. [`procs`] finds and signals processes from outside; [`cpu_latency`] holds the CPUs'
//! wake-up latency request during a run; [`scheduling`] runs processes at a real-time priority. Nothing here knows resmon's messages or model.

pub mod cpu_latency;
pub mod launch;
pub mod procs;
pub mod scheduling;
pub mod supervisor;
