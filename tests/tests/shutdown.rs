//! Ctrl-C / SIGTERM on `resmon run`: every process of the set stops, nothing is left behind,
//! and the command says it was interrupted (non-zero exit).

mod common;

use resmon_tests::{pid_alive, pids_with_arg, run_files, signal, wait_for_ticks, ResmonRun};
use std::time::{Duration, Instant};

fn interrupt_with(sig: i32) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut run = ResmonRun::start(&out, &[]);
    assert!(wait_for_ticks(&out, 30, Duration::from_secs(120)), "the run never started ticking");
    let children = pids_with_arg(&run.prefix);
    // world, 9 agents, base station (resmon itself has the prefix on its command line too).
    assert!(children.len() >= 11, "found {} processes of the run", children.len());
    signal(run.pid(), sig);
    let (status, stdout, stderr) = run.wait(Duration::from_secs(60));
    assert!(!status.success(), "an interrupted run must not report success: {stdout}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    let deadline = Instant::now() + Duration::from_secs(10);
    while children.iter().any(|&p| pid_alive(p)) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    let left: Vec<i32> = children.into_iter().filter(|&p| pid_alive(p)).collect();
    assert!(left.is_empty(), "processes left behind: {left:?}");
    assert!(run_files(&run.prefix).is_empty(), "shared memory left behind: {:?}", run_files(&run.prefix));
}

#[test]
fn sigint_stops_everything() {
    interrupt_with(libc::SIGINT);
}

#[test]
fn sigterm_stops_everything() {
    interrupt_with(libc::SIGTERM);
}
