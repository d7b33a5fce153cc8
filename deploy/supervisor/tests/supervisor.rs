//! Supervisor behaviour with /bin/sh children. Every test uses its own temporary run directory,
//! waits on states and events with generous deadlines (no timing assertions), and relies on the
//! handle's Drop to clean up children if an assertion fails.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use supervisor::launch::{LaunchFile, ProcessSpec, RestartPolicy};
use supervisor::supervisor::{
    EventKind, FailureKind, ProcessState, ShutdownReason, Supervisor, SupervisorError,
    SupervisorEvent, SupervisorHandle, SupervisorOptions, SupervisorStatus, WaitOutcome,
};

const DEADLINE: Option<Duration> = Some(Duration::from_secs(30));
const READY: &str = r#"touch "$RESMON_READY_FILE""#;

fn sh(name: &str, script: &str) -> ProcessSpec {
    let mut spec = ProcessSpec::new(name, "/bin/sh");
    spec.args = vec!["-c".to_string(), script.to_string()];
    spec.readiness_timeout = Duration::from_secs(30);
    spec
}

/// A long-running child that reports ready.
fn sleeper(name: &str) -> ProcessSpec {
    sh(name, &format!("{READY}; exec sleep 60"))
}

fn options(dir: &Path) -> SupervisorOptions {
    SupervisorOptions::new(dir).with_grace_period(Duration::from_millis(500))
}

fn start(dir: &Path, specs: Vec<ProcessSpec>) -> SupervisorHandle {
    Supervisor::start(specs, options(dir)).expect("supervisor starts")
}

fn wait(handle: &SupervisorHandle, what: &str, done: impl FnMut(&SupervisorStatus) -> bool) {
    let outcome = handle.wait_until(DEADLINE, done);
    assert_eq!(
        outcome,
        WaitOutcome::Satisfied,
        "waiting for {what}; status: {:#?}",
        handle.status()
    );
}

fn state(status: &SupervisorStatus, name: &str) -> Option<ProcessState> {
    status.process(name).map(|p| p.state)
}

fn all_running(names: &'static [&'static str]) -> impl FnMut(&SupervisorStatus) -> bool {
    move |s| {
        names
            .iter()
            .all(|n| state(s, n) == Some(ProcessState::Running))
    }
}

fn drain(handle: &SupervisorHandle) -> Vec<SupervisorEvent> {
    handle.events().try_iter().collect()
}

fn kinds(events: &[SupervisorEvent], name: &str) -> Vec<EventKind> {
    events
        .iter()
        .filter(|e| e.is_for(name))
        .map(|e| e.kind.clone())
        .collect()
}

/// Whether `pid` exists and is not a zombie. Our children are reaped by the supervisor, but an
/// orphaned grandchild is reaped by init at its own pace and may linger briefly as a zombie.
fn is_alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    let exists = unsafe { libc::kill(pid as libc::pid_t, 0) == 0 };
    let zombie = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|stat| {
            stat.rsplit_once(") ")
                .map(|(_, rest)| rest.starts_with('Z'))
        })
        .unwrap_or(false);
    exists && !zombie
}

fn restart_delays(events: &[SupervisorEvent], name: &str) -> Vec<(u32, Duration)> {
    kinds(events, name)
        .into_iter()
        .filter_map(|k| match k {
            EventKind::Restarting { attempt, delay } => Some((attempt, delay)),
            _ => None,
        })
        .collect()
}

