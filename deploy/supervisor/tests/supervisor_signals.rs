//! SIGINT handling. The signal flag is process-wide, so this lives in its own test binary with a
//! single test.

use std::time::Duration;

use supervisor::launch::ProcessSpec;
use supervisor::supervisor::{
    EventKind, ProcessState, ShutdownReason, Supervisor, SupervisorOptions, WaitOutcome,
    install_signal_handlers, signal_received,
};

fn sh(name: &str, script: &str) -> ProcessSpec {
    let mut spec = ProcessSpec::new(name, "/bin/sh");
    spec.args = vec!["-c".to_string(), script.to_string()];
    spec.readiness_timeout = Duration::from_secs(30);
    spec
}

fn is_alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid as libc::pid_t, 0) == 0 }
}

fn interrupt_self() {
    // SAFETY: sends SIGINT to this process; the installed handler only sets a flag.
    assert_eq!(unsafe { libc::kill(libc::getpid(), libc::SIGINT) }, 0);
}

#[test]
fn sigint_shuts_down_gracefully_and_a_second_one_skips_the_grace_period() {
    install_signal_handlers().unwrap();
    assert!(!signal_received());
    let dir = tempfile::tempdir().unwrap();
    let specs = vec![
        sh("polite", r#"touch "$RESMON_READY_FILE"; exec sleep 60"#),
        sh(
            "stubborn",
            r#"trap '' TERM; touch "$RESMON_READY_FILE"; while :; do sleep 0.1; done"#,
        ),
    ];
    // A grace period far longer than any deadline below: only the second signal can end it.
    let options = SupervisorOptions::new(dir.path()).with_grace_period(Duration::from_secs(3600));
    let mut handle = Supervisor::start(specs, options).unwrap();
    let deadline = Some(Duration::from_secs(30));
    let running = handle.wait_until(deadline, |s| {
        s.processes.iter().all(|p| p.state == ProcessState::Running)
    });
    assert_eq!(running, WaitOutcome::Satisfied);
    let pids: Vec<u32> = ["polite", "stubborn"]
        .iter()
        .map(|n| handle.pid(n).unwrap())
        .collect();
    // The children lead their own process groups, so SIGINT to us does not reach them.
    interrupt_self();
    let events = handle.events();
    let mut seen = Vec::new();
    // Wait until the shutdown is stuck in the stubborn child's grace period.
    loop {
        let event = events
            .recv_timeout(Duration::from_secs(30))
            .expect("an event before the deadline");
        let is_term = event.is_for("stubborn")
            && event.kind
                == EventKind::SignalSent {
                    signal: libc::SIGTERM,
                };
        seen.push(event);
        if is_term {
            break;
        }
    }
    assert!(signal_received());
    assert!(
        pids.iter().all(|p| is_alive(*p)),
        "children survive the SIGINT itself"
    );
    interrupt_self();
    assert_eq!(handle.wait_until(deadline, |_| false), WaitOutcome::Stopped);
    let report = handle.shutdown().unwrap();
    seen.extend(events.try_iter());
    assert_eq!(report.shutdown_reason, ShutdownReason::SignalReceived);
    assert!(!report.failed);
    assert!(
        seen.iter()
            .any(|e| e.is_for("stubborn") && e.kind == EventKind::KillEscalated)
    );
    assert_eq!(
        report
            .process("stubborn")
            .unwrap()
            .last_exit
            .and_then(|e| e.signal),
        Some(libc::SIGKILL)
    );
    for pid in pids {
        assert!(!is_alive(pid), "pid {pid} still alive");
    }
}
