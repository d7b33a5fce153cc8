//! What every resmon process shares around its loop: the common command line, the scenario and
//! its validation context, the iceoryx2 node under the run's prefix, readiness and heartbeat files
//! for the supervisor, waiting on a WaitSet with a deadline, and logging.

use crate::services::{iceoryx2_config, QosProfile, ServiceNames};
use crate::transport::{create_node, IpcError};
use crate::validate::ValidationContext;
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use iceoryx2::port::listener::Listener;
use iceoryx2::waitset::{WaitSetAttachmentId, WaitSetGuard, WaitSetRunResult};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use team_model::Scenario;

/// How the world advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// A tick ends when every live process has answered it (or a deadline passed): reproducible.
    Lockstep,
    /// 1/dt ticks per second of wall time (30 Hz for the paper).
    Realtime,
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        })
    }
}

/// The arguments every resmon process takes.
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// The run's scenario (TOML).
    #[arg(long)]
    pub scenario: PathBuf,
    /// The run directory: records go to RUN_DIR/data/.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// The run's service prefix (isolates runs from each other).
    #[arg(long)]
    pub prefix: String,
    /// The iceoryx2 domain of this process: the prefix of its shared-memory and iceoryx2 files
    /// (default: the run prefix). The processes of one run on different hosts, or on simulated
    /// hosts of one machine, share the run prefix but not the domain; a bridge such as iceoryx2's
    /// zenoh link tunnel connects the domains.
    #[arg(long)]
    pub domain: Option<String>,
    /// How the run's services are sized: `local` (one domain) or `bridged` (domains joined by
    /// the zenoh link tunnel, whose config must hold the same settings: `resmon
    /// iceoryx2-config`). Every process of a run must use the same.
    #[arg(long, value_enum, default_value_t = QosProfile::Local)]
    pub qos: QosProfile,
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
    /// Lockstep: how long to wait for one tick's inputs before going on without them (at most a
    /// day: `Instant + deadline` must not overflow).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..=86_400_000))]
    pub deadline_ms: u64,
    /// How long a wait first polls its inputs (yielding the CPU between looks) before it blocks
    /// on the WaitSet, in µs; 0 blocks at once. An input that arrives meanwhile costs no
    /// wake-up of a sleeping process (tens of µs on a VM whose idle vCPUs halt). A wait that
    /// typically lasts more than [`SPIN_PACE_FACTOR`] times this blocks at once. Default: 50 in
    /// a local run, 0 with `--qos bridged` (the tunnels need the CPU more).
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=MAX_SPIN_US))]
    pub spin_us: Option<u64>,
}

/// The default of `--spin-us` in a local run: longer than waking a halted vCPU on the
/// development VM (~40 µs).
pub const DEFAULT_SPIN_US: u64 = 50;
/// The spin of a process given `--spin-us` (if any) and `--qos`: [`DEFAULT_SPIN_US`] in a
/// local run, none across hosts, where the tunnels share the CPUs and their latency (ms)
/// dwarfs a wake-up's.
pub fn spin_of(spin_us: Option<u64>, qos: QosProfile) -> Duration {
    let default = match qos {
        QosProfile::Local => DEFAULT_SPIN_US,
        QosProfile::Bridged => 0,
    };
    Duration::from_micros(spin_us.unwrap_or(default))
}

/// The largest `--spin-us`.
pub const MAX_SPIN_US: u64 = 10_000;
/// A wait spins only while its typical duration ([`WaitPace`]) is at most this many times the
/// spin: a 33 ms realtime tick wait then blocks at once instead of polling in vain.
pub const SPIN_PACE_FACTOR: u32 = 20;