#[test]
fn processes_start_in_order_each_after_the_previous_is_ready() {
    let dir = tempfile::tempdir().unwrap();
    let order = dir.path().join("order");
    let specs: Vec<ProcessSpec> = ["a", "b", "c"]
        .iter()
        .map(|name| {
            let mut spec = sh(
                name,
                &format!(
                    r#"echo "$RESMON_PROCESS_NAME" >> "$ORDER"; echo out-{name}; echo err-{name} >&2; sleep 0.2; {READY}; exec sleep 60"#
                ),
            );
            spec.env.insert("ORDER".into(), order.display().to_string());
            spec
        })
        .collect();
    let mut handle = start(dir.path(), specs);
    wait(&handle, "all running", all_running(&["a", "b", "c"]));

    let events = drain(&handle);
    let lifecycle: Vec<(String, &str)> = events
        .iter()
        .filter_map(|e| {
            let kind = match e.kind {
                EventKind::Started { .. } => "started",
                EventKind::Ready => "ready",
                _ => return None,
            };
            Some((e.process.clone()?, kind))
        })
        .collect();
    let expected: Vec<(String, &str)> = ["a", "b", "c"]
        .iter()
        .flat_map(|n| [(n.to_string(), "started"), (n.to_string(), "ready")])
        .collect();
    assert_eq!(lifecycle, expected);
    assert_eq!(std::fs::read_to_string(&order).unwrap(), "a\nb\nc\n");

    for name in ["a", "b", "c"] {
        let log =
            std::fs::read_to_string(dir.path().join(supervisor::supervisor::LOG_DIR).join(format!("{name}.log"))).unwrap();
        assert!(
            log.contains(&format!("out-{name}")),
            "stdout in {name}.log: {log}"
        );
        assert!(
            log.contains(&format!("err-{name}")),
            "stderr in {name}.log: {log}"
        );
        assert!(
            dir.path()
                .join("run")
                .join(format!("{name}.ready"))
                .exists()
        );
    }
    let report = handle.shutdown().unwrap();
    assert!(!report.failed);
    assert!(
        report
            .processes
            .iter()
            .all(|p| p.starts == 1 && p.restarts == 0 && !p.gave_up)
    );
}

#[test]
fn on_failure_restarts_with_backoff_until_the_budget_is_spent_then_fails_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let mut flaky = sh("flaky", "exit 3");
    flaky.restart = RestartPolicy::OnFailure;
    flaky.max_restarts = 3;
    flaky.backoff_initial = Duration::from_millis(10);
    flaky.backoff_max = Duration::from_millis(25);
    let expected_delays: Vec<(u32, Duration)> =
        (0..3).map(|k| (k + 1, flaky.backoff_delay(k))).collect();
    let mut handle = start(dir.path(), vec![sleeper("steady"), flaky]);

    // A critical process giving up stops the supervisor on its own.
    assert_eq!(handle.wait_until(DEADLINE, |_| false), WaitOutcome::Stopped);
    let report = handle.shutdown().unwrap();
    let events = drain(&handle);

    assert!(report.failed);
    assert_eq!(
        report.shutdown_reason,
        ShutdownReason::CriticalGaveUp("flaky".into())
    );
    let flaky_report = report.process("flaky").unwrap();
    assert_eq!(
        (
            flaky_report.starts,
            flaky_report.restarts,
            flaky_report.gave_up
        ),
        (4, 3, true)
    );
    assert_eq!(flaky_report.last_failure, Some(FailureKind::ExitCode(3)));
    assert_eq!(restart_delays(&events, "flaky"), expected_delays);
    // Delays double, then hit the cap.
    let delays: Vec<Duration> = expected_delays.iter().map(|(_, d)| *d).collect();
    assert_eq!(
        delays,
        vec![
            Duration::from_millis(10),
            Duration::from_millis(20),
            Duration::from_millis(25)
        ]
    );
    let exits = kinds(&events, "flaky")
        .into_iter()
        .filter(|k| {
            *k == EventKind::Exited {
                code: Some(3),
                signal: None,
            }
        })
        .count();
    assert_eq!(exits, 4);
    assert_eq!(kinds(&events, "flaky").last(), Some(&EventKind::GaveUp));
    // The other process was stopped by the shutdown, not given up on.
    let steady = report.process("steady").unwrap();
    assert!(!steady.gave_up);
    assert_eq!(steady.last_exit.and_then(|e| e.signal), Some(libc::SIGTERM));
}

#[test]
fn a_non_critical_process_that_gives_up_stays_dead_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let mut agent = sh("agent-1", "exit 1");
    agent.restart = RestartPolicy::OnFailure;
    agent.max_restarts = 1;
    agent.backoff_initial = Duration::from_millis(10);
    agent.critical = false;
    let mut handle = start(dir.path(), vec![agent, sleeper("base")]);
    wait(&handle, "agent given up and base running", |s| {
        s.process("agent-1").is_some_and(|p| p.gave_up)
            && state(s, "base") == Some(ProcessState::Running)
    });
    assert!(!handle.status().stopped);
    let report = handle.shutdown().unwrap();
    assert!(!report.failed);
    assert_eq!(report.given_up().collect::<Vec<_>>(), vec!["agent-1"]);
    assert_eq!(
        report.process("agent-1").map(|p| (p.starts, p.restarts)),
        Some((2, 1))
    );
}

