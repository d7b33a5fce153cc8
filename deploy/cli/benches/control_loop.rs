//! `cargo bench -p deploy --bench control_loop [-- [--quick] [--cpu-latency-us N]]`: the same code as `resmon bench loop`.
//! Needs process_sim, robot_agent and base_station built in the same profile
//! (`cargo build --release --workspace --bins`). Output: the table on stdout; CSV, PNG and the
//! runs in `target/tmp/bench-loop/`.

use bench::{control_loop, run_target, LoopBenchArgs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn main() -> ExitCode {
    run_target("loop", |options| {
        let resmon = Path::new(env!("CARGO_BIN_EXE_resmon"));
        let args = LoopBenchArgs {
            quick: options.quick,
            out: Some(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bench-loop")),
            robots: Vec::new(),
            ticks: None,
            realtime_ticks: None,
            piece_iterations: None,
            bin_dir: resmon.parent().map(Path::to_path_buf),
            cpu_latency: options.cpu_latency,
            // The multi-host rows need root for network namespaces: `resmon bench loop --hosts`.
            hosts: None,
            spin_us: None,
            rt_priority: None,
        };
        control_loop::run(&args).map(|report| report.table)
    })
}