#[derive(Debug, thiserror::Error)]
pub enum ShellError {
    #[error("{0}")]
    Scenario(#[from] team_model::ScenarioError),
    #[error("invalid --prefix: {0}")]
    Prefix(#[from] crate::services::ConfigError),
    #[error("{0}")]
    Names(#[from] crate::services::PrefixError),
    #[error("scenario does not fit the wire format: {0}")]
    Context(#[from] crate::validate::ContextError),
    #[error("{0}")]
    Ipc(#[from] IpcError),
    #[error("cannot write {path}: {source}")]
    File { path: PathBuf, source: std::io::Error },
    #[error("{0}")]
    Arguments(String),
}

/// A started process: everything its loop needs.
pub struct ProcessShell {
    pub args: CommonArgs,
    pub scenario: Scenario,
    pub names: ServiceNames,
    pub config: Config,
    pub node: Node<ipc::Service>,
    pub ctx: ValidationContext,
    heartbeat_file: Option<PathBuf>,
    last_heartbeat: Option<Instant>,
}

/// The validation context of a scenario: team size, catalogue, state, exact rows per sensor.
pub fn validation_context(s: &Scenario) -> Result<ValidationContext, crate::validate::ContextError> {
    let rows: Vec<u32> = (0..s.team.sensor_count()).map(|k| s.team.sensor_matrix(k).nrows() as u32).collect();
    ValidationContext::new(s.robot_count() as u32, s.team.sensor_count() as u32, s.team.state_dim() as u32, crate::MAX_ROWS_PER_ROBOT as u32)?
        .with_rows_per_sensor(&rows)
}

impl ProcessShell {
    /// Loads the scenario and opens an iceoryx2 node named `node_name` under the run's prefix.
    pub fn start(args: &CommonArgs, node_name: &str) -> Result<Self, ShellError> {
        Self::start_checked(args, node_name, |_| Ok(()))
    }

    /// Like [`Self::start`], but first lets `check` refuse arguments that do not fit the
    /// scenario (e.g. a robot id outside the team), before any IPC resource exists.
    pub fn start_checked(args: &CommonArgs, node_name: &str, check: impl FnOnce(&Scenario) -> Result<(), String>) -> Result<Self, ShellError> {
        let scenario = Scenario::load(&args.scenario)?;
        check(&scenario).map_err(ShellError::Arguments)?;
        let config = iceoryx2_config(args.domain.as_deref().unwrap_or(&args.prefix), scenario.robot_count() as u32)?;
        let names = ServiceNames::new(&args.prefix)?.with_qos(args.qos);
        let ctx = validation_context(&scenario)?;
        let node = create_node(&config, node_name)?;
        Ok(Self {
            args: args.clone(),
            scenario,
            names,
            config,
            node,
            ctx,
            heartbeat_file: std::env::var_os("RESMON_HEARTBEAT_FILE").map(PathBuf::from),
            last_heartbeat: None,
        })
    }

    /// Tells the supervisor the process is ready (creates `$RESMON_READY_FILE`, if set).
    pub fn signal_ready(&mut self) -> Result<(), ShellError> {
        if let Some(path) = std::env::var_os("RESMON_READY_FILE").map(PathBuf::from) {
            touch(&path)?;
        }
        self.heartbeat();
        Ok(())
    }

    /// Touches `$RESMON_HEARTBEAT_FILE` (at most every 200 ms) so the supervisor sees liveness.
    pub fn heartbeat(&mut self) {
        if let Some(path) = &self.heartbeat_file {
            if self.last_heartbeat.is_none_or(|t| t.elapsed() >= Duration::from_millis(200)) {
                let _ = touch(path);
                self.last_heartbeat = Some(Instant::now());
            }
        }
    }

    /// Whether this process's run spans bridged domains (`--qos bridged`).
    pub fn bridged(&self) -> bool {
        self.names.qos_profile() == QosProfile::Bridged
    }

    /// The [`Waiter::rechecking_after`] period of this process: [`BRIDGE_RECHECK`] when its run
    /// spans bridged domains.
    pub fn bridge_recheck(&self) -> Option<Duration> {
        self.bridged().then_some(BRIDGE_RECHECK)
    }

    /// The [`Waiter::spinning_for`] time of this process (`--spin-us`).
    pub fn spin(&self) -> Duration {
        spin_of(self.args.spin_us, self.args.qos)
    }

    /// A [`Waiter`] on `sources` that waits the way this process's run needs: rechecking
    /// across a bridge ([`Self::bridge_recheck`]) and spinning for [`Self::spin`] first.
    pub fn waiter<'a>(&self, waitset: &'a WaitSet<ipc::Service>, sources: &[&'a dyn WakeupSource]) -> Result<Waiter<'a>, IpcError> {
        Ok(Waiter::new(waitset, sources)?.rechecking_after(self.bridge_recheck()).spinning_for(self.spin()))
    }

    /// The lockstep per-tick deadline.
    pub fn deadline(&self) -> Duration {
        Duration::from_millis(self.args.deadline_ms)
    }

    pub fn run_dir(&self) -> &Path {
        &self.args.run_dir
    }
}

fn touch(path: &Path) -> Result<(), ShellError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|source| ShellError::File { path: dir.into(), source })?;
    }
    std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .and_then(|f| f.set_modified(std::time::SystemTime::now()))
        .map_err(|source| ShellError::File { path: path.into(), source })
}

/// Why a wait ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitEnd {
    /// The condition holds.
    Ready,
    /// The deadline passed first.
    Deadline,
    /// SIGTERM or SIGINT: shut down.
    Terminate,
}

/// Longest a wait sleeps before `ready` runs again without an event: a restarted peer's new
/// subscriber only gets a publisher's history once that publisher updates its connections, which
/// `ready` does, so a waiting process must look up now and then even when nothing arrives.
pub const WAIT_SLICE: Duration = Duration::from_millis(25);

/// Something a [`Waiter`] watches: a listener whose wake-ups it consumes when the WaitSet
/// reports them. Implemented by [`crate::Inbox`] and by a bare iceoryx2 `Listener`.
pub trait WakeupSource {
    /// The listener to attach.
    fn listener(&self) -> &Listener<ipc::Service>;
    /// Consumes the listener's pending wake-ups (called only when the WaitSet reported it).
    fn consume_wakeups(&self);
}

impl WakeupSource for Listener<ipc::Service> {
    fn listener(&self) -> &Listener<ipc::Service> {
        self
    }

    fn consume_wakeups(&self) {
        // A failed try_wait leaves the wake-up pending: the WaitSet reports it again.
        let _ = self.try_wait(|_| {});
    }
}

/// A WaitSet with the sources attached to it: waits, and consumes the wake-ups of exactly the
/// sources that fired. (Consuming every source's wake-ups after every wake-up cost two syscalls
/// per source, which made most of an agent's CPU time in a lockstep tick.)
///
/// It also sweeps every source now and then: iceoryx2 0.10's event state machine can lose a
/// wake-up for good. A notifier marks the listener PENDING, sends its datagram and then marks it
/// NOTIFIED; if the listener's `try_wait` reset the state and emptied the socket in between, the
/// state stays NOTIFIED with no datagram, the WaitSet never fires again, and every later notifier
/// sees NOTIFIED and sends nothing, until the listener's next `try_wait`. So a wait that timed
/// out sweeps all sources, with timeouts growing from a first slice to [`WAIT_SLICE`] after
/// activity. The first slice is [`SWEEP_SLICE_MIN`], or, for a wait with a [`WaitPace`], 1.5× the
/// typical duration of that wait: a stuck source then costs half a typical wait, and a process
/// waiting its usual time is not woken early. (With 64 agents on 2 cores a tick takes ~15 ms,
/// and 1 ms first slices woke every agent four or five times a tick for nothing: a third of the
/// loop's rate.)
pub struct Waiter<'a> {
    waitset: &'a WaitSet<ipc::Service>,
    attached: Vec<(WaitSetGuard<'a, 'a, ipc::Service>, &'a dyn WakeupSource)>,
    /// See [`Self::rechecking_after`].
    recheck: Option<Duration>,
    /// See [`Self::spinning_for`].
    spin: Duration,
}

/// How soon a bridged process looks again after a wake-up that found its inputs incomplete:
/// the zenoh link tunnel's propagation period (`--poll 1`).
pub const BRIDGE_RECHECK: Duration = Duration::from_millis(1);

/// How often a process repeats what it announces at start-up (the base station's start-up graph,
/// the recorder's hello) until the first tick: a bridge to another host passes on only what is
/// sent after it connected, and a process that starts later must still get it before tick 0.
pub const STARTUP_REPEAT: Duration = Duration::from_millis(50);

/// The first timeout of a wait (and after each event), after which all sources are swept.
pub const SWEEP_SLICE_MIN: Duration = Duration::from_millis(1);

/// How long one recurring wait of a loop (e.g. an agent waiting for the next tick) usually
/// takes: an exponential moving average (weight 1/8) of its past durations. It sets when a
/// [`Waiter`] first sweeps for stuck listeners (see there).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WaitPace {
    typical: Option<Duration>,
}

impl WaitPace {
    /// The first sweep timeout: 1.5× the typical wait, within [`SWEEP_SLICE_MIN`]..=[`WAIT_SLICE`].
    pub fn first_slice(&self) -> Duration {
        self.typical.map_or(SWEEP_SLICE_MIN, |t| t * 3 / 2).clamp(SWEEP_SLICE_MIN, WAIT_SLICE)
    }

