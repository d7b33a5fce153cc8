//! `cargo bench -p deploy --bench ipc [-- --quick]`: the same code as `resmon bench ipc`.
//! Output: the table on stdout; CSV and PNG in `target/tmp/bench-ipc/`.

use deploy::bench::{ipc, IpcBenchArgs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn main() -> ExitCode {
    // cargo passes `--bench` to harness-less benches; only `--quick` is ours.
    let quick = std::env::args().any(|a| a == "--quick");
    let peer = Path::new(env!("CARGO_BIN_EXE_resmon_bench_peer"));
    let args = IpcBenchArgs {
        quick,
        out: Some(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bench-ipc")),
        iterations: None,
        no_pin: false,
        same_cpu: false,
        bin_dir: peer.parent().map(Path::to_path_buf),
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
