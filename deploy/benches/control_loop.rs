//! `cargo bench -p deploy --bench control_loop [-- [--quick] [--cpu-latency-us N]]`: the same code as `resmon bench loop`.
//! Needs process_sim, robot_agent and base_station built in the same profile
//! (`cargo build --release --workspace --bins`). Output: the table on stdout; CSV, PNG and the
//! runs in `target/tmp/bench-loop/`.

use deploy::bench::{control_loop, LoopBenchArgs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn main() -> ExitCode {
    // cargo passes `--bench` to harness-less benches; `--quick` and `--cpu-latency-us N` are ours.
    let argv: Vec<String> = std::env::args().collect();
    let quick = argv.iter().any(|a| a == "--quick");
    let cpu_latency = match deploy::cpu_latency::CpuLatencyArg::from_bench_args(&argv) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("bench loop: {e}");
            return ExitCode::FAILURE;
        }
    };
    let resmon = Path::new(env!("CARGO_BIN_EXE_resmon"));
    let args = LoopBenchArgs {
        quick,
        out: Some(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bench-loop")),
        robots: Vec::new(),
        ticks: None,
        realtime_ticks: None,
        piece_iterations: None,
        bin_dir: resmon.parent().map(Path::to_path_buf),
        cpu_latency,
    };
    match control_loop::run(&args) {
        Ok(report) => {
            print!("{}", report.table);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bench loop: {e}");
            ExitCode::FAILURE
        }
    }
}
