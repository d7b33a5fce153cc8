//! A process supervisor: starts a set of executables in order, waits for each to report
//! readiness, watches heartbeats, restarts failed processes with backoff inside a budget, and
//! stops everything in reverse order.
//!
//! # Protocol with the children
//! Each child gets these environment variables:
//! - `RESMON_READY_FILE=<run_dir>/run/<name>.ready`: the child creates this file once it is ready
//!   (like systemd's `READY=1`). Unless `wait_ready = false`, it must do so before its readiness
//!   deadline, and the next process starts only after that.
//! - `RESMON_HEARTBEAT_FILE=<run_dir>/run/<name>.alive`: with `liveness_timeout`, the child must
//!   touch (update the mtime of) this file at least that often once ready.
//! - `RESMON_PROCESS_NAME=<name>` and `RESMON_RESTART_COUNT=<restarts so far>`.
//!
//! stdout and stderr are appended to `<run_dir>/logs/<name>.log`, with a header line per start.
//!
//! # Process groups and signals
//! Every child leads its own process group, and every signal the supervisor sends goes to the
//! whole group, so a child's own subprocesses are stopped with it; when a child exits, whatever
//! is left of its group is SIGKILLed before the child is reaped. Because children are not in
//! the terminal's foreground group, Ctrl-C reaches only the supervisor's process: with
//! [`install_signal_handlers`] it turns SIGINT/SIGTERM into an orderly reverse-order shutdown
//! (a second signal skips the remaining grace periods). On Linux every child also gets
//! `PR_SET_PDEATHSIG = SIGKILL`, so if the supervisor dies abruptly its children die too.
//!
//! All children are owned and reaped by one supervisor thread; the [`SupervisorHandle`] talks to
//! it over channels, and dropping the handle shuts everything down.

use std::collections::VecDeque;
use std::fmt;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use crossbeam::channel::{self, Receiver, RecvTimeoutError, Sender};

use crate::launch::{
    LaunchError, ProcessSpec, RestartPolicy, SupervisorSettings, validate_process_name,
};

/// The folder of a run directory holding each process's `<name>.log`.
pub const LOG_DIR: &str = "logs";

/// Environment variable naming the file a child creates when it is ready.
pub const READY_FILE_ENV: &str = "RESMON_READY_FILE";
/// Environment variable naming the file a child touches to show it is alive.
pub const HEARTBEAT_FILE_ENV: &str = "RESMON_HEARTBEAT_FILE";
/// Environment variable holding the child's process name.
pub const PROCESS_NAME_ENV: &str = "RESMON_PROCESS_NAME";
/// Environment variable holding how many times this process has been restarted.
pub const RESTART_COUNT_ENV: &str = "RESMON_RESTART_COUNT";

/// Errors from starting or talking to the supervisor.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    #[error("no processes to supervise")]
    NoProcesses,
    #[error("invalid process name: {0}")]
    InvalidName(String),
    #[error("duplicate process name `{0}`")]
    DuplicateName(String),
    #[error("process `{name}`: executable {} does not exist", path.display())]
    MissingExecutable { name: String, path: PathBuf },
    #[error("cannot create {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("invalid supervisor settings: {0}")]
    Settings(#[from] LaunchError),
    #[error("unknown process `{0}`")]
    UnknownProcess(String),
    #[error("process `{0}` is not running")]
    NotRunning(String),
    #[error("cannot send signal {signal} to process `{name}`: {source}")]
    Signal {
        name: String,
        signal: i32,
        #[source]
        source: io::Error,
    },
    #[error("cannot install the handler for signal {signal}: {source}")]
    SignalHandler {
        signal: i32,
        #[source]
        source: io::Error,
    },
    #[error("cannot start the supervisor thread: {0}")]
    Thread(#[source] io::Error),
    #[error("the supervisor has stopped")]
    Stopped,
    #[error("the supervisor thread panicked")]
    ThreadPanicked,
}

type Result<T> = std::result::Result<T, SupervisorError>;

/// Run-wide settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SupervisorOptions {
    /// Root of `logs/` and `run/`; created if missing.
    pub run_dir: PathBuf,
    /// Directory relative commands are resolved against; `None` leaves them to `PATH`.
    pub bin_dir: Option<PathBuf>,
    /// Time between SIGTERM and SIGKILL for each process on shutdown.
    pub grace_period: Duration,
    /// How often the supervisor thread checks its children.
    pub poll_interval: Duration,
    /// Shut down when [`install_signal_handlers`] has caught SIGINT or SIGTERM.
    pub stop_on_signal: bool,
}

impl SupervisorOptions {
    pub fn new(run_dir: impl Into<PathBuf>) -> Self {
        Self {
            run_dir: run_dir.into(),
            bin_dir: None,
            grace_period: Duration::from_secs(2),
            poll_interval: Duration::from_millis(20),
            stop_on_signal: true,
        }
    }

