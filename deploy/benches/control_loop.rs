//! `cargo bench -p deploy --bench control_loop [-- --quick]`: the same code as `resmon bench loop`.
//! Needs process_sim, robot_agent and base_station built in the same profile
//! (`cargo build --release --workspace --bins`). Output: the table on stdout; CSV, PNG and the
//! runs in `target/tmp/bench-loop/`.

use deploy::bench::{control_loop, LoopBenchArgs};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn main() -> ExitCode {
    // cargo passes `--bench` to harness-less benches; only `--quick` is ours.
    let quick = std::env::args().any(|a| a == "--quick");
    let resmon = Path::new(env!("CARGO_BIN_EXE_resmon"));
    let args = LoopBenchArgs {
        quick,
        out: Some(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bench-loop")),
        robots: Vec::new(),
        ticks: None,
        realtime_ticks: None,
        piece_iterations: None,
        bin_dir: resmon.parent().map(Path::to_path_buf),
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
