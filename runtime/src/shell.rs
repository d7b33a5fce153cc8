//! What every resmon process shares around its loop: the common command line, the scenario and
//! its validation context, the iceoryx2 node under the run's prefix, readiness and heartbeat files
//! for the supervisor, and logging.

use crate::transport::{create_node, IpcError, WakeupSource};
use crate::wait::{Waiter, BRIDGE_RECHECK};
use ipc_types::services::{iceoryx2_config, QosProfile, ServiceNames};
use ipc_types::validate::ValidationContext;
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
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
    #[arg(long, default_value_t = QosProfile::Local, value_parser = qos_profile_parser())]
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

/// `--qos`: one of the profiles' names, listed in `--help`.
fn qos_profile_parser() -> impl clap::builder::TypedValueParser<Value = QosProfile> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(QosProfile::ALL.map(QosProfile::name)).try_map(|name| name.parse::<QosProfile>())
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
#[derive(Debug, thiserror::Error)]
pub enum ShellError {
    #[error("{0}")]
    Scenario(#[from] team_model::ScenarioError),
    #[error("invalid --prefix: {0}")]
    Prefix(#[from] ipc_types::services::ConfigError),
    #[error("{0}")]
    Names(#[from] ipc_types::services::PrefixError),
    #[error("scenario does not fit the wire format: {0}")]
    Context(#[from] ipc_types::validate::ContextError),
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
pub fn validation_context(s: &Scenario) -> Result<ValidationContext, ipc_types::validate::ContextError> {
    let rows: Vec<u32> = (0..s.team.sensor_count()).map(|k| s.team.sensor_matrix(k).nrows() as u32).collect();
    ValidationContext::new(s.robot_count() as u32, s.team.sensor_count() as u32, s.team.state_dim() as u32, ipc_types::MAX_ROWS_PER_ROBOT as u32)?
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

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        common: CommonArgs,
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
        assert!(hosted.names.publish_subscribe(ipc_types::Channel::WorldTick).as_str().starts_with(&format!("resmon/{prefix}/")));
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
}