    /// Options taking the grace period from a launch file's `[supervisor]` table.
    pub fn from_settings(
        settings: &SupervisorSettings,
        run_dir: impl Into<PathBuf>,
    ) -> Result<Self> {
        Ok(Self {
            grace_period: settings.grace_period()?,
            ..Self::new(run_dir)
        })
    }

    pub fn with_bin_dir(mut self, bin_dir: impl Into<PathBuf>) -> Self {
        self.bin_dir = Some(bin_dir.into());
        self
    }

    pub fn with_grace_period(mut self, grace_period: Duration) -> Self {
        self.grace_period = grace_period;
        self
    }
}

/// Where the executable of `command` is: absolute paths and paths without a `bin_dir` as given,
/// anything else under `bin_dir`.
pub fn resolve_command(command: &str, bin_dir: Option<&Path>) -> PathBuf {
    let path = Path::new(command);
    match bin_dir {
        Some(dir) if !path.is_absolute() => dir.join(path),
        _ => path.to_path_buf(),
    }
}

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExitInfo {
    /// Exit code, if it exited normally.
    pub code: Option<i32>,
    /// Signal number, if a signal killed it.
    pub signal: Option<i32>,
}

impl ExitInfo {
    pub fn success(&self) -> bool {
        self.code == Some(0)
    }

    /// The failure this exit represents, if it is not a clean exit.
    pub fn failure(&self) -> Option<FailureKind> {
        match (self.code, self.signal) {
            (Some(0), _) => None,
            (Some(code), _) => Some(FailureKind::ExitCode(code)),
            (None, Some(signal)) => Some(FailureKind::Signal(signal)),
            (None, None) => Some(FailureKind::Unknown),
        }
    }

    fn from_status(status: std::process::ExitStatus) -> Self {
        Self {
            code: status.code(),
            signal: status.signal(),
        }
    }
}

impl fmt::Display for ExitInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.code, self.signal) {
            (Some(code), _) => write!(f, "exit code {code}"),
            (None, Some(signal)) => write!(f, "signal {signal}"),
            (None, None) => write!(f, "unknown status"),
        }
    }
}

/// Why a process counted as failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FailureKind {
    ExitCode(i32),
    Signal(i32),
    ReadinessTimeout,
    LivenessTimeout,
    SpawnFailed(String),
    /// The exit status could not be read.
    Unknown,
}

/// Why the supervisor shut down.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShutdownReason {
    /// [`SupervisorHandle::shutdown`], [`SupervisorHandle::run_until_exit_of`] or drop.
    Requested,
    /// SIGINT or SIGTERM caught by [`install_signal_handlers`].
    SignalReceived,
    /// A critical process exceeded its restart budget (or failed under `restart = "never"`).
    CriticalGaveUp(String),
}

/// What happened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EventKind {
    /// A new instance was spawned; `start` counts from 1.
    Started {
        pid: u32,
        start: u32,
    },
    SpawnFailed {
        error: String,
    },
    /// The instance created its ready file.
    Ready,
    ReadinessTimeout,
    LivenessTimeout,
    /// The supervisor sent `signal` to the process group (shutdown, timeout kill or `kill`).
    SignalSent {
        signal: i32,
    },
    /// The grace period ran out and the process group gets SIGKILL.
    KillEscalated,
    /// The instance was reaped.
    Exited {
        code: Option<i32>,
        signal: Option<i32>,
    },
    /// A restart is scheduled after `delay`; `attempt` counts restarts from 1.
    Restarting {
        attempt: u32,
        delay: Duration,
    },
    /// The process failed and will not be restarted (policy `never`, or budget exhausted).
    GaveUp,
    ShutdownStarted {
        reason: ShutdownReason,
    },
    /// Every child has been reaped; this is the last event.
    ShutdownComplete,
}

/// One supervisor event; `time` is measured from [`Supervisor::start`], `process` is `None` for
/// supervisor-wide events.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SupervisorEvent {
    pub time: Duration,
    pub process: Option<String>,
    pub kind: EventKind,
}

impl SupervisorEvent {
    pub fn is_for(&self, name: &str) -> bool {
        self.process.as_deref() == Some(name)
    }
}

impl fmt::Display for SupervisorEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "[{:9.3}s] {}: ",
            self.time.as_secs_f64(),
            self.process.as_deref().unwrap_or("supervisor")
        )?;
        match &self.kind {
            EventKind::Started { pid, start } => write!(f, "started (pid {pid}, start #{start})"),
            EventKind::SpawnFailed { error } => write!(f, "failed to spawn: {error}"),
            EventKind::Ready => write!(f, "ready"),
            EventKind::ReadinessTimeout => write!(f, "not ready before its deadline, killing"),
            EventKind::LivenessTimeout => write!(f, "heartbeat too old, killing"),
            EventKind::SignalSent { signal } => write!(f, "sent signal {signal}"),
            EventKind::KillEscalated => write!(f, "grace period over, sending SIGKILL"),
            EventKind::Exited { code, signal } => write!(
                f,
                "exited ({})",
                ExitInfo {
                    code: *code,
                    signal: *signal
                }
            ),
            EventKind::Restarting { attempt, delay } => {
                write!(f, "restart #{attempt} in {:.3}s", delay.as_secs_f64())
            }
            EventKind::GaveUp => write!(f, "gave up"),
            EventKind::ShutdownStarted { reason } => write!(f, "shutting down ({reason:?})"),
            EventKind::ShutdownComplete => write!(f, "shutdown complete"),
        }
    }
}

