//! `cargo bench -p base_station --bench planner [-- --quick]`: prints the planner benchmark table
//! (see `planner::bench`). `--quick` is the CI-sized variant.

use std::process::ExitCode;

fn main() -> ExitCode {
    let quick = std::env::args().skip(1).any(|a| a == "--quick");
    match planner::bench::run_planner_benchmark(quick) {
        Ok(table) => {
            println!("{table}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("planner benchmark failed: {e}");
            ExitCode::FAILURE
        }
    }
}
