//! The quick benchmark runs end to end and produces every figure (no speed assertions: speed
//! belongs to `cargo bench -p base_station --bench planner`). Release only: the quick table still
//! solves paper-size SDPs, ≈10× slower in an unoptimised build.

use planner::bench::{run_planner_benchmark, Unit};

// The `cargo bench` target, compiled here so that `cargo test` notices when it stops building.
#[allow(dead_code)]
#[path = "../benches/planner.rs"]
mod planner_bench_target;

#[test]
#[cfg_attr(debug_assertions, ignore = "paper-size SDP solves (n = 15) take minutes unoptimised: Clarabel's generic solver is instantiated in this crate; run with --profile ci (scripts/test.sh) or --release")]
fn quick_benchmark_produces_every_figure() {
    let table = run_planner_benchmark(true).expect("benchmark runs");
    assert!(!table.cpu.is_empty() && table.cores >= 1);
    let names: Vec<&str> = table.rows.iter().map(|r| r.name.as_str()).collect();
    for wanted in ["paper failure 1", "losing OHO: exact", "N=120, 4 losing OHO", "misdp e=3, N=50", "SDP B&B / exact", "SDP B&B / structured"] {
        assert!(names.iter().any(|n| n.contains(wanted)), "no row with `{wanted}` in {names:?}");
    }
    assert_eq!(table.rows.iter().filter(|r| r.name.ends_with(": exact") && r.name.starts_with("paper")).count(), 6);
    for r in &table.rows {
        assert!(r.median.is_finite() && r.p90.is_finite() && r.median > 0.0, "{}: median {} p90 {}", r.name, r.median, r.p90);
        assert!(r.median <= r.p90 || r.unit == Unit::Ratio, "{}: median above p90", r.name);
        if r.unit != Unit::Ratio {
            assert!(r.runs >= 1 && r.nodes.is_some() && r.proved.is_some(), "{}", r.name);
        }
        assert_eq!(r.met.is_some(), r.target.is_some(), "{}", r.name);
    }
    let printed = table.to_string();
    assert!(printed.contains(&table.cpu) && printed.lines().count() == table.rows.len() + 3, "{printed}");
}
