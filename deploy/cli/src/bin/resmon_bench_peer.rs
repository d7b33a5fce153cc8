//! `resmon_bench_peer`: the echoing second process of `resmon bench ipc` (started by it).

use clap::Parser;
use bench::ipc::{run_peer, PeerArgs};
use std::process::ExitCode;

fn main() -> ExitCode {
    let args = PeerArgs::parse();
    match run_peer(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("resmon_bench_peer: {e}");
            ExitCode::FAILURE
        }
    }
}
