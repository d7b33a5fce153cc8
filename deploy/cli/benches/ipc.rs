//! `cargo bench -p deploy --bench ipc [-- [--quick] [--cpu-latency-us N]]`: the same code as `resmon bench ipc`.
//! Output: the table on stdout; CSV and PNG in `target/tmp/bench-ipc/`.

use bench::{ipc, run_target, IpcBenchArgs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn main() -> ExitCode {
    run_target("ipc", |options| {
        let peer = Path::new(env!("CARGO_BIN_EXE_resmon_bench_peer"));
        let args = IpcBenchArgs {
            quick: options.quick,
            out: Some(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bench-ipc")),
            iterations: None,
            no_pin: false,
            same_cpu: false,
            bin_dir: peer.parent().map(Path::to_path_buf),
            cpu_latency: options.cpu_latency,
        };
        ipc::run(&args).map(|report| report.table)
    })
}
