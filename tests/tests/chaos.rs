//! The CI-sized chaos suite: the paper scenario's first ticks in lockstep
//! ([`resmon_tests::CHAOS_CI_TICKS`]), 12 randomized agent kills inside
//! reconfiguration windows, and one run of every other kind (two agents at once, an agent killed
//! until its restart budget is exhausted, an agent stopped past the lost-robot grace period,
//! the base station killed mid-plan and while fault reports arrive). Every run is checked against
//! the undisturbed reference run by `chaos` (see its module docs for the assertions).

use chaos::{self, KillKind};
use resmon_tests::{chaos_args, paper_scenario_until, CHAOS_CI_TICKS};

#[test]
fn the_process_set_recovers_from_every_kill() {
    let out = tempfile::tempdir().expect("temp dir");
    let scenario = paper_scenario_until(out.path(), CHAOS_CI_TICKS).display().to_string();
    let args = chaos_args(out.path(), &[&scenario, "--runs", "12", "--per-kind", "1", "--seed", "2026", "--run-timeout-s", "300"]);
    let (outcomes, table) = chaos::run(&args).expect("the chaos campaign runs");
    println!("{table}");
    assert_eq!(outcomes.len(), 12 + KillKind::ALL.len() - 1);
    for kind in KillKind::ALL {
        assert!(outcomes.iter().any(|o| o.plan.kind == kind), "no {} run", kind.name());
    }
    let failed: Vec<String> = outcomes.iter().filter(|o| !o.passed()).map(|o| format!("run {} ({}): {}", o.plan.id, o.plan.kind.name(), o.failures.join("; "))).collect();
    if !failed.is_empty() {
        let kept = out.keep();
        panic!("chaos runs failed (their directories are kept under {}):\n{}", kept.display(), failed.join("\n"));
    }
    // Every kill happened inside its window (the kill tick is the last tick the monitor saw, a
    // few ticks late at worst), and every restarted agent came back and was timed.
    for o in &outcomes {
        assert!(!o.kill_ticks.is_empty(), "run {} killed nothing", o.plan.id);
        if let chaos::Trigger::AtTick(t) = o.plan.trigger {
            assert!(o.kill_ticks[0] >= t && o.kill_ticks[0] <= o.plan.window.end + 10, "run {}: kill at {:?}, window {:?}", o.plan.id, o.kill_ticks, o.plan.window);
        }
    }
    let csv = std::fs::read_to_string(out.path().join("chaos.csv")).expect("chaos.csv");
    assert_eq!(csv.lines().count(), outcomes.len() + 1);
    assert!(csv.starts_with("run,kind,targets,trigger,"));
    // Passing runs' directories are removed; the reference stays.
    assert!(out.path().join("reference/summary.json").exists());
    if std::env::var_os("KEEP_CHAOS").is_some() {
        let _ = out.keep();
    }
}