#[test]
fn never_policy_does_not_restart_a_failure_or_a_clean_exit() {
    let dir = tempfile::tempdir().unwrap();
    let mut failing = sh("failing", "exit 5");
    failing.critical = false;
    let mut done = sh("done", &format!("{READY}; exit 0"));
    done.critical = false;
    let mut handle = start(dir.path(), vec![failing, done, sleeper("last")]);
    wait(&handle, "both settled", |s| {
        state(s, "failing") == Some(ProcessState::GaveUp)
            && state(s, "done") == Some(ProcessState::Exited)
            && state(s, "last") == Some(ProcessState::Running)
    });
    let report = handle.shutdown().unwrap();
    let events = drain(&handle);
    assert!(restart_delays(&events, "failing").is_empty());
    assert!(restart_delays(&events, "done").is_empty());
    let failing = report.process("failing").unwrap();
    assert_eq!((failing.starts, failing.gave_up), (1, true));
    assert_eq!(failing.last_failure, Some(FailureKind::ExitCode(5)));
    let done = report.process("done").unwrap();
    assert_eq!(
        (done.starts, done.gave_up, done.last_failure.clone()),
        (1, false, None)
    );
    assert!(!report.failed);
}

#[test]
fn always_policy_restarts_clean_exits_within_its_budget() {
    let dir = tempfile::tempdir().unwrap();
    let mut looping = sh("looping", &format!("{READY}; exit 0"));
    looping.restart = RestartPolicy::Always;
    looping.max_restarts = 2;
    looping.backoff_initial = Duration::from_millis(10);
    looping.critical = false;
    let mut handle = start(dir.path(), vec![looping]);
    wait(&handle, "budget spent", |s| {
        s.process("looping").is_some_and(|p| p.gave_up)
    });
    let report = handle.shutdown().unwrap();
    let events = drain(&handle);
    let clean_exits = kinds(&events, "looping")
        .into_iter()
        .filter(|k| {
            *k == EventKind::Exited {
                code: Some(0),
                signal: None,
            }
        })
        .count();
    assert_eq!(clean_exits, 3);
    assert_eq!(restart_delays(&events, "looping").len(), 2);
    let looping = report.process("looping").unwrap();
    assert_eq!((looping.starts, looping.restarts), (3, 2));
    assert!(!report.failed);
}

#[test]
fn a_process_not_ready_before_its_deadline_is_killed_and_handled_as_a_failure() {
    let dir = tempfile::tempdir().unwrap();
    let mut slow = sh("slow", "exec sleep 60");
    slow.readiness_timeout = Duration::from_millis(300);
    slow.critical = false;
    let mut handle = start(dir.path(), vec![slow, sleeper("next")]);
    wait(&handle, "slow given up, next running", |s| {
        state(s, "slow") == Some(ProcessState::GaveUp)
            && state(s, "next") == Some(ProcessState::Running)
    });
    let report = handle.shutdown().unwrap();
    let slow_events = kinds(&drain(&handle), "slow");
    let timeout_at = slow_events
        .iter()
        .position(|k| *k == EventKind::ReadinessTimeout);
    let killed_at = slow_events.iter().position(|k| {
        *k == EventKind::Exited {
            code: None,
            signal: Some(libc::SIGKILL),
        }
    });
    assert!(
        timeout_at.is_some() && killed_at > timeout_at,
        "events: {slow_events:?}"
    );
    assert!(!slow_events.contains(&EventKind::Ready));
    assert_eq!(
        report.process("slow").unwrap().last_failure,
        Some(FailureKind::ReadinessTimeout)
    );
}