    /// Adds the duration of one completed wait.
    pub fn record(&mut self, waited: Duration) {
        self.typical = Some(match self.typical {
            None => waited,
            Some(t) => (t * 7 + waited) / 8,
        });
    }

    /// The typical wait so far (`None` before the first).
    pub fn typical(&self) -> Option<Duration> {
        self.typical
    }
}

impl<'a> Waiter<'a> {
    /// Attaches every source's listener to `waitset`.
    pub fn new(waitset: &'a WaitSet<ipc::Service>, sources: &[&'a dyn WakeupSource]) -> Result<Self, IpcError> {
        let attached = sources
            .iter()
            .map(|&source| {
                let guard = waitset
                    .attach_notification(source.listener())
                    .map_err(|e| IpcError::Service { service: "waitset".into(), operation: "attach listener", source: Box::new(e) })?;
                Ok((guard, source))
            })
            .collect::<Result<_, IpcError>>()?;
        Ok(Self { waitset, attached, recheck: None, spin: Duration::ZERO })
    }

    /// After a wake-up that left `ready()` false, look again within `recheck` (then at doubling
    /// intervals) instead of waiting for the next wake-up or the paced sweep. Across a bridge a
    /// sample and the notification sent after it travel as two services, and the notification
    /// may arrive first: the sample then comes with no wake-up of its own, and waiting for the
    /// sweep (up to `WAIT_SLICE`) made ticks across hosts 64 ms long. Within one domain the
    /// notification always follows the sample, so local runs leave this off.
    pub fn rechecking_after(mut self, recheck: Option<Duration>) -> Self {
        self.recheck = recheck;
        self
    }

