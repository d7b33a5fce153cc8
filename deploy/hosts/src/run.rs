//! Runs across hosts (see [`crate::layout`]):
//! - `resmon host NAME --layout LAYOUT`: one host's share of the process set and its zenoh link
//!   tunnel, under a supervisor: what each machine of a real deployment runs;
//! - `resmon run --hosts LAYOUT`: every host of the layout on this machine, each in a network
//!   namespace of its own ([`crate::netns`]), one `resmon host` per namespace; then the run's
//!   outputs, as `resmon run` writes them.

use crate::faults::{FaultAction, FaultDriver, FaultEvent, FaultScript, FaultScriptError, FAULT_EVENTS_FILE};
use crate::layout::{find_tunnel, tunnel_process_name, HostLayout, LayoutError};
use crate::netns::NetnsError;
use reports::outputs::write_outputs;
use reports::Summary;
use runner::run::{launch_vars, prepare_run_dir, resolve_bin_dir, robot_ids, run_on_this_host, unique_prefix, write_scenario, Progress};
use runner::{RunArgs, RunError};
use supervisor::supervisor::{install_signal_handlers, signal_received, ProcessState, Supervisor, SupervisorOptions, SupervisorReport};
use planner::Policy;
use runtime::records::{data_path, BaseRecord, JsonlTail};
use runtime::shell::Mode;
use std::collections::BTreeMap;
use std::net::IpAddr;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Why a run across hosts failed.
#[derive(Debug, thiserror::Error)]
pub enum HostsError {
    #[error("{0}")]
    Run(#[from] RunError),
    #[error("{0}")]
    Layout(#[from] LayoutError),
    #[error("{0}")]
    Netns(#[from] NetnsError),
    #[error("{0}")]
    Tunnel(String),
    #[error("{0}")]
    Faults(#[from] FaultScriptError),
    #[error("fault script: cannot {action} on host {host}: {message}")]
    FaultAction { action: &'static str, host: String, message: String },
}

impl From<supervisor::supervisor::SupervisorError> for HostsError {
    fn from(e: supervisor::supervisor::SupervisorError) -> Self {
        RunError::from(e).into()
    }
}

impl From<supervisor::cpu_latency::CpuLatencyError> for HostsError {
    fn from(e: supervisor::cpu_latency::CpuLatencyError) -> Self {
        RunError::from(e).into()
    }
}

impl From<team_model::ScenarioError> for HostsError {
    fn from(e: team_model::ScenarioError) -> Self {
        RunError::from(e).into()
    }
}

impl From<supervisor::launch::LaunchError> for HostsError {
    fn from(e: supervisor::launch::LaunchError) -> Self {
        RunError::from(e).into()
    }
}

impl From<ipc_types::PrefixError> for HostsError {
    fn from(e: ipc_types::PrefixError) -> Self {
        RunError::from(e).into()
    }
}

/// Runs the experiment (`resmon run`): over the simulated hosts of `args.hosts` if given, else on
/// this host.
pub fn run(args: &RunArgs) -> Result<(Summary, PathBuf), HostsError> {
    match &args.hosts {
        Some(layout) => run_simulated(args, layout),
        None => Ok(run_on_this_host(args)?),
    }
}

/// Command line of `resmon host`.
#[derive(Debug, Clone, clap::Args)]
pub struct HostArgs {
    /// The host of the layout to run here.
    pub name: String,
    /// The host layout (the same file on every host).
    #[arg(long)]
    pub layout: PathBuf,
    /// The run's service prefix: the same on every host (the services' names carry it).
    #[arg(long)]
    pub prefix: String,
    /// Scenario file (TOML), the same on every host; the embedded paper scenario when omitted.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// This host's run directory: records, logs and the tunnel's configuration.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = Mode::Lockstep)]
    pub mode: Mode,
    /// The base station's planner (as `resmon run --policy`).
    #[arg(long, default_value_t = Policy::Exact)]
    pub policy: Policy,
    /// Directory of the process binaries (and of the tunnel, before PATH); default: this
    /// executable's.
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// HOST=IP: use IP as HOST's address instead of the layout's (repeatable; `resmon run
    /// --hosts` passes its simulated hosts' addresses this way).
    #[arg(long = "address", value_name = "HOST=IP", value_parser = parse_address)]
    pub addresses: Vec<(String, IpAddr)>,
}

fn parse_address(text: &str) -> Result<(String, IpAddr), String> {
    let (host, ip) = text.split_once('=').ok_or_else(|| format!("`{text}` is not HOST=IP"))?;
    let ip = ip.parse().map_err(|_| format!("`{ip}` (in `{text}`) is not an IP address"))?;
    Ok((host.to_string(), ip))
}

/// Runs one host until its processes have finished (or a signal, or a process the host cannot
/// do without failed); returns the line to print.
pub fn run_host(args: &HostArgs) -> Result<String, HostsError> {
    let layout = HostLayout::load(&args.layout)?;
    layout.host(&args.name)?;
    let overrides: BTreeMap<String, IpAddr> = args.addresses.iter().cloned().collect();
    if let Some(unknown) = overrides.keys().find(|h| layout.host(h).is_err()) {
        return Err(HostsError::Layout(LayoutError::Invalid { field: format!("--address {unknown}=…"), message: format!("no host `{unknown}` in the layout (hosts: {})", layout.host_names().join(", ")) }));
    }
    let addresses = layout.addresses(&overrides)?;
    ipc_types::validate_run_prefix(&args.prefix)?;
    let scenario = team_model::embedded::load_scenario(args.scenario.as_deref())?;
    let run_dir = prepare_run_dir(args.run_dir.as_deref(), false)?;
    let scenario_path = match &args.scenario {
        Some(p) => p.canonicalize().map_err(|source| RunError::Io { what: format!("cannot resolve {}", p.display()), source })?,
        None => write_scenario(&run_dir, &scenario)?,
    };
    let vars = launch_vars(&layout.launch, &scenario_path, &run_dir, &args.prefix, args.mode, &args.policy)?;
    let ids = robot_ids(&scenario);
    let specs = layout.launch.expand(&vars, &ids)?;
    let bin_dir = resolve_bin_dir(args.bin_dir.as_deref());
    let tunnel_program = find_tunnel(&layout.tunnel.command, &bin_dir).map_err(HostsError::Tunnel)?;
    let tunnel_dir = run_dir.join("hosts").join(&args.name);
    let plan = layout.plan(&args.name, &specs, &ids, &args.prefix, &addresses, &tunnel_program, &tunnel_dir)?;
    write_tunnel_files(&tunnel_dir, &plan.zenoh_config, &plan.domain, scenario.robot_count() as u32)?;
    // Stale resources of dead processes of this domain (a reused --prefix after a crash).
    if let Ok(config) = ipc_types::iceoryx2_config(&plan.domain, scenario.robot_count() as u32) {
        let _ = runtime::cleanup_stale_resources(&config);
    }
    let tunnel_name = tunnel_process_name(&args.name);
    let own: Vec<String> = plan.specs.iter().map(|s| s.name.clone()).filter(|n| n != &tunnel_name).collect();
    install_signal_handlers()?;
    let options = SupervisorOptions::from_settings(&layout.launch.supervisor, &run_dir)?.with_bin_dir(bin_dir);
    let mut handle = Supervisor::start(plan.specs, options)?;
    tracing::info!("host {}: {} in domain {}, tunnel in {}", args.name, own.join(", "), plan.domain, tunnel_dir.display());
    let finished = |p: &supervisor::supervisor::ProcessStatus| matches!(p.state, ProcessState::Exited | ProcessState::GaveUp | ProcessState::Stopped);
    handle.wait_until(None, |status| {
        signal_received() || status.failed || status.processes.iter().filter(|p| own.contains(&p.name)).all(finished)
    });
    // The tunnel outlives the host's processes a little: their last samples (the world's final
    // tick) must still reach the other hosts.
    let linger_until = Instant::now() + layout.tunnel.linger();
    while Instant::now() < linger_until && !signal_received() {
        std::thread::sleep(Duration::from_millis(50));
    }
    let report = handle.shutdown()?;
    runner::files::remove_run_files(&plan.domain);
    if signal_received() {
        return Err(RunError::Interrupted.into());
    }
    check_host_report(&report, &tunnel_name)?;
    Ok(format!("resmon host {}: {} finished; logs in {}", args.name, own.join(", "), run_dir.join(supervisor::supervisor::LOG_DIR).display()))
}

/// The tunnel's working directory: its zenoh and iceoryx2 configurations.
fn write_tunnel_files(dir: &Path, zenoh_config: &str, domain: &str, robots: u32) -> Result<(), HostsError> {
    let io = |what: String| move |source| RunError::Io { what, source };
    let iceoryx2_file = dir.join(crate::layout::ICEORYX2_FILE);
    if let Some(parent) = iceoryx2_file.parent() {
        std::fs::create_dir_all(parent).map_err(io(format!("cannot create {}", parent.display())))?;
    }
    std::fs::write(dir.join(crate::layout::ZENOH_FILE), zenoh_config).map_err(io(format!("cannot write {}", crate::layout::ZENOH_FILE)))?;
    let config = crate::bridge_config::bridge_config_toml(domain, robots).map_err(|e| HostsError::Tunnel(format!("the tunnel's iceoryx2 config: {e}")))?;
    std::fs::write(&iceoryx2_file, config).map_err(io(format!("cannot write {}", iceoryx2_file.display())))?;
    Ok(())
}

/// A host failed as a single-host run does ([`runner::run::check_report`], less the world,
/// which may be elsewhere): its supervisor gave up, or a process gave up or, critical, failed.
/// Its tunnel counts only if it gave up: the host stops it itself.
fn check_host_report(report: &SupervisorReport, tunnel: &str) -> Result<(), HostsError> {
    let failed: Vec<String> = report
        .processes
        .iter()
        .filter(|p| p.gave_up || (p.name != tunnel && p.critical && p.last_failure.is_some()))
        .map(|p| format!("{} ({})", p.name, p.last_failure.as_ref().map(|f| format!("{f:?}")).unwrap_or_else(|| "gave up".into())))
        .collect();
    if report.failed || !failed.is_empty() {
        return Err(RunError::Failed(if failed.is_empty() { "the supervisor gave up".into() } else { failed.join(", ") }).into());
    }
    Ok(())
}

/// One simulated host: its `resmon host` process.
struct HostProcess {
    name: String,
    child: Child,
    exit: Option<std::process::ExitStatus>,
}

/// `resmon run --hosts LAYOUT`.
pub fn run_simulated(args: &RunArgs, layout_path: &Path) -> Result<(Summary, PathBuf), HostsError> {
    let layout = HostLayout::load(layout_path)?;
    let layout_path = layout_path.canonicalize().map_err(|source| RunError::Io { what: format!("cannot resolve {}", layout_path.display()), source })?;
    let scenario = team_model::embedded::load_scenario(args.scenario.as_deref())?;
    let prefix = args.prefix.clone().unwrap_or_else(unique_prefix);
    ipc_types::validate_run_prefix(&prefix)?;
    // Everything that can be checked before a namespace exists.
    let ids = robot_ids(&scenario);
    let specs = layout.launch.expand(&launch_vars(&layout.launch, Path::new("scenario.toml"), Path::new("."), &prefix, args.mode, &args.policy)?, &ids)?;
    layout.assign(&specs, &ids)?;
    let world_host = layout.hosts.iter().find(|h| h.processes.iter().any(|p| p == "world")).map(|h| h.name.clone());
    let script = match &args.faults {
        Some(path) => Some(FaultScript::load(path, &layout.host_names(), world_host.as_deref())?),
        None => None,
    };
    let bin_dir = resolve_bin_dir(args.bin_dir.as_deref());
    find_tunnel(&layout.tunnel.command, &bin_dir).map_err(HostsError::Tunnel)?;
    // Each host runs `resmon host` from the binary directory (not this executable, which may be
    // a program embedding `resmon run`, such as a benchmark).
    let resmon = bin_dir.join("resmon");
    if !resmon.is_file() {
        return Err(RunError::Failed(format!("{} is missing: every simulated host runs `resmon host` from the binary directory", resmon.display())).into());
    }
    crate::netns::check_supported()?;
    let swept = crate::netns::sweep_stale()?;
    if swept > 0 {
        tracing::info!("removed {swept} namespaces of earlier runs that died");
    }

    let run_dir = prepare_run_dir(args.out.as_deref(), true)?;
    let scenario_path = write_scenario(&run_dir, &scenario)?;
    let logs = run_dir.join(supervisor::supervisor::LOG_DIR);
    std::fs::create_dir_all(&logs).map_err(|source| RunError::Io { what: format!("cannot create {}", logs.display()), source })?;
    install_signal_handlers()?;
    let latency = args.cpu_latency.hold()?;
    if let Some(held) = &latency {
        tracing::info!("{}", supervisor::cpu_latency::describe(Some(held)));
    }
    let simulated = crate::netns::SimulatedHosts::create(&prefix, &layout.host_names())?;
    let address_args: Vec<String> = layout.host_names().iter().filter_map(|h| simulated.address(h).map(|a| format!("{h}={a}"))).collect();
    if !args.quiet {
        println!("resmon run: {} robots, {} ticks, {} mode, {} simulated hosts ({}), outputs in {}", scenario.robot_count(), scenario.file.team.ticks, args.mode, layout.hosts.len(), address_args.join(", "), run_dir.display());
    }
    let mut faults = match script {
        Some(script) => Some(FaultPlay::new(script, &run_dir)?),
        None => None,
    };
    let launcher = HostLauncher { resmon: &resmon, layout: &layout_path, prefix: &prefix, scenario: &scenario_path, run_dir: &run_dir, args, bin_dir: &bin_dir, addresses: &address_args, logs: &logs };
    let mut hosts = Vec::new();
    for name in layout.host_names() {
        match launcher.start(&simulated, &name) {
            Ok(h) => hosts.push(h),
            Err(e) => {
                stop_hosts(&mut hosts, Duration::from_secs(5));
                return Err(e);
            }
        }
    }

    let mut progress = Progress::new(&run_dir, scenario.file.team.ticks, !args.quiet);
    // After the world's host is done, the others get this long to finish their share.
    let grace = layout.tunnel.linger() + Duration::from_secs(15);
    let mut others_deadline: Option<Instant> = None;
    let mut fault_error = None;
    loop {
        progress.update();
        reap_exited(&mut hosts);
        if let Some(play) = faults.as_mut() {
            if let Err(e) = play.step(&simulated, &launcher, &mut hosts) {
                fault_error = Some(e);
            }
        }
        if hosts.iter().all(|h| h.exit.is_some()) {
            break;
        }
        // A host killed by the fault script is down, not failed, until it is started again.
        let down = faults.as_ref().filter(|f| f.driver.host_down()).map(|f| f.driver.host().to_string());
        let failed = fault_error.is_some() || hosts.iter().any(|h| Some(&h.name) != down.as_ref() && h.exit.is_some_and(|e| !e.success()));
        let world_done = hosts.iter().any(|h| Some(&h.name) == world_host.as_ref() && h.exit.is_some());
        if world_done && others_deadline.is_none() {
            others_deadline = Some(Instant::now() + grace);
        }
        if signal_received() || failed || others_deadline.is_some_and(|d| Instant::now() >= d) {
            stop_hosts(&mut hosts, grace);
            break;
        }
        std::thread::sleep(if faults.is_some() { FAULT_POLL } else { Duration::from_millis(50) });
    }
    progress.update();
    progress.finish();
    simulated.remove()?;
    if signal_received() {
        return Err(RunError::Interrupted.into());
    }
    if let Some(e) = fault_error {
        return Err(e);
    }
    if let Some(play) = faults.filter(|f| !f.driver.finished()) {
        return Err(RunError::Failed(format!("the fault script on host {} did not run to its end (the run ended first)", play.driver.host())).into());
    }
    let failed: Vec<String> = hosts
        .iter()
        .filter(|h| !h.exit.is_some_and(|e| e.success()))
        .map(|h| format!("host {} ({}; see {})", h.name, h.exit.map(|e| e.to_string()).unwrap_or_else(|| "stopped".into()), logs.join(format!("host-{}.log", h.name)).display()))
        .collect();
    if !failed.is_empty() {
        return Err(RunError::Failed(failed.join(", ")).into());
    }
    let summary = write_outputs(&run_dir, &scenario).map_err(RunError::Outputs)?;
    Ok((summary, run_dir))
}

/// How often a run with a fault script looks at its records and acts: the figures of
/// `resmon chaos --hosts` are this coarse.
const FAULT_POLL: Duration = Duration::from_millis(10);

/// What starts one simulated host's `resmon host`.
struct HostLauncher<'a> {
    resmon: &'a Path,
    layout: &'a Path,
    prefix: &'a str,
    scenario: &'a Path,
    run_dir: &'a Path,
    args: &'a RunArgs,
    bin_dir: &'a Path,
    addresses: &'a [String],
    logs: &'a Path,
}

impl HostLauncher<'_> {
    /// Starts `resmon host NAME` inside the host's namespace, its output appended to
    /// `logs/host-NAME.log`; it dies with this process.
    fn start(&self, simulated: &crate::netns::SimulatedHosts, name: &str) -> Result<HostProcess, HostsError> {
        let entry = simulated.entry(name)?;
        let log_path = self.logs.join(format!("host-{name}.log"));
        let log = std::fs::OpenOptions::new().create(true).append(true).open(&log_path).map_err(|source| RunError::Io { what: format!("cannot open the log of host {name}"), source })?;
        let mut command = Command::new(self.resmon);
        command
            .arg("host")
            .arg(name)
            .arg("--layout")
            .arg(self.layout)
            .arg("--prefix")
            .arg(self.prefix)
            .arg("--scenario")
            .arg(self.scenario)
            .arg("--run-dir")
            .arg(self.run_dir)
            .arg("--mode")
            .arg(self.args.mode.to_string())
            .arg("--policy")
            .arg(self.args.policy.to_string())
            .arg("--bin-dir")
            .arg(self.bin_dir)
            .stdin(Stdio::null())
            .stdout(log.try_clone().map_err(|source| RunError::Io { what: "cannot share a log file".into(), source })?)
            .stderr(log);
        for a in self.addresses {
            command.arg("--address").arg(a);
        }
        let parent = std::process::id();
        // SAFETY: between fork and exec only raw syscalls: HostEntry::enter is prepared for
        // this, and prctl/getppid are async-signal-safe.
        unsafe {
            command.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 || libc::getppid() as u32 != parent {
                    return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
                }
                entry.enter()
            });
        }
        let child = command.spawn().map_err(|source| RunError::Io { what: format!("cannot start host {name} in its namespace"), source })?;
        Ok(HostProcess { name: name.to_string(), child, exit: None })
    }
}

/// The tick of a world record, all the fault script needs of it (the rest is not parsed).
#[derive(serde::Deserialize)]
struct TickOf {
    tick: u64,
}

/// A fault script being played: the driver, the records it follows, and the events file.
struct FaultPlay {
    driver: FaultDriver,
    started: Instant,
    world: JsonlTail,
    base: JsonlTail,
    events: std::fs::File,
}

impl FaultPlay {
    fn new(script: FaultScript, run_dir: &Path) -> Result<Self, HostsError> {
        let path = data_path(run_dir, FAULT_EVENTS_FILE);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| RunError::Io { what: format!("cannot create {}", dir.display()), source })?;
        }
        let events = std::fs::OpenOptions::new().create(true).append(true).open(&path).map_err(|source| RunError::Io { what: format!("cannot open {}", path.display()), source })?;
        Ok(Self { driver: FaultDriver::new(script), started: Instant::now(), world: JsonlTail::new(data_path(run_dir, "world.jsonl")), base: JsonlTail::new(data_path(run_dir, "base.jsonl")), events })
    }

    fn note(&mut self, event: FaultEvent) {
        use std::io::Write;
        // The events are the run's figures, not its outcome: a failed write is logged only.
        if let Err(e) = serde_json::to_string(&event).map_err(std::io::Error::other).and_then(|line| writeln!(self.events, "{line}")) {
            tracing::warn!("cannot write {FAULT_EVENTS_FILE}: {e}");
        }
    }

    fn ms(&self, at: Instant) -> f64 {
        at.duration_since(self.started).as_secs_f64() * 1e3
    }

    /// Notes the new world ticks and team changes, then carries out the actions due.
    fn step(&mut self, simulated: &crate::netns::SimulatedHosts, launcher: &HostLauncher, hosts: &mut [HostProcess]) -> Result<(), HostsError> {
        let now = Instant::now();
        for w in self.world.read_new::<TickOf>() {
            self.driver.see_tick(w.tick, now);
            self.note(FaultEvent::Tick { ms: self.ms(now), tick: w.tick });
        }
        for r in self.base.read_new::<BaseRecord>() {
            if let BaseRecord::TeamChanged { tick, lost, rejoined, .. } = r {
                self.note(FaultEvent::TeamChanged { ms: self.ms(now), tick, lost, rejoined });
            }
        }
        while let Some(action) = self.driver.poll(Instant::now()) {
            let host = self.driver.host().to_string();
            let failed = |message: String| HostsError::FaultAction { action: action.name(), host: host.clone(), message };
            match action {
                FaultAction::LinkDown | FaultAction::LinkUp => simulated.set_link(&host, action == FaultAction::LinkUp).map_err(|e| failed(e.to_string()))?,
                FaultAction::KillTunnel => {
                    let tunnels: Vec<i32> = simulated.pids(&host)?.into_iter().filter(|&pid| supervisor::procs::process_name(pid).as_deref() == Some(crate::layout::TUNNEL_BINARY)).collect();
                    if tunnels.is_empty() {
                        return Err(failed("no tunnel runs there".into()));
                    }
                    for pid in tunnels {
                        supervisor::procs::send_signal(pid, libc::SIGKILL);
                    }
                }
                FaultAction::KillHost => {
                    // Everything at once, as when the machine loses power.
                    for pid in simulated.pids(&host)? {
                        supervisor::procs::send_signal(pid, libc::SIGKILL);
                    }
                }
                FaultAction::StartHost => {
                    let slot = hosts.iter_mut().find(|h| h.name == host).ok_or_else(|| failed("not one of the run's hosts".into()))?;
                    // The killed `resmon host` is reaped before its successor starts.
                    slot.exit = slot.exit.or_else(|| slot.child.wait().ok());
                    *slot = launcher.start(simulated, &host)?;
                }
            }
            self.note(FaultEvent::Injected { ms: self.ms(Instant::now()), action, host });
        }
        Ok(())
    }
}