#[test]
fn a_process_whose_heartbeat_goes_stale_is_killed_while_a_beating_one_lives() {
    let dir = tempfile::tempdir().unwrap();
    let mut silent = sleeper("silent");
    silent.liveness_timeout = Some(Duration::from_millis(500));
    silent.critical = false;
    let mut beating = sh(
        "beating",
        &format!(r#"{READY}; while :; do touch "$RESMON_HEARTBEAT_FILE"; sleep 0.05; done"#),
    );
    beating.liveness_timeout = Some(Duration::from_secs(5));
    let mut handle = start(dir.path(), vec![beating, silent]);
    wait(&handle, "silent given up", |s| {
        s.process("silent").is_some_and(|p| p.gave_up)
    });
    assert_eq!(
        state(&handle.status(), "beating"),
        Some(ProcessState::Running)
    );
    let report = handle.shutdown().unwrap();
    let events = drain(&handle);
    let silent_events = kinds(&events, "silent");
    assert!(silent_events.contains(&EventKind::LivenessTimeout));
    assert!(silent_events.contains(&EventKind::Exited {
        code: None,
        signal: Some(libc::SIGKILL)
    }));
    assert!(!kinds(&events, "beating").contains(&EventKind::LivenessTimeout));
    assert_eq!(
        report.process("silent").unwrap().last_failure,
        Some(FailureKind::LivenessTimeout)
    );
    assert!(!report.failed);
}

#[test]
fn shutdown_goes_in_reverse_order_escalates_to_sigkill_and_leaves_nothing_alive() {
    let dir = tempfile::tempdir().unwrap();
    let grandchild_file = dir.path().join("grandchild.pid");
    let stubborn = sh(
        "stubborn",
        &format!("trap '' TERM; {READY}; while :; do sleep 0.1; done"),
    );
    let mut parent = sh(
        "parent",
        &format!(r#"sleep 60 & echo $! > "$OUT"; {READY}; wait"#),
    );
    parent
        .env
        .insert("OUT".into(), grandchild_file.display().to_string());
    let mut handle = start(dir.path(), vec![sleeper("first"), stubborn, parent]);
    wait(
        &handle,
        "all running",
        all_running(&["first", "stubborn", "parent"]),
    );
    let pids: Vec<u32> = ["first", "stubborn", "parent"]
        .iter()
        .map(|n| handle.pid(n).unwrap())
        .collect();
    let grandchild: u32 = std::fs::read_to_string(&grandchild_file)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert!(is_alive(grandchild));

    let report = handle.shutdown().unwrap();
    let events = drain(&handle);
    let shutdown_at = events
        .iter()
        .position(|e| matches!(e.kind, EventKind::ShutdownStarted { .. }))
        .unwrap();
    let exit_order: Vec<&str> = events[shutdown_at..]
        .iter()
        .filter(|e| matches!(e.kind, EventKind::Exited { .. }))
        .filter_map(|e| e.process.as_deref())
        .collect();
    assert_eq!(exit_order, vec!["parent", "stubborn", "first"]);
    assert!(kinds(&events, "stubborn").contains(&EventKind::KillEscalated));
    assert!(!kinds(&events, "first").contains(&EventKind::KillEscalated));
    assert_eq!(
        report
            .process("stubborn")
            .unwrap()
            .last_exit
            .and_then(|e| e.signal),
        Some(libc::SIGKILL)
    );
    assert_eq!(
        report
            .process("first")
            .unwrap()
            .last_exit
            .and_then(|e| e.signal),
        Some(libc::SIGTERM)
    );
    assert_eq!(
        events.last().map(|e| &e.kind),
        Some(&EventKind::ShutdownComplete)
    );
    assert_eq!(report.shutdown_reason, ShutdownReason::Requested);
    assert!(!report.failed);
    for pid in pids.iter().chain([&grandchild]) {
        assert!(!is_alive(*pid), "pid {pid} still alive");
    }
    // Shutting down again returns the same report.
    assert_eq!(handle.shutdown().unwrap(), report);
}

#[test]
fn dropping_the_handle_stops_every_child() {
    let dir = tempfile::tempdir().unwrap();
    let handle = start(dir.path(), vec![sleeper("one"), sleeper("two")]);
    wait(&handle, "all running", all_running(&["one", "two"]));
    let pids: Vec<u32> = ["one", "two"]
        .iter()
        .map(|n| handle.pid(n).unwrap())
        .collect();
    assert!(pids.iter().all(|p| is_alive(*p)));
    drop(handle);
    for pid in pids {
        assert!(!is_alive(pid), "pid {pid} still alive");
    }
}

#[test]
fn killing_a_process_triggers_its_restart_policy() {
    let dir = tempfile::tempdir().unwrap();
    let mut agent = sleeper("agent");
    agent.restart = RestartPolicy::OnFailure;
    agent.backoff_initial = Duration::from_millis(10);
    let mut handle = start(dir.path(), vec![agent]);
    wait(&handle, "agent running", all_running(&["agent"]));
    let first_pid = handle.pid("agent").unwrap();
    handle.kill("agent", libc::SIGKILL).unwrap();
    wait(&handle, "agent restarted", |s| {
        s.process("agent")
            .is_some_and(|p| p.restarts == 1 && p.state == ProcessState::Running)
    });
    let second_pid = handle.pid("agent").unwrap();
    assert_ne!(first_pid, second_pid);
    assert!(!is_alive(first_pid));
    assert_eq!(handle.restarts("agent"), Some(1));
    assert_eq!(handle.restarts("nobody"), None);
    assert!(
        matches!(handle.kill("nobody", libc::SIGTERM), Err(SupervisorError::UnknownProcess(n)) if n == "nobody")
    );

    let events = kinds(&drain(&handle), "agent");
    let sent = events.iter().position(|k| {
        *k == EventKind::SignalSent {
            signal: libc::SIGKILL,
        }
    });
    let exited = events.iter().position(|k| {
        *k == EventKind::Exited {
            code: None,
            signal: Some(libc::SIGKILL),
        }
    });
    let restarting = events
        .iter()
        .position(|k| matches!(k, EventKind::Restarting { attempt: 1, .. }));
    assert!(
        sent.is_some() && sent < exited && exited < restarting,
        "events: {events:?}"
    );
    let report = handle.shutdown().unwrap();
    assert_eq!(
        report.process("agent").map(|p| (p.starts, p.restarts)),
        Some((2, 1))
    );
    assert!(matches!(
        handle.kill("agent", libc::SIGTERM),
        Err(SupervisorError::Stopped)
    ));
}

#[test]
fn run_until_exit_of_ends_the_run_when_the_named_process_exits_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let agent_ready = dir.path().join("run").join("agent.ready");
    let mut world = sh(
        "world",
        &format!(r#"{READY}; while [ ! -e "$AGENT_READY" ]; do sleep 0.05; done; exit 0"#),
    );
    world
        .env
        .insert("AGENT_READY".into(), agent_ready.display().to_string());
    let mut handle = start(dir.path(), vec![world, sleeper("agent")]);
    assert!(matches!(
        handle.run_until_exit_of("nobody"),
        Err(SupervisorError::UnknownProcess(_))
    ));
    let report = handle.run_until_exit_of("world").unwrap();
    assert!(!report.failed);
    assert_eq!(report.shutdown_reason, ShutdownReason::Requested);
    let world = report.process("world").unwrap();
    assert_eq!(
        (world.starts, world.last_exit.map(|e| e.success())),
        (1, Some(true))
    );
    let agent = report.process("agent").unwrap();
    assert_eq!(agent.last_exit.and_then(|e| e.signal), Some(libc::SIGTERM));
}

#[test]
fn run_until_exit_of_reports_failure_when_the_named_process_fails() {
    let dir = tempfile::tempdir().unwrap();
    let mut handle = start(dir.path(), vec![sh("world", "exit 2"), sleeper("agent")]);
    let report = handle.run_until_exit_of("world").unwrap();
    assert!(report.failed);
    assert_eq!(
        report.shutdown_reason,
        ShutdownReason::CriticalGaveUp("world".into())
    );
    assert_eq!(report.process("agent").map(|p| p.starts), Some(0));
}

#[test]
fn commands_resolve_against_the_binary_directory() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join("bin");
    std::fs::create_dir(&bin).unwrap();
    let tool = bin.join("tool");
    std::fs::write(&tool, format!("#!/bin/sh\n{READY}\nexec sleep 60\n")).unwrap();
    std::fs::set_permissions(&tool, std::fs::Permissions::from_mode(0o755)).unwrap();
    let not_executable = bin.join("plain");
    std::fs::write(&not_executable, "#!/bin/sh\nexit 0\n").unwrap();
    std::fs::set_permissions(&not_executable, std::fs::Permissions::from_mode(0o644)).unwrap();

    let mut plain = ProcessSpec::new("plain", "plain");
    plain.critical = false;
    let specs = vec![ProcessSpec::new("tool", "tool"), plain];
    let run_dir = dir.path().join("run-dir");
    let mut handle = Supervisor::start(specs, options(&run_dir).with_bin_dir(&bin)).unwrap();
    wait(&handle, "tool running, plain given up", |s| {
        state(s, "tool") == Some(ProcessState::Running)
            && state(s, "plain") == Some(ProcessState::GaveUp)
    });
    let report = handle.shutdown().unwrap();
    let plain_events = kinds(&drain(&handle), "plain");
    assert!(
        matches!(plain_events.first(), Some(EventKind::SpawnFailed { .. })),
        "{plain_events:?}"
    );
    assert!(matches!(
        report.process("plain").unwrap().last_failure,
        Some(FailureKind::SpawnFailed(_))
    ));
    assert_eq!(report.process("plain").unwrap().starts, 0);
}

#[test]
fn invalid_process_sets_are_rejected_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let start_err = |specs| {
        Supervisor::start(specs, options(dir.path()))
            .err()
            .expect("rejected")
    };
    assert!(matches!(start_err(vec![]), SupervisorError::NoProcesses));
    assert!(matches!(
        start_err(vec![sleeper("twin"), sleeper("twin")]),
        SupervisorError::DuplicateName(n) if n == "twin"
    ));
    assert!(matches!(
        start_err(vec![sleeper("bad/name")]),
        SupervisorError::InvalidName(_)
    ));
    let missing = start_err(vec![ProcessSpec::new("ghost", "/nonexistent/ghost")]);
    assert!(matches!(&missing, SupervisorError::MissingExecutable { name, .. } if name == "ghost"));
    assert!(missing.to_string().contains("/nonexistent/ghost"));
}