    /// Before blocking, look at the inputs for up to `spin`, yielding the CPU between looks
    /// (only for a wait whose pace is short, see [`SPIN_PACE_FACTOR`]). Where idle CPUs halt, a sleeping
    /// process costs a halted vCPU's wake-up per input; a spinning one keeps its CPU awake
    /// and sees the input at once, while the yields let any runnable process go first. The
    /// wake-ups the inputs sent are consumed by a later wait, which then returns at once.
    pub fn spinning_for(mut self, spin: Duration) -> Self {
        self.spin = spin;
        self
    }

    /// Consumes the wake-ups of every source (see the type's documentation).
    fn sweep(&self) {
        for (_, source) in &self.attached {
            source.consume_wakeups();
        }
    }

    /// Blocks until `ready()` holds, `deadline` passes or a termination signal arrives.
    /// `ready` is called first, after every wake-up and at least every `WAIT_SLICE`; it should
    /// drain the inboxes it looks at.
    pub fn wait_until(&self, deadline: Instant, ready: impl FnMut() -> bool) -> Result<WaitEnd, IpcError> {
        self.wait_until_paced(deadline, &mut WaitPace::default(), ready)
    }

    /// Like [`Self::wait_until`], for a recurring wait of typical duration `pace`, which this
    /// wait updates when `ready()` comes to hold.
    pub fn wait_until_paced(&self, deadline: Instant, pace: &mut WaitPace, mut ready: impl FnMut() -> bool) -> Result<WaitEnd, IpcError> {
        let first_slice = pace.first_slice();
        let mut slice = first_slice;
        let started = Instant::now();
        let mut last_sweep = started;
        let spin_until = spins(self.spin, pace).then(|| started + self.spin);
        loop {
            if ready() {
                pace.record(started.elapsed());
                return Ok(WaitEnd::Ready);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(WaitEnd::Deadline);
            }
            if spin_until.is_some_and(|until| now < until) {
                std::thread::yield_now();
                continue;
            }
            let mut fired = false;
            let on_event = |id: WaitSetAttachmentId<ipc::Service>| {
                if let Some((_, source)) = self.attached.iter().find(|(guard, _)| id.has_event_from(guard)) {
                    source.consume_wakeups();
                    fired = true;
                }
                CallbackProgression::Continue
            };
            let result = self
                .waitset
                .wait_and_process_once_with_timeout(on_event, (deadline - now).min(slice))
                .map_err(|e| IpcError::Service { service: "waitset".into(), operation: "wait", source: Box::new(e) })?;
            // `Interrupt` is an EINTR, which Linux also returns from epoll_wait after a SIGSTOP /
            // SIGCONT pair (signal(7)): a paused process goes on; only SIGTERM/SIGINT end the wait.
            if matches!(result, WaitSetRunResult::TerminationRequest) {
                return Ok(WaitEnd::Terminate);
            }
            // A source that never fires again cannot be starved by busy others: sweep at least
            // every WAIT_SLICE.
            if !fired || last_sweep.elapsed() >= WAIT_SLICE {
                self.sweep();
                last_sweep = Instant::now();
            }
            slice = next_slice(fired, self.recheck, first_slice, slice);
        }
    }
}