/// Where a process is in its life cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProcessState {
    NotStarted,
    /// Spawned, waiting for its ready file.
    Starting,
    /// Ready (or spawned with `wait_ready = false`).
    Running,
    /// Waiting for its restart delay.
    BackingOff,
    /// Exited cleanly and is not restarted.
    Exited,
    GaveUp,
    /// Stopped by the shutdown.
    Stopped,
}

/// A snapshot of one process.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessStatus {
    pub name: String,
    pub state: ProcessState,
    pub pid: Option<u32>,
    pub starts: u32,
    pub restarts: u32,
    /// Clean exits (code 0) outside the shutdown.
    pub clean_exits: u32,
    pub last_exit: Option<ExitInfo>,
    pub last_failure: Option<FailureKind>,
    pub gave_up: bool,
    pub critical: bool,
}

/// A snapshot of the whole supervisor.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SupervisorStatus {
    /// In start order.
    pub processes: Vec<ProcessStatus>,
    pub shutting_down: bool,
    /// The supervisor thread has finished: every child is reaped.
    pub stopped: bool,
    /// A critical process gave up.
    pub failed: bool,
}

impl SupervisorStatus {
    pub fn process(&self, name: &str) -> Option<&ProcessStatus> {
        self.processes.iter().find(|p| p.name == name)
    }
}

/// The outcome of one process over the whole run.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessReport {
    pub name: String,
    pub starts: u32,
    pub restarts: u32,
    pub last_exit: Option<ExitInfo>,
    pub last_failure: Option<FailureKind>,
    pub gave_up: bool,
    pub critical: bool,
}

/// The outcome of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct SupervisorReport {
    /// In start order.
    pub processes: Vec<ProcessReport>,
    /// A critical process gave up, or the process `run_until_exit_of` waited for did.
    pub failed: bool,
    pub shutdown_reason: ShutdownReason,
}

impl SupervisorReport {
    pub fn process(&self, name: &str) -> Option<&ProcessReport> {
        self.processes.iter().find(|p| p.name == name)
    }

    /// Names of the processes the supervisor gave up on (e.g. robots the base station should
    /// treat as lost).
    pub fn given_up(&self) -> impl Iterator<Item = &str> {
        self.processes
            .iter()
            .filter(|p| p.gave_up)
            .map(|p| p.name.as_str())
    }
}

/// What [`SupervisorHandle::wait_until`] stopped waiting for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitOutcome {
    /// The condition held.
    Satisfied,
    /// The supervisor stopped before the condition held.
    Stopped,
    TimedOut,
}

// ---------------------------------------------------------------------------------------------
// Signal handling

static SIGNALS_RECEIVED: AtomicUsize = AtomicUsize::new(0);

extern "C" fn record_signal(_signal: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    SIGNALS_RECEIVED.fetch_add(1, Ordering::SeqCst);
}

/// Installs SIGINT and SIGTERM handlers that ask every supervisor with `stop_on_signal` to shut
/// down gracefully; a second signal skips the remaining grace periods.
pub fn install_signal_handlers() -> Result<()> {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the action is fully initialised (zeroed, empty mask) and the handler only
        // touches an atomic.
        let rc = unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = record_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::sigemptyset(&mut action.sa_mask);
            action.sa_flags = libc::SA_RESTART;
            libc::sigaction(signal, &action, std::ptr::null_mut())
        };
        if rc != 0 {
            return Err(SupervisorError::SignalHandler {
                signal,
                source: io::Error::last_os_error(),
            });
        }
    }
    Ok(())
}

/// Whether a handler installed by [`install_signal_handlers`] has caught a signal.
pub fn signal_received() -> bool {
    SIGNALS_RECEIVED.load(Ordering::SeqCst) > 0
}

// ---------------------------------------------------------------------------------------------
// Child process primitives

