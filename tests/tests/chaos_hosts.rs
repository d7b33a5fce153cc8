//! The CI-sized chaos suite across hosts: one run of each link and host fault (a robot host cut
//! off shorter and longer than the lost-robot grace period, the base station's host cut off, a
//! tunnel SIGKILLed, a robot host's every process SIGKILLed and started again, a flapping link)
//! over the four simulated hosts of deploy/runner/launch/hosts-chaos.toml. Every run is checked
//! by `chaos::hosts` (see its module docs); needs root and iproute2, as multi_host.rs does. The
//! runs play the paper scenario's first ticks ([`resmon_tests::CHAOS_CI_TICKS`]).

use chaos::HostFaultKind;
use resmon_tests::{chaos_args, paper_scenario_until, SweepNamespacesOnDrop, CHAOS_CI_TICKS};
use std::path::Path;

#[test]
fn every_link_and_host_fault_passes_its_invariants() {
    let _sweep = SweepNamespacesOnDrop;
    let out = tempfile::tempdir().expect("temp dir");
    let layout = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/runner/launch/hosts-chaos.toml");
    let layout = layout.display().to_string();
    let scenario = paper_scenario_until(out.path(), CHAOS_CI_TICKS).display().to_string();
    let args = chaos_args(out.path(), &[&scenario, "--hosts", &layout, "--runs", "1", "--seed", "2026", "--run-timeout-s", "300"]);
    let campaign = chaos::run_campaign(&args).expect("the campaign runs");
    println!("{}", campaign.table);
    let csv = std::fs::read_to_string(out.path().join("chaos_hosts.csv")).expect("chaos_hosts.csv");
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), HostFaultKind::ALL.len(), "{csv}");
    for kind in HostFaultKind::ALL {
        assert!(rows.iter().any(|r| r[1] == kind.name()), "no {} run:\n{csv}", kind.name());
    }
    if !campaign.passed {
        let kept = out.keep();
        panic!("chaos runs across hosts failed (their directories are kept under {}):\n{}", kept.display(), campaign.table);
    }
    // The long partition was timed from the cut to "lost" and back.
    let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let long = rows.iter().find(|r| r[1] == "partition-long").expect("partition-long");
    assert!(long[column("loss_to_lost_ms")].parse::<f64>().is_ok_and(|ms| ms > 0.0), "{csv}");
    assert!(long[column("return_to_loop_ms")].parse::<f64>().is_ok_and(|ms| ms > 0.0), "{csv}");
}