/// Whether a wait of this pace spins for `spin` before blocking: only if its typical duration
/// (or, before the first, nothing) says the input may well come within [`SPIN_PACE_FACTOR`]
/// spins.
fn spins(spin: Duration, pace: &WaitPace) -> bool {
    !spin.is_zero() && pace.typical().is_none_or(|typical| typical <= spin * SPIN_PACE_FACTOR)
}

/// The timeout of a wait's next round: after a wake-up the pace's first slice (or the recheck
/// period, if shorter), after a timeout twice the last one, at most `WAIT_SLICE`.
fn next_slice(fired: bool, recheck: Option<Duration>, first_slice: Duration, slice: Duration) -> Duration {
    match (fired, recheck) {
        (true, Some(recheck)) => recheck.min(first_slice),
        (true, None) => first_slice,
        (false, _) => (slice * 2).min(WAIT_SLICE),
    }
}

/// A process's exit code from the result of its run: failures are logged, naming `who`.
pub fn exit_code<E: std::fmt::Display>(who: &str, result: Result<(), E>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{who}: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Logs to stderr (the supervisor files it under RUN_DIR/logs/), level from RUST_LOG (default info).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr())).with_target(false).try_init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn a_bridged_wait_looks_again_soon_after_a_wake_up_that_found_nothing() {
        let ms = Duration::from_millis;
        // Local: after a wake-up the paced slice; timeouts double it up to WAIT_SLICE.
        assert_eq!(next_slice(true, None, ms(20), ms(3)), ms(20));
        assert_eq!(next_slice(false, None, ms(20), ms(20)), WAIT_SLICE);
        // Bridged: the recheck period after a wake-up, then doubling: 1, 2, 4, ... 25 ms.
        let mut slice = next_slice(true, Some(BRIDGE_RECHECK), ms(20), ms(20));
        let mut seen = vec![slice];
        while slice < WAIT_SLICE {
            slice = next_slice(false, Some(BRIDGE_RECHECK), ms(20), slice);
            seen.push(slice);
        }
        assert_eq!(seen, [ms(1), ms(2), ms(4), ms(8), ms(16), ms(25)]);
        // A pace shorter than the recheck period wins.
        assert_eq!(next_slice(true, Some(ms(5)), ms(2), ms(2)), ms(2));
    }

    #[test]
    fn processes_spin_50_us_by_default_on_one_host_and_not_across_hosts() {
        let spin = |argv: &[&str]| {
            let cli = Cli::try_parse_from(["p", "--scenario", "s", "--run-dir", "/tmp", "--prefix", "x"].iter().chain(argv)).expect("valid");
            spin_of(cli.common.spin_us, cli.common.qos)
        };
        assert_eq!(spin(&[]), Duration::from_micros(50));
        assert_eq!(spin(&["--qos", "bridged"]), Duration::ZERO);
        assert_eq!(spin(&["--spin-us", "7", "--qos", "bridged"]), Duration::from_micros(7));
        assert_eq!(spin(&["--spin-us", "0"]), Duration::ZERO);
        let err = Cli::try_parse_from(["p", "--scenario", "s", "--run-dir", "/tmp", "--prefix", "x", "--spin-us", "10001"]).unwrap_err();
        assert!(err.to_string().contains("--spin-us") && err.to_string().contains("10001"), "{err}");
    }

    #[test]
    fn a_wait_spins_only_while_its_pace_is_short() {
        let us = Duration::from_micros;
        let mut pace = WaitPace::default();
        assert!(spins(us(50), &pace), "no pace yet: spin");
        assert!(!spins(Duration::ZERO, &pace), "--spin-us 0 never spins");
        pace.record(us(1000));
        assert!(spins(us(50), &pace), "1 ms is 20 spins of 50 us");
        pace.record(us(33_000));
        assert!(!spins(us(50), &pace), "a realtime tick wait (typical {:?}) blocks at once", pace.typical());
        assert!(spins(us(5000), &pace));
    }

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        common: CommonArgs,
    }

    fn shell_with(extra: &[&str]) -> ProcessShell {
        let prefix = format!("domtest{}", std::process::id());
        let scenario = std::env::temp_dir().join(format!("{prefix}.toml"));
        std::fs::write(&scenario, team_model::embedded::PAPER.toml).expect("write the scenario");
        let scenario = scenario.to_str().expect("a UTF-8 temp dir").to_owned();
        let mut argv = vec!["p", "--scenario", &scenario, "--run-dir", "/tmp", "--prefix", &prefix];
        argv.extend_from_slice(extra);
        let cli = Cli::try_parse_from(argv).expect("valid command line");
        let shell = ProcessShell::start(&cli.common, "domain-test").expect("shell");
        let _ = std::fs::remove_file(&scenario);
        shell
    }

    #[test]
    fn the_domain_sets_the_iceoryx2_file_prefix_and_the_run_prefix_the_service_names() {
        let plain = shell_with(&[]);
        let prefix = plain.args.prefix.clone();
        assert_eq!(plain.config.global.prefix.as_str(), format!("rsm.{prefix}.").as_str());
        drop(plain);
        let domain = format!("hostB{}", std::process::id());
        let hosted = shell_with(&["--domain", &domain]);
        assert_eq!(hosted.config.global.prefix.as_str(), format!("rsm.{domain}.").as_str());
        assert!(hosted.names.publish_subscribe(crate::Channel::WorldTick).as_str().starts_with(&format!("resmon/{prefix}/")));
        drop(hosted);
        // iceoryx2 leaves a small management file per domain.
        for entry in std::fs::read_dir("/dev/shm").into_iter().flatten().flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with(&format!("rsm.{prefix}.")) || name.starts_with(&format!("rsm.{domain}.")) {
                let _ = std::fs::remove_file(entry.path());
            }
        }
        let err = Cli::try_parse_from(["p", "--scenario", "s", "--run-dir", "/tmp", "--prefix", "x", "--domain"]).unwrap_err();
        assert!(err.to_string().contains("--domain"), "{err}");
    }

    #[test]
    fn wait_pace_starts_at_the_minimum_and_follows_the_typical_wait() {
        let mut pace = WaitPace::default();
        assert_eq!(pace.first_slice(), SWEEP_SLICE_MIN);
        pace.record(Duration::from_millis(8));
        assert_eq!(pace.typical(), Some(Duration::from_millis(8)));
        assert_eq!(pace.first_slice(), Duration::from_millis(12));
        // Moving average: (7 · 8 ms + 16 ms) / 8 = 9 ms.
        pace.record(Duration::from_millis(16));
        assert_eq!(pace.typical(), Some(Duration::from_millis(9)));
        // Short waits keep the first sweep at the minimum, long ones at WAIT_SLICE at most.
        let mut short = WaitPace::default();
        short.record(Duration::from_micros(100));
        assert_eq!(short.first_slice(), SWEEP_SLICE_MIN);
        let mut long = WaitPace::default();
        long.record(Duration::from_secs(1));
        assert_eq!(long.first_slice(), WAIT_SLICE);
    }
}