/// Notes the exit of every host that has ended.
fn reap_exited(hosts: &mut [HostProcess]) {
    for h in hosts.iter_mut().filter(|h| h.exit.is_none()) {
        if let Ok(Some(status)) = h.child.try_wait() {
            h.exit = Some(status);
        }
    }
}

/// SIGTERM to every host still running (each stops its processes and tunnel), SIGKILL after
/// `grace`.
fn stop_hosts(hosts: &mut [HostProcess], grace: Duration) {
    for h in hosts.iter().filter(|h| h.exit.is_none()) {
        supervisor::procs::send_signal(h.child.id() as i32, libc::SIGTERM);
    }
    let until = Instant::now() + grace;
    while Instant::now() < until && hosts.iter().any(|h| h.exit.is_none()) {
        reap_exited(hosts);
        std::thread::sleep(Duration::from_millis(50));
    }
    for h in hosts.iter_mut().filter(|h| h.exit.is_none()) {
        let _ = h.child.kill();
        h.exit = h.child.wait().ok();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_host_not_in_the_layout_or_an_address_for_one_is_refused_before_anything_starts() {
        let layout = Path::new(env!("CARGO_MANIFEST_DIR")).join("../runner/launch/hosts-paper.toml");
        let args = |name: &str, addresses: Vec<(String, IpAddr)>| HostArgs { name: name.into(), layout: layout.clone(), prefix: "p1".into(), scenario: None, run_dir: None, mode: Mode::Lockstep, policy: Policy::Exact, bin_dir: None, addresses };
        let err = run_host(&args("nosuch", vec![])).expect_err("unknown host").to_string();
        assert!(err.contains("no host `nosuch` in the layout (hosts: base, team-a, team-b)"), "{err}");
        let err = run_host(&args("base", vec![("team-z".into(), "10.0.0.9".parse().expect("ip"))])).expect_err("unknown address host").to_string();
        assert!(err.contains("--address team-z") && err.contains("no host `team-z`"), "{err}");
        let err = run_host(&HostArgs { prefix: "bad prefix".into(), ..args("base", vec![]) }).expect_err("bad prefix").to_string();
        assert!(err.contains("bad prefix"), "{err}");
    }

    #[test]
    fn addresses_parse_as_host_equals_ip() {
        assert_eq!(parse_address("team-a=169.254.1.2"), Ok(("team-a".into(), "169.254.1.2".parse().expect("ip"))));
        assert_eq!(parse_address("b=fe80::1").map(|(_, a)| a.is_ipv6()), Ok(true));
        assert!(parse_address("team-a").expect_err("no =").contains("not HOST=IP"));
        assert!(parse_address("team-a=robot.local").expect_err("no ip").contains("`robot.local` (in `team-a=robot.local`) is not an IP address"));
    }
}