#[test]
fn a_launch_file_drives_the_supervisor() {
    let dir = tempfile::tempdir().unwrap();
    let text = r#"
        [supervisor]
        grace_period_s = 0.5
        [[process]]
        name = "world"
        command = "/bin/sh"
        args = ["-c", "touch \"$RESMON_READY_FILE\"; exec sleep 60"]
        [[process]]
        name = "agent-{robot}"
        for_each = "robot"
        command = "/bin/sh"
        args = ["-c", "echo {robot} {mode} > \"$OUT/$RESMON_PROCESS_NAME\"; touch \"$RESMON_READY_FILE\"; exec sleep 60"]
        env = { OUT = "{run_dir}" }
    "#;
    let launch = LaunchFile::from_toml_str(text).unwrap();
    let vars = BTreeMap::from([
        ("run_dir".to_string(), dir.path().display().to_string()),
        ("mode".to_string(), "test".to_string()),
    ]);
    let specs = launch.expand(&vars, &[5, 2]).unwrap();
    let options = SupervisorOptions::from_settings(&launch.supervisor, dir.path()).unwrap();
    assert_eq!(options.grace_period, Duration::from_millis(500));
    let mut handle = Supervisor::start(specs, options).unwrap();
    wait(
        &handle,
        "all running",
        all_running(&["world", "agent-5", "agent-2"]),
    );
    let started: Vec<String> = drain(&handle)
        .into_iter()
        .filter(|e| matches!(e.kind, EventKind::Started { .. }))
        .filter_map(|e| e.process)
        .collect();
    assert_eq!(started, vec!["world", "agent-5", "agent-2"]);
    for robot in [5, 2] {
        let written = std::fs::read_to_string(dir.path().join(format!("agent-{robot}"))).unwrap();
        assert_eq!(written.trim(), format!("{robot} test"));
    }
    let report = handle.shutdown().unwrap();
    assert!(report.processes.iter().all(|p| p.starts == 1));
    // Agents are not critical by default, the world is.
    assert_eq!(
        report
            .processes
            .iter()
            .map(|p| p.critical)
            .collect::<Vec<_>>(),
        vec![true, false, false]
    );
}

#[test]
fn a_process_given_a_real_time_priority_runs_at_it_and_the_others_do_not() {
    if let Err(e) = supervisor::scheduling::check_rt_priority(3) {
        // Only root or a process with an RLIMIT_RTPRIO may; CI runs as root.
        eprintln!("skipped: {e}");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut fifo = sleeper("fifo");
    fifo.rt_priority = Some(3);
    let mut handle = start(dir.path(), vec![fifo, sleeper("normal")]);
    wait(&handle, "both running", all_running(&["fifo", "normal"]));
    let of = |name| supervisor::scheduling::scheduling_of(handle.pid(name).unwrap()).unwrap();
    assert_eq!(of("fifo"), (libc::SCHED_FIFO, 3));
    assert_eq!(of("normal"), (libc::SCHED_OTHER, 0));
    handle.shutdown().unwrap();
    let log = std::fs::read_to_string(dir.path().join("logs/fifo.log")).unwrap();
    assert!(log.contains("start #1 of `fifo` (SCHED_FIFO 3)"), "{log}");
}