/// Sends `signal` to the process group led by `pid`, or to `pid` alone if it left its group.
fn signal_group(pid: u32, signal: i32) -> io::Result<()> {
    let pid = pid as libc::pid_t;
    // SAFETY: kill has no memory-safety preconditions.
    if unsafe { libc::kill(-pid, signal) } == 0 {
        return Ok(());
    }
    let group_error = io::Error::last_os_error();
    if group_error.raw_os_error() != Some(libc::ESRCH) {
        return Err(group_error);
    }
    // SAFETY: as above.
    if unsafe { libc::kill(pid, signal) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Whether the child has terminated, without reaping it (so its pid and process group id cannot
/// be reused before [`reap`]).
fn has_exited(child: &Child) -> bool {
    // SAFETY: siginfo is plain data; waitid writes into it.
    unsafe {
        let mut info: libc::siginfo_t = std::mem::zeroed();
        let rc = libc::waitid(
            libc::P_PID,
            child.id() as libc::id_t,
            &mut info,
            libc::WEXITED | libc::WNOHANG | libc::WNOWAIT,
        );
        // An error (ECHILD) means there is nothing left to wait for.
        rc != 0 || info.si_pid() != 0
    }
}

/// Kills what is left of the child's process group, then reaps the child.
fn reap(mut child: Child) -> ExitInfo {
    let _ = signal_group(child.id(), libc::SIGKILL);
    match child.wait() {
        Ok(status) => ExitInfo::from_status(status),
        Err(_) => ExitInfo {
            code: None,
            signal: None,
        },
    }
}

// ---------------------------------------------------------------------------------------------
// The supervisor thread

enum Phase {
    NotStarted,
    Starting { child: Child, deadline: Instant },
    Running { child: Child, since: SystemTime },
    BackingOff { until: Instant },
    Exited,
    GaveUp,
    Stopped,
}

impl Phase {
    fn state(&self) -> ProcessState {
        match self {
            Phase::NotStarted => ProcessState::NotStarted,
            Phase::Starting { .. } => ProcessState::Starting,
            Phase::Running { .. } => ProcessState::Running,
            Phase::BackingOff { .. } => ProcessState::BackingOff,
            Phase::Exited => ProcessState::Exited,
            Phase::GaveUp => ProcessState::GaveUp,
            Phase::Stopped => ProcessState::Stopped,
        }
    }

    fn child(&self) -> Option<&Child> {
        match self {
            Phase::Starting { child, .. } | Phase::Running { child, .. } => Some(child),
            _ => None,
        }
    }

    fn take_child(&mut self) -> Option<Child> {
        match std::mem::replace(self, Phase::Stopped) {
            Phase::Starting { child, .. } | Phase::Running { child, .. } => Some(child),
            other => {
                *self = other;
                None
            }
        }
    }
}

struct Managed {
    spec: ProcessSpec,
    program: PathBuf,
    ready_file: PathBuf,
    heartbeat_file: PathBuf,
    log_file: PathBuf,
    phase: Phase,
    ever_ready: bool,
    starts: u32,
    restarts: u32,
    clean_exits: u32,
    recent_restarts: VecDeque<Instant>,
    last_exit: Option<ExitInfo>,
    last_failure: Option<FailureKind>,
    gave_up: bool,
}

impl Managed {
    fn status(&self) -> ProcessStatus {
        ProcessStatus {
            name: self.spec.name.clone(),
            state: self.phase.state(),
            pid: self.phase.child().map(Child::id),
            starts: self.starts,
            restarts: self.restarts,
            clean_exits: self.clean_exits,
            last_exit: self.last_exit,
            last_failure: self.last_failure.clone(),
            gave_up: self.gave_up,
            critical: self.spec.critical,
        }
    }

    fn report(&self) -> ProcessReport {
        ProcessReport {
            name: self.spec.name.clone(),
            starts: self.starts,
            restarts: self.restarts,
            last_exit: self.last_exit,
            last_failure: self.last_failure.clone(),
            gave_up: self.gave_up,
            critical: self.spec.critical,
        }
    }

    /// Whether the next process in start order may start.
    fn lets_next_start(&self) -> bool {
        let started = !matches!(self.phase, Phase::NotStarted);
        let settled = matches!(self.phase, Phase::Exited | Phase::GaveUp | Phase::Stopped);
        (started && !self.spec.wait_ready) || self.ever_ready || settled
    }
}

/// What [`Supervisor::poll`] has to do for one process.
enum Check {
    Nothing,
    Exited,
    BecameReady,
    ReadinessTimeout,
    LivenessTimeout,
    RestartDue,
}

enum Request {
    Shutdown,
    Kill {
        name: String,
        signal: i32,
        reply: Sender<Result<()>>,
    },
}

struct Shared {
    status: Mutex<SupervisorStatus>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, SupervisorStatus> {
        self.status
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// The supervisor; see [`Supervisor::start`].
pub struct Supervisor {
    processes: Vec<Managed>,
    options: SupervisorOptions,
    started_at: Instant,
    events: Sender<SupervisorEvent>,
    shared: Arc<Shared>,
    /// Index of the next process in start order that has not been let through yet.
    start_cursor: usize,
    pending_shutdown: Option<ShutdownReason>,
    shutting_down: bool,
    failed: bool,
}

impl Supervisor {
    /// Validates the specs, prepares the run directory and starts the supervisor thread.
    pub fn start(specs: Vec<ProcessSpec>, options: SupervisorOptions) -> Result<SupervisorHandle> {
        if specs.is_empty() {
            return Err(SupervisorError::NoProcesses);
        }
        let logs = options.run_dir.join(LOG_DIR);
        let run = options.run_dir.join("run");
        for dir in [&logs, &run] {
            fs::create_dir_all(dir).map_err(|source| SupervisorError::Io {
                path: dir.clone(),
                source,
            })?;
        }
        let mut processes: Vec<Managed> = Vec::with_capacity(specs.len());
        for spec in specs {
            validate_process_name(&spec.name).map_err(SupervisorError::InvalidName)?;
            if processes.iter().any(|p| p.spec.name == spec.name) {
                return Err(SupervisorError::DuplicateName(spec.name));
            }
            let program = resolve_command(&spec.command, options.bin_dir.as_deref());
            // Bare names without a bin_dir are looked up in PATH at spawn time.
            if program.components().count() > 1 && !program.is_file() {
                return Err(SupervisorError::MissingExecutable {
                    name: spec.name,
                    path: program,
                });
            }
            processes.push(Managed {
                program,
                ready_file: run.join(format!("{}.ready", spec.name)),
                heartbeat_file: run.join(format!("{}.alive", spec.name)),
                log_file: logs.join(format!("{}.log", spec.name)),
                phase: Phase::NotStarted,
                ever_ready: false,
                starts: 0,
                restarts: 0,
                clean_exits: 0,
                recent_restarts: VecDeque::new(),
                last_exit: None,
                last_failure: None,
                gave_up: false,
                spec,
            });
        }

        let (event_tx, event_rx) = channel::unbounded();
        let (request_tx, request_rx) = channel::unbounded();
        let shared = Arc::new(Shared {
            status: Mutex::new(SupervisorStatus::default()),
            changed: Condvar::new(),
        });
        let supervisor = Supervisor {
            processes,
            options,
            started_at: Instant::now(),
            events: event_tx,
            shared: Arc::clone(&shared),
            start_cursor: 0,
            pending_shutdown: None,
            shutting_down: false,
            failed: false,
        };
        supervisor.publish(false);
        let thread = std::thread::Builder::new()
            .name("resmon-supervisor".to_string())
            .spawn(move || supervisor.run(request_rx))
            .map_err(SupervisorError::Thread)?;
        Ok(SupervisorHandle {
            requests: request_tx,
            events: event_rx,
            shared,
            thread: Some(thread),
            report: None,
        })
    }

    fn run(mut self, requests: Receiver<Request>) -> SupervisorReport {
        let reason = loop {
            match requests.recv_timeout(self.options.poll_interval) {
                Ok(Request::Shutdown) | Err(RecvTimeoutError::Disconnected) => {
                    break ShutdownReason::Requested;
                }
                Ok(Request::Kill {
                    name,
                    signal,
                    reply,
                }) => {
                    let _ = reply.send(self.send_signal(&name, signal));
                }
                Err(RecvTimeoutError::Timeout) => {}
            }
            if self.options.stop_on_signal && signal_received() {
                break ShutdownReason::SignalReceived;
            }
            self.tick();
            if let Some(reason) = self.pending_shutdown.take() {
                break reason;
            }
            self.publish(false);
        };
        self.shutdown(reason.clone());
        let report = SupervisorReport {
            processes: self.processes.iter().map(Managed::report).collect(),
            failed: self.failed,
            shutdown_reason: reason,
        };
        self.publish(true);
        report
    }

    fn emit(&self, process: Option<usize>, kind: EventKind) {
        let event = SupervisorEvent {
            time: self.started_at.elapsed(),
            process: process.map(|i| self.processes[i].spec.name.clone()),
            kind,
        };
        match &event.kind {
            EventKind::GaveUp
            | EventKind::SpawnFailed { .. }
            | EventKind::ReadinessTimeout
            | EventKind::LivenessTimeout => {
                tracing::warn!("{event}")
            }
            _ => tracing::info!("{event}"),
        }
        // The handle may be gone while shutting down; events are then just dropped.
        let _ = self.events.send(event);
        self.publish(false);
    }

    fn publish(&self, stopped: bool) {
        let mut status = self.shared.lock();
        *status = SupervisorStatus {
            processes: self.processes.iter().map(Managed::status).collect(),
            shutting_down: self.shutting_down,
            stopped,
            failed: self.failed,
        };
        self.shared.changed.notify_all();
    }

    fn tick(&mut self) {
        for index in 0..self.processes.len() {
            self.poll(index);
            if self.pending_shutdown.is_some() {
                return;
            }
        }
        self.advance_start_order();
    }

    fn advance_start_order(&mut self) {
        while self.start_cursor < self.processes.len() && self.pending_shutdown.is_none() {
            let index = self.start_cursor;
            if matches!(self.processes[index].phase, Phase::NotStarted) {
                self.spawn(index);
            }
            if !self.processes[index].lets_next_start() {
                break;
            }
            self.start_cursor += 1;
        }
    }

    fn poll(&mut self, index: usize) {
        match self.check(index) {
            Check::Nothing => {}
            Check::Exited => self.on_exit(index, None),
            Check::BecameReady => {
                let p = &mut self.processes[index];
                if let Some(child) = p.phase.take_child() {
                    p.phase = Phase::Running {
                        child,
                        since: SystemTime::now(),
                    };
                }
                p.ever_ready = true;
                self.emit(Some(index), EventKind::Ready);
            }
            Check::ReadinessTimeout => {
                self.emit(Some(index), EventKind::ReadinessTimeout);
                self.on_exit(index, Some(FailureKind::ReadinessTimeout));
            }
            Check::LivenessTimeout => {
                self.emit(Some(index), EventKind::LivenessTimeout);
                self.on_exit(index, Some(FailureKind::LivenessTimeout));
            }
            Check::RestartDue => self.spawn(index),
        }
    }

    fn check(&self, index: usize) -> Check {
        let p = &self.processes[index];
        match &p.phase {
            Phase::Starting { child, deadline } => {
                if has_exited(child) {
                    Check::Exited
                } else if p.ready_file.exists() {
                    Check::BecameReady
                } else if Instant::now() >= *deadline {
                    Check::ReadinessTimeout
                } else {
                    Check::Nothing
                }
            }
            Phase::Running { child, since } => {
                if has_exited(child) {
                    Check::Exited
                } else if p
                    .spec
                    .liveness_timeout
                    .is_some_and(|timeout| heartbeat_age(&p.heartbeat_file, *since) > timeout)
                {
                    Check::LivenessTimeout
                } else {
                    Check::Nothing
                }
            }
            Phase::BackingOff { until } if Instant::now() >= *until => Check::RestartDue,
            _ => Check::Nothing,
        }
    }

    /// Reaps the current instance (SIGKILLing it first when `forced` says why it is being
    /// ended) and applies the restart policy.
    fn on_exit(&mut self, index: usize, forced: Option<FailureKind>) {
        let Some(child) = self.processes[index].phase.take_child() else {
            return;
        };
        if forced.is_some() {
            let _ = signal_group(child.id(), libc::SIGKILL);
        }
        let exit = reap(child);
        let p = &mut self.processes[index];
        p.last_exit = Some(exit);
        if exit.success() && forced.is_none() {
            p.clean_exits += 1;
        }
        self.emit(
            Some(index),
            EventKind::Exited {
                code: exit.code,
                signal: exit.signal,
            },
        );
        self.after_termination(index, forced.or_else(|| exit.failure()));
    }

    fn after_termination(&mut self, index: usize, failure: Option<FailureKind>) {
        let now = Instant::now();
        let p = &mut self.processes[index];
        if failure.is_some() {
            p.last_failure = failure.clone();
        }
        let restart = match p.spec.restart {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => failure.is_some(),
            RestartPolicy::Always => true,
        };
        if !restart {
            if failure.is_some() {
                self.give_up(index);
            } else {
                p.phase = Phase::Exited;
                self.publish(false);
            }
            return;
        }
        let window = p.spec.restart_window;
        while p
            .recent_restarts
            .front()
            .is_some_and(|t| now.duration_since(*t) > window)
        {
            p.recent_restarts.pop_front();
        }
        let recent = u32::try_from(p.recent_restarts.len()).unwrap_or(u32::MAX);
        if recent >= p.spec.max_restarts {
            self.give_up(index);
            return;
        }
        let delay = p.spec.backoff_delay(recent);
        p.recent_restarts.push_back(now);
        p.restarts += 1;
        p.phase = Phase::BackingOff { until: now + delay };
        let attempt = p.restarts;
        self.emit(Some(index), EventKind::Restarting { attempt, delay });
    }

    fn give_up(&mut self, index: usize) {
        let p = &mut self.processes[index];
        p.gave_up = true;
        p.phase = Phase::GaveUp;
        if p.spec.critical {
            self.failed = true;
            self.pending_shutdown = Some(ShutdownReason::CriticalGaveUp(p.spec.name.clone()));
        }
        self.emit(Some(index), EventKind::GaveUp);
    }

    fn spawn(&mut self, index: usize) {
        let parent = std::process::id();
        let p = &mut self.processes[index];
        match spawn_child(p, parent) {
            Ok(child) => {
                p.starts += 1;
                let pid = child.id();
                p.phase = if p.spec.wait_ready {
                    Phase::Starting {
                        child,
                        deadline: Instant::now() + p.spec.readiness_timeout,
                    }
                } else {
                    Phase::Running {
                        child,
                        since: SystemTime::now(),
                    }
                };
                let start = p.starts;
                self.emit(Some(index), EventKind::Started { pid, start });
            }
            Err(error) => {
                let error = format!("{}: {error}", p.program.display());
                p.phase = Phase::Stopped;
                self.emit(
                    Some(index),
                    EventKind::SpawnFailed {
                        error: error.clone(),
                    },
                );
                self.after_termination(index, Some(FailureKind::SpawnFailed(error)));
            }
        }
    }

    fn send_signal(&mut self, name: &str, signal: i32) -> Result<()> {
        let index = self
            .processes
            .iter()
            .position(|p| p.spec.name == name)
            .ok_or_else(|| SupervisorError::UnknownProcess(name.to_string()))?;
        let pid = self.processes[index]
            .phase
            .child()
            .map(Child::id)
            .ok_or_else(|| SupervisorError::NotRunning(name.to_string()))?;
        signal_group(pid, signal).map_err(|source| SupervisorError::Signal {
            name: name.to_string(),
            signal,
            source,
        })?;
        self.emit(Some(index), EventKind::SignalSent { signal });
        Ok(())
    }

    /// Stops the processes in reverse start order: SIGTERM, up to `grace_period` to exit, then
    /// SIGKILL; every child is reaped.
    fn shutdown(&mut self, reason: ShutdownReason) {
        self.shutting_down = true;
        self.emit(None, EventKind::ShutdownStarted { reason });
        for index in (0..self.processes.len()).rev() {
            let p = &mut self.processes[index];
            if matches!(p.phase, Phase::BackingOff { .. }) {
                p.phase = Phase::Stopped;
            }
            if let Some(child) = p.phase.take_child() {
                self.stop_child(index, child);
            }
        }
        self.emit(None, EventKind::ShutdownComplete);
    }

    fn stop_child(&mut self, index: usize, child: Child) {
        if !has_exited(&child) {
            let pid = child.id();
            let _ = signal_group(pid, libc::SIGTERM);
            self.emit(
                Some(index),
                EventKind::SignalSent {
                    signal: libc::SIGTERM,
                },
            );
            let deadline = Instant::now() + self.options.grace_period;
            loop {
                if has_exited(&child) {
                    break;
                }
                let now = Instant::now();
                let hurried =
                    self.options.stop_on_signal && SIGNALS_RECEIVED.load(Ordering::SeqCst) >= 2;
                if now >= deadline || hurried {
                    self.emit(Some(index), EventKind::KillEscalated);
                    let _ = signal_group(pid, libc::SIGKILL);
                    break;
                }
                std::thread::sleep(self.options.poll_interval.min(deadline - now));
            }
        }
        let exit = reap(child);
        let p = &mut self.processes[index];
        p.last_exit = Some(exit);
        p.phase = Phase::Stopped;
        self.emit(
            Some(index),
            EventKind::Exited {
                code: exit.code,
                signal: exit.signal,
            },
        );
    }
}

impl Drop for Supervisor {
    /// Last line of defence if the supervisor thread unwinds: no child outlives it.
    fn drop(&mut self) {
        for p in &mut self.processes {
            if let Some(child) = p.phase.take_child() {
                reap(child);
            }
        }
    }
}

/// Age of the heartbeat, counting from `since` if the file was not touched after it.
fn heartbeat_age(path: &Path, since: SystemTime) -> Duration {
    let touched = fs::metadata(path)
        .and_then(|m| m.modified())
        .map_or(since, |modified| modified.max(since));
    SystemTime::now()
        .duration_since(touched)
        .unwrap_or(Duration::ZERO)
}

fn remove_if_present(path: &Path) -> io::Result<()> {
    match fs::remove_file(path) {
        Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

fn spawn_child(p: &Managed, parent: u32) -> io::Result<Child> {
    // A stale ready or heartbeat file from the previous instance would fake this one's state.
    remove_if_present(&p.ready_file)?;
    remove_if_present(&p.heartbeat_file)?;
    let mut log: File = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&p.log_file)?;
    let scheduling = p.spec.rt_priority.map(|r| format!(" (SCHED_FIFO {r})")).unwrap_or_default();
    writeln!(
        log,
        "==== resmon supervisor: start #{} of `{}`{scheduling}: {} {}",
        p.starts + 1,
        p.spec.name,
        p.program.display(),
        p.spec.args.join(" ")
    )?;
    let mut command = Command::new(&p.program);
    command
        .args(&p.spec.args)
        .envs(&p.spec.env)
        .env(READY_FILE_ENV, &p.ready_file)
        .env(HEARTBEAT_FILE_ENV, &p.heartbeat_file)
        .env(PROCESS_NAME_ENV, &p.spec.name)
        .env(RESTART_COUNT_ENV, p.restarts.to_string())
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .process_group(0);
    if let Some(dir) = &p.spec.cwd {
        command.current_dir(dir);
    }
    let rt_priority = p.spec.rt_priority;
    // SAFETY: the closure runs between fork and exec and only makes async-signal-safe calls
    // (prctl, getppid, sched_setscheduler) and builds an error without allocating.
    #[cfg(target_os = "linux")]
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(io::Error::from_raw_os_error(libc::EINVAL));
            }
            // The parent may have died before prctl took effect.
            if libc::getppid() as u32 != parent {
                return Err(io::Error::from_raw_os_error(libc::ESRCH));
            }
            if let Some(priority) = rt_priority {
                crate::scheduling::set_fifo(priority)?;
            }
            Ok(())
        });
    }
    #[cfg(not(target_os = "linux"))]
    let _ = parent;
    command.spawn()
}

// ---------------------------------------------------------------------------------------------
// The handle

/// Controls a running supervisor; dropping it shuts everything down.
pub struct SupervisorHandle {
    requests: Sender<Request>,
    events: Receiver<SupervisorEvent>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<SupervisorReport>>,
    report: Option<SupervisorReport>,
}

impl SupervisorHandle {
    /// The event stream. Clones share one queue: each event goes to exactly one receiver.
    pub fn events(&self) -> Receiver<SupervisorEvent> {
        self.events.clone()
    }

    pub fn status(&self) -> SupervisorStatus {
        self.shared.lock().clone()
    }

    /// Pid of the current instance of `name`, if one is alive.
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.shared.lock().process(name).and_then(|p| p.pid)
    }

    /// Restarts of `name` so far; `None` for an unknown name.
    pub fn restarts(&self, name: &str) -> Option<u32> {
        self.shared.lock().process(name).map(|p| p.restarts)
    }

    /// Blocks until `done` holds for the status, the supervisor stops, or `timeout` passes
    /// (`None` waits indefinitely). `done` is re-checked at least every 50 ms, so it may also
    /// look at things outside the status.
    pub fn wait_until(
        &self,
        timeout: Option<Duration>,
        mut done: impl FnMut(&SupervisorStatus) -> bool,
    ) -> WaitOutcome {
        const RECHECK: Duration = Duration::from_millis(50);
        let deadline = timeout.map(|t| Instant::now() + t);
        let mut status = self.shared.lock();
        loop {
            if done(&status) {
                return WaitOutcome::Satisfied;
            }
            if status.stopped {
                return WaitOutcome::Stopped;
            }
            let wait = match deadline {
                Some(deadline) => match deadline.checked_duration_since(Instant::now()) {
                    Some(left) if !left.is_zero() => left.min(RECHECK),
                    _ => return WaitOutcome::TimedOut,
                },
                None => RECHECK,
            };
            status = self
                .shared
                .changed
                .wait_timeout(status, wait)
                .unwrap_or_else(|poisoned| poisoned.into_inner())
                .0;
        }
    }

    /// Runs until `name` exits with code 0 (then shuts everything down), or until the
    /// supervisor stops on its own (critical failure, signal). If `name` was given up on, the
    /// report is marked failed.
    pub fn run_until_exit_of(&mut self, name: &str) -> Result<SupervisorReport> {
        if self.shared.lock().process(name).is_none() {
            return Err(SupervisorError::UnknownProcess(name.to_string()));
        }
        self.wait_until(None, |status| {
            status
                .process(name)
                .is_some_and(|p| p.clean_exits > 0 || p.gave_up)
        });
        let mut report = self.shutdown()?;
        if report.process(name).is_some_and(|p| p.gave_up) {
            report.failed = true;
        }
        Ok(report)
    }

    /// Sends `signal` to the current instance of `name` (its whole process group). The exit
    /// that follows is handled like any other, restart policy included.
    pub fn kill(&self, name: &str, signal: i32) -> Result<()> {
        let (reply_tx, reply_rx) = channel::bounded(1);
        self.requests
            .send(Request::Kill {
                name: name.to_string(),
                signal,
                reply: reply_tx,
            })
            .map_err(|_| SupervisorError::Stopped)?;
        reply_rx.recv().map_err(|_| SupervisorError::Stopped)?
    }

    /// Stops every process in reverse start order (SIGTERM, grace period, SIGKILL), reaps them
    /// and returns the report. Later calls return the same report.
    pub fn shutdown(&mut self) -> Result<SupervisorReport> {
        if let Some(report) = &self.report {
            return Ok(report.clone());
        }
        let thread = self.thread.take().ok_or(SupervisorError::ThreadPanicked)?;
        // Fails only if the thread already finished on its own, which is fine.
        let _ = self.requests.send(Request::Shutdown);
        let report = thread.join().map_err(|_| SupervisorError::ThreadPanicked)?;
        self.report = Some(report.clone());
        Ok(report)
    }
}

impl Drop for SupervisorHandle {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.shutdown();
        }
    }
}
