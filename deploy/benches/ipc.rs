//! `cargo bench -p deploy --bench ipc [-- [--quick] [--cpu-latency-us N]]`: the same code as `resmon bench ipc`.
//! Output: the table on stdout; CSV and PNG in `target/tmp/bench-ipc/`.

use deploy::bench::{ipc, IpcBenchArgs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn main() -> ExitCode {
    // cargo passes `--bench` to harness-less benches; `--quick` and `--cpu-latency-us N` are ours.
    let argv: Vec<String> = std::env::args().collect();
    let quick = argv.iter().any(|a| a == "--quick");
    let cpu_latency = match deploy::cpu_latency::CpuLatencyArg::from_bench_args(&argv) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("bench ipc: {e}");
            return ExitCode::FAILURE;
        }
    };
    let peer = Path::new(env!("CARGO_BIN_EXE_resmon_bench_peer"));
    let args = IpcBenchArgs {
        quick,
        out: Some(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bench-ipc")),
        iterations: None,
        no_pin: false,
        same_cpu: false,
        bin_dir: peer.parent().map(Path::to_path_buf),
        cpu_latency,
    };
    match ipc::run(&args) {
        Ok(report) => {
            print!("{}", report.table);
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("bench ipc: {e}");
            ExitCode::FAILURE
        }
    }
}
