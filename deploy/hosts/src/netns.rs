//! Simulated hosts for `resmon run --hosts`: several machines on one Linux host, each a network
//! namespace the run creates itself, wired to the others over veth pairs and a bridge, with its
//! own shared-memory and iceoryx2 directories. Everything is removed at the end, also on failure.
//!
//! One run, with the prefix `rsm<pid>-<seq>-<tag>` (`seq` counts this process's runs, so two runs
//! with the same tag, or tags that only differ in where a `-` falls, never collide):
//! - the network namespaces `/run/netns/<prefix>-<host>`, one per host, and
//!   `<prefix>.switch` (host names cannot contain `.`) holding the Linux bridge `br0`;
//! - per host a veth pair: `eth0` in the host's namespace, `h<k>` in the switch namespace attached
//!   to `br0`; host k (0-based, in the given order) has 169.254.1.(k+1)/24 on `eth0`; loopback is
//!   up in every namespace;
//! - per host the directories `/dev/shm/<prefix>/<host>/shm` and `/dev/shm/<prefix>/<host>/iceoryx2`.
//!
//! Why those directories: a network namespace does not isolate files, and iceoryx2 keeps its
//! state in /dev/shm and /tmp/iceoryx2. Every process entering a host gets its own mount namespace
//! ([`HostEntry::enter`] unshares one in the forked child), so a tmpfs mounted there would be
//! private to that one process and the processes of one host could not share memory. Instead the
//! host's directories live on the root namespace's /dev/shm, which is tmpfs already (the memory
//! stays in RAM), and each entering process bind-mounts them onto its /dev/shm and /tmp/iceoryx2:
//! the processes of one host see the same files, other hosts and the root namespace do not see
//! them at those paths. (`procs::run_files` scans /dev/shm recursively, so it still finds a run's
//! files there.)
//!
//! Namespaces and links are made with iproute2's `ip` (batched: `ip -batch -`, one process for
//! many commands), entering a host with raw `setns`/`unshare`/`mount`. [`SimulatedHosts`] deletes
//! its namespaces (which destroys their veth pairs and the bridge) and the run directory when
//! dropped. A run killed by SIGKILL skips that; [`sweep_stale`] removes what runs of dead pids left.
//! Needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN); [`check_supported`] says what is missing.

use std::collections::HashSet;
use std::ffi::{CStr, CString};
use std::io::{self, Write};
use std::net::Ipv4Addr;
use std::os::fd::{AsRawFd, OwnedFd};
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::{DirBuilderExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Where iproute2 keeps named network namespaces.
pub const NETNS_DIR: &str = "/run/netns";
/// The tmpfs holding the hosts' shared-memory and iceoryx2 directories.
pub const HOST_DIRS_ROOT: &str = "/dev/shm";
/// iceoryx2's root directory (its default `global.root-path`).
pub const ICEORYX2_DIR: &str = "/tmp/iceoryx2";
/// The mount targets of [`HostEntry::enter`], as C strings.
const ICEORYX2_DIR_C: &CStr = c"/tmp/iceoryx2";
const SHM_DIR_C: &CStr = c"/dev/shm";
/// Most hosts one run can have: host k gets 169.254.1.(k+1), and .255 is the broadcast address.
pub const MAX_HOSTS: usize = 200;
/// Longest host name (namespace and directory names must stay well below the 255-byte limit).
pub const MAX_HOST_NAME_LEN: usize = 64;
/// Longest run tag.
pub const MAX_TAG_LEN: usize = 32;
/// Name of the veth end inside each host's namespace.
pub const HOST_INTERFACE: &str = "eth0";
/// Name of the bridge in the switch namespace.
const BRIDGE: &str = "br0";
/// Prefix of every namespace and directory name this module makes (followed by the pid and `-`).
const NAME_PREFIX: &str = "rsm";

/// How long [`SimulatedHosts::create`] and [`SimulatedHosts::set_link`] wait for a link they
/// brought up to carry traffic (the kernel does that asynchronously, later when its network
/// lock is busy, e.g. while another run creates its hosts).
pub const LINK_READY_TIMEOUT: Duration = Duration::from_secs(10);
/// Pause between two looks at a link that is not ready yet.
const LINK_READY_POLL: Duration = Duration::from_millis(5);

const CAP_NET_ADMIN: u32 = 12;
const CAP_SYS_ADMIN: u32 = 21;

/// Why simulated hosts could not be set up or removed.
#[derive(Debug, thiserror::Error)]
pub enum NetnsError {
    /// This process cannot create network namespaces.
    #[error("`resmon run --hosts` simulates each host as a Linux network namespace, which cannot be set up here: {missing}")]
    Unsupported { missing: String },
    /// The run tag is unusable in namespace names.
    #[error("invalid run tag {tag:?} for simulated hosts: {reason}")]
    InvalidTag { tag: String, reason: String },
    /// The host list is unusable.
    #[error("invalid host list for simulated hosts: {reason}")]
    InvalidHosts { reason: String },
    /// A name this run needs is taken already.
    #[error("network namespace {namespace} already exists in {NETNS_DIR} (left by an earlier process with pid {pid}?); not touching it")]
    NamespaceExists { namespace: String, pid: u32 },
    /// The host is not one of the run's.
    #[error("{host:?} is not one of the simulated hosts ({known})")]
    UnknownHost { host: String, known: String },
    /// An `ip` command could not be started.
    #[error("cannot run `{command}`: {source}")]
    Spawn { command: String, source: io::Error },
    /// An `ip` command failed; `failed_lines` names the failing lines of its batch input.
    #[error("`{command}`{failed_lines} failed ({status}): {stderr}")]
    Command { command: String, failed_lines: String, status: String, stderr: String },
    /// A link brought up did not become able to carry traffic in time.
    #[error("{interface} in network namespace {namespace} still cannot carry traffic after {waited:?}: {state}")]
    LinkNotReady { namespace: String, interface: String, state: String, waited: Duration },
    /// `ip` printed link state that is not what iproute2 prints.
    #[error("cannot read `{command}`'s output: {reason}")]
    UnreadableLinkState { command: String, reason: String },
    /// A file or directory operation failed.
    #[error("cannot {action} {}: {source}", path.display())]
    Io { action: &'static str, path: PathBuf, source: io::Error },
}

fn io_error(action: &'static str, path: &Path) -> impl FnOnce(io::Error) -> NetnsError + use<> {
    let path = path.to_path_buf();
    move |source| NetnsError::Io { action, path, source }
}

/// One simulated host.
#[derive(Debug)]
struct Host {
    name: String,
    namespace: String,
    address: Ipv4Addr,
    /// `/dev/shm/<prefix>/<host>`, holding `shm` and `iceoryx2`.
    directory: PathBuf,
}

impl Host {
    fn shm_dir(&self) -> PathBuf {
        self.directory.join("shm")
    }
    fn iceoryx2_dir(&self) -> PathBuf {
        self.directory.join("iceoryx2")
    }
}

/// The simulated hosts of one run; Drop removes every namespace and link it created (best
/// effort, logging failures with `tracing::warn`).
#[derive(Debug)]
pub struct SimulatedHosts {
    hosts: Vec<Host>,
    switch_namespace: String,
    /// `/dev/shm/<prefix>`.
    run_directory: PathBuf,
    /// Whether this run made `run_directory` (only then is it removed).
    made_run_directory: bool,
    removed: bool,
}

impl SimulatedHosts {
    /// Checks support first ([`check_supported`]), then creates one network namespace per host,
    /// a switch namespace with a bridge, a veth pair per host (`eth0` in the host, its peer on the
    /// bridge), loopback up everywhere, host k at 169.254.1.(k+1)/24, and the hosts' shm and
    /// iceoryx2 directories. `run_tag`: 1..=32 characters of `[A-Za-z0-9_-]`; `hosts`: 1..=200
    /// unique names of 1..=64 characters of `[A-Za-z0-9_-]`. Returns once every link carries
    /// traffic. On failure everything made so far is removed again.
    pub fn create(run_tag: &str, hosts: &[String]) -> Result<SimulatedHosts, NetnsError> {
        validate_tag(run_tag)?;
        validate_hosts(hosts)?;
        check_supported()?;
        static RUNS: AtomicU64 = AtomicU64::new(0);
        let prefix = format!("{NAME_PREFIX}{}-{}-{run_tag}", std::process::id(), RUNS.fetch_add(1, Ordering::Relaxed));
        Self::create_under(&prefix, hosts)
    }

    /// [`Self::create`] with validated input, under the name prefix `prefix` (`rsm<pid>-…`).
    fn create_under(prefix: &str, hosts: &[String]) -> Result<SimulatedHosts, NetnsError> {
        let run_directory = Path::new(HOST_DIRS_ROOT).join(prefix);
        let mut run = SimulatedHosts {
            hosts: hosts
                .iter()
                .enumerate()
                .map(|(k, name)| Host {
                    name: name.clone(),
                    namespace: format!("{prefix}-{name}"),
                    address: host_address(k),
                    directory: run_directory.join(name),
                })
                .collect(),
            switch_namespace: format!("{prefix}.switch"),
            run_directory,
            made_run_directory: false,
            // Nothing to remove until the names are known to be ours (checked next).
            removed: true,
        };
        for namespace in run.namespaces() {
            if netns_path(namespace).exists() {
                return Err(NetnsError::NamespaceExists { namespace: namespace.to_string(), pid: std::process::id() });
            }
        }
        // From here on every one of the run's names that exists is this run's: the pid in the
        // prefix is ours, and `seq` is unique within the process.
        run.removed = false;
        // On any error below `run` is dropped, which removes what was made.
        run.build()?;
        Ok(run)
    }

    fn build(&mut self) -> Result<(), NetnsError> {
        let adds: Vec<String> = self.namespaces().map(|ns| format!("netns add {ns}")).collect();
        ip(&[], &adds)?;
        let veths: Vec<String> = self
            .hosts
            .iter()
            .enumerate()
            .map(|(k, host)| {
                format!("link add {HOST_INTERFACE} netns {} type veth peer name {} netns {}", host.namespace, switch_port(k), self.switch_namespace)
            })
            .collect();
        ip(&[], &veths)?;
        let mut switch = vec![format!("link add {BRIDGE} type bridge"), format!("link set {BRIDGE} up"), "link set lo up".to_string()];
        for k in 0..self.hosts.len() {
            switch.push(format!("link set {} master {BRIDGE}", switch_port(k)));
            switch.push(format!("link set {} up", switch_port(k)));
        }
        ip(&["-n", &self.switch_namespace], &switch)?;
        for host in &self.hosts {
            let setup = ["link set lo up".to_string(), format!("addr add {}/24 dev {HOST_INTERFACE}", host.address), format!("link set {HOST_INTERFACE} up")];
            ip(&["-n", &host.namespace], &setup)?;
        }
        self.wait_until_links_carry(0..self.hosts.len())?;
        // The directories last: a run directory that exists already fails here, after the
        // namespaces, and is not removed (it is not ours).
        std::fs::DirBuilder::new().mode(0o700).create(&self.run_directory).map_err(io_error("create", &self.run_directory))?;
        self.made_run_directory = true;
        for host in &self.hosts {
            make_dir(&host.directory, 0o700)?;
            // Like the root namespace's /dev/shm, writable by everyone, sticky.
            make_dir(&host.shm_dir(), 0o1777)?;
            // The mode iceoryx2 gives its root directory.
            make_dir(&host.iceoryx2_dir(), 0o750)?;
        }
        Ok(())
    }

    /// Host names, in the given order.
    pub fn hosts(&self) -> impl Iterator<Item = &str> {
        self.hosts.iter().map(|h| h.name.as_str())
    }

    fn host(&self, host: &str) -> Option<&Host> {
        self.hosts.iter().find(|h| h.name == host)
    }

    /// The host's IPv4 address on its `eth0`.
    pub fn address(&self, host: &str) -> Option<Ipv4Addr> {
        self.host(host).map(|h| h.address)
    }

    /// The namespace's name under /run/netns.
    pub fn namespace(&self, host: &str) -> Option<&str> {
        self.host(host).map(|h| h.namespace.as_str())
    }

    /// The name of the namespace holding the bridge.
    pub fn switch_namespace(&self) -> &str {
        &self.switch_namespace
    }

    /// `/dev/shm/<prefix>`, holding each host's `shm` and `iceoryx2` directories.
    pub fn run_directory(&self) -> &Path {
        &self.run_directory
    }

    /// Every namespace of the run: the hosts', then the switch's.
    fn namespaces(&self) -> impl Iterator<Item = &str> {
        self.hosts.iter().map(|h| h.namespace.as_str()).chain(std::iter::once(self.switch_namespace.as_str()))
    }

    /// A prepared way to put a new process into `host`: see [`HostEntry`]. Creates
    /// /tmp/iceoryx2 (the mount point) if absent.
    pub fn entry(&self, host: &str) -> Result<HostEntry, NetnsError> {
        HostEntry::prepare(self.find(host)?.1)
    }

    fn find(&self, host: &str) -> Result<(usize, &Host), NetnsError> {
        self.hosts.iter().enumerate().find(|(_, h)| h.name == host).ok_or_else(|| NetnsError::UnknownHost {
            host: host.to_string(),
            known: self.hosts.iter().map(|h| h.name.as_str()).collect::<Vec<_>>().join(", "),
        })
    }

    /// Takes `host`'s link down or up: its veth end on the bridge, so nothing reaches the host or
    /// leaves it while down (sockets stay open, as on a radio link that drops).
    /// Returns once a link brought up carries traffic again (taking it down is immediate).
    pub fn set_link(&self, host: &str, up: bool) -> Result<(), NetnsError> {
        let (k, _) = self.find(host)?;
        ip(&["-n", &self.switch_namespace], &[format!("link set {} {}", switch_port(k), if up { "up" } else { "down" })])?;
        if up { self.wait_until_links_carry(k..k + 1) } else { Ok(()) }
    }

    /// Waits, up to [`LINK_READY_TIMEOUT`], until the veth pairs of hosts `ks` carry traffic at
    /// both ends (see [`link_not_ready`]). Without this a packet sent early is dropped, and the
    /// first connection waits for TCP's 1 s retransmission.
    fn wait_until_links_carry(&self, ks: std::ops::Range<usize>) -> Result<(), NetnsError> {
        let started = Instant::now();
        for k in ks {
            let host = &self.hosts[k];
            for (namespace, interface) in [(self.switch_namespace.as_str(), switch_port(k)), (host.namespace.as_str(), HOST_INTERFACE.to_string())] {
                loop {
                    let Some(state) = link_not_ready(&link_state(namespace, &interface)?) else { break };
                    if started.elapsed() >= LINK_READY_TIMEOUT {
                        return Err(NetnsError::LinkNotReady { namespace: namespace.to_string(), interface, state, waited: started.elapsed() });
                    }
                    std::thread::sleep(LINK_READY_POLL);
                }
            }
        }
        Ok(())
    }

    /// Every process in `host`'s network namespace.
    pub fn pids(&self, host: &str) -> Result<Vec<i32>, NetnsError> {
        use std::os::unix::fs::MetadataExt;
        let path = netns_path(&self.find(host)?.1.namespace);
        let target = std::fs::metadata(&path).map_err(io_error("stat", &path))?;
        let proc_dir = Path::new("/proc");
        let pids = entries(proc_dir)?
            .into_iter()
            .filter_map(|name| name.parse::<i32>().ok())
            // A process that ended meanwhile has no namespace to compare.
            .filter(|pid| std::fs::metadata(proc_dir.join(pid.to_string()).join("ns/net")).is_ok_and(|m| (m.dev(), m.ino()) == (target.dev(), target.ino())))
            .collect();
        Ok(pids)
    }

    /// Removes everything now (Drop does the same); reports the first failure.
    pub fn remove(mut self) -> Result<(), NetnsError> {
        self.remove_all()
    }

    /// Deletes the run's namespaces that exist and the run directory, trying everything even
    /// after a failure; returns the first failure.
    fn remove_all(&mut self) -> Result<(), NetnsError> {
        if self.removed {
            return Ok(());
        }
        self.removed = true;
        let mut first_error = None;
        let deletes: Vec<String> = self.namespaces().filter(|ns| netns_path(ns).exists()).map(|ns| format!("netns del {ns}")).collect();
        // -force: go on after a failing line, so one stuck namespace does not keep the others.
        if let Err(e) = ip(&["-force"], &deletes) {
            first_error = Some(e);
        }
        if self.made_run_directory
            && let Err(e) = remove_dir_if_present(&self.run_directory)
        {
            first_error.get_or_insert(e);
        }
        first_error.map_or(Ok(()), Err)
    }
}

impl Drop for SimulatedHosts {
    fn drop(&mut self) {
        if let Err(e) = self.remove_all() {
            tracing::warn!("removing simulated hosts {}: {e}", self.switch_namespace.trim_end_matches(".switch"));
        }
    }
}

/// One link as `ip -j -d link show` prints it (only the fields read here).
#[derive(Debug, serde::Deserialize)]
struct LinkState {
    operstate: String,
    qdisc: Option<String>,
    linkinfo: Option<LinkInfo>,
}

#[derive(Debug, serde::Deserialize)]
struct LinkInfo {
    info_slave_kind: Option<String>,
    info_slave_data: Option<SlaveData>,
}

#[derive(Debug, serde::Deserialize)]
struct SlaveData {
    state: Option<String>,
}

/// `interface` in `namespace`, from `ip -n NAMESPACE -j -d link show dev INTERFACE`.
fn link_state(namespace: &str, interface: &str) -> Result<LinkState, NetnsError> {
    let command = format!("ip -n {namespace} -j -d link show dev {interface}");
    let stdout = ip_output(&["-n", namespace, "-j", "-d", "link", "show", "dev", interface], &command)?;
    let unreadable = |reason: String| NetnsError::UnreadableLinkState { command: command.clone(), reason };
    let mut links: Vec<LinkState> = serde_json::from_str(&stdout).map_err(|e| unreadable(e.to_string()))?;
    if links.len() != 1 {
        return Err(unreadable(format!("{} links listed, expected 1", links.len())));
    }
    Ok(links.remove(0))
}

/// Why a link cannot carry traffic yet; None when it can. The kernel brings a link whose
/// carrier came up into service later (its link watch): until then its operstate is not UP and
/// its qdisc is `noop`, which drops every packet sent. A bridge port also has to forward.
fn link_not_ready(link: &LinkState) -> Option<String> {
    let mut reasons = Vec::new();
    if link.operstate != "UP" {
        reasons.push(format!("operstate {}", link.operstate));
    }
    if link.qdisc.as_deref().is_none_or(|q| q == "noop") {
        reasons.push(format!("qdisc {}", link.qdisc.as_deref().unwrap_or("none")));
    }
    if let Some(info) = &link.linkinfo
        && info.info_slave_kind.as_deref() == Some("bridge")
    {
        let state = info.info_slave_data.as_ref().and_then(|d| d.state.as_deref()).unwrap_or("unknown");
        if state != "forwarding" {
            reasons.push(format!("bridge port {state}"));
        }
    }
    if reasons.is_empty() { None } else { Some(reasons.join(", ")) }
}

/// Address of host k (0-based).
fn host_address(k: usize) -> Ipv4Addr {
    // k < MAX_HOSTS (validated), so k + 1 fits.
    Ipv4Addr::new(169, 254, 1, u8::try_from(k + 1).unwrap_or(u8::MAX))
}

/// Name of host k's veth end on the bridge (unique inside the switch namespace, <= 15 chars).
fn switch_port(k: usize) -> String {
    format!("h{k}")
}

fn netns_path(namespace: &str) -> PathBuf {
    Path::new(NETNS_DIR).join(namespace)
}

fn make_dir(path: &Path, mode: u32) -> Result<(), NetnsError> {
    std::fs::create_dir(path).map_err(io_error("create", path))?;
    // Explicitly, as the umask would narrow the mode given to mkdir.
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).map_err(io_error("set the mode of", path))
}

fn remove_dir_if_present(path: &Path) -> Result<(), NetnsError> {
    match std::fs::remove_dir_all(path) {
        Err(e) if e.kind() != io::ErrorKind::NotFound => Err(NetnsError::Io { action: "remove", path: path.to_path_buf(), source: e }),
        _ => Ok(()),
    }
}

fn is_name_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_' || c == '-'
}

fn validate_tag(tag: &str) -> Result<(), NetnsError> {
    let invalid = |reason: String| NetnsError::InvalidTag { tag: tag.to_string(), reason };
    // Characters first: once they are ASCII, bytes count characters.
    if let Some(c) = tag.chars().find(|&c| !is_name_char(c)) {
        return Err(invalid(format!("character {c:?} is not allowed (only A-Z, a-z, 0-9, '_' and '-')")));
    }
    if tag.is_empty() || tag.len() > MAX_TAG_LEN {
        return Err(invalid(format!("it must have 1..={MAX_TAG_LEN} characters, it has {}", tag.len())));
    }
    Ok(())
}

fn validate_hosts(hosts: &[String]) -> Result<(), NetnsError> {
    let invalid = |reason: String| NetnsError::InvalidHosts { reason };
    if hosts.is_empty() {
        return Err(invalid("no hosts given (at least one is needed)".to_string()));
    }
    if hosts.len() > MAX_HOSTS {
        return Err(invalid(format!("{} hosts given, at most {MAX_HOSTS} are supported (one 169.254.1.0/24 subnet)", hosts.len())));
    }
    let mut seen = HashSet::new();
    for (k, host) in hosts.iter().enumerate() {
        if let Some(c) = host.chars().find(|&c| !is_name_char(c)) {
            return Err(invalid(format!("host {k} ({host:?}): character {c:?} is not allowed (only A-Z, a-z, 0-9, '_' and '-')")));
        }
        if host.is_empty() || host.len() > MAX_HOST_NAME_LEN {
            return Err(invalid(format!("host {k} ({host:?}): a host name must have 1..={MAX_HOST_NAME_LEN} characters, it has {}", host.len())));
        }
        if !seen.insert(host.as_str()) {
            return Err(invalid(format!("host {host:?} is given more than once")));
        }
    }
    Ok(())
}

/// iproute2's `ip`: the first in PATH, else in the usual sbin/bin directories (root's PATH may
/// lack /usr/sbin, e.g. under some sudo setups).
fn ip_binary() -> Option<&'static Path> {
    static IP: OnceLock<Option<PathBuf>> = OnceLock::new();
    IP.get_or_init(|| {
        let path_dirs = std::env::var_os("PATH").map(|p| std::env::split_paths(&p).collect::<Vec<_>>()).unwrap_or_default();
        let fallbacks = ["/usr/sbin", "/sbin", "/usr/bin", "/bin"].map(PathBuf::from);
        path_dirs.into_iter().chain(fallbacks).map(|dir| dir.join("ip")).find(|p| is_executable(p))
    })
    .as_deref()
}

fn is_executable(path: &Path) -> bool {
    std::fs::metadata(path).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

const IP_MISSING: &str = "the `ip` command (Debian package iproute2) is not installed: not found in PATH, /usr/sbin, /sbin, /usr/bin or /bin; install it with scripts/setup-system.sh or `apt-get install iproute2`";

/// Runs `ip ARGS -batch -` with `batch` (one `ip` command per line) on stdin; nothing when
/// `batch` is empty. A failure names the failing line and carries ip's stderr.
fn ip(args: &[&str], batch: &[String]) -> Result<(), NetnsError> {
    if batch.is_empty() {
        return Ok(());
    }
    let Some(binary) = ip_binary() else {
        return Err(NetnsError::Unsupported { missing: IP_MISSING.to_string() });
    };
    let command_line = format!("{} {}{}-batch -", binary.display(), args.join(" "), if args.is_empty() { "" } else { " " });
    let spawn_error = |source| NetnsError::Spawn { command: command_line.clone(), source };
    let mut child = Command::new(binary)
        .args(args)
        .args(["-batch", "-"])
        .env("LC_ALL", "C")
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(spawn_error)?;
    let mut input = batch.join("\n");
    input.push('\n');
    // A few kB at most, below the pipe's capacity, so writing before reading stderr cannot block.
    let written = child.stdin.take().map(|mut stdin| stdin.write_all(input.as_bytes()));
    let output = child.wait_with_output().map_err(spawn_error)?;
    if output.status.success() {
        if let Some(Err(source)) = written {
            return Err(spawn_error(source));
        }
        return Ok(());
    }
    let stderr = String::from_utf8_lossy(&output.stderr).trim().to_string();
    Err(NetnsError::Command { failed_lines: failing_batch_lines(batch, &stderr), command: command_line, status: output.status.to_string(), stderr })
}

/// Runs `ip ARGS` and returns what it printed; `command` names it in errors.
fn ip_output(args: &[&str], command: &str) -> Result<String, NetnsError> {
    let Some(binary) = ip_binary() else {
        return Err(NetnsError::Unsupported { missing: IP_MISSING.to_string() });
    };
    let output = Command::new(binary)
        .args(args)
        .env("LC_ALL", "C")
        .stdin(Stdio::null())
        .output()
        .map_err(|source| NetnsError::Spawn { command: command.to_string(), source })?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr).trim().to_string();
        return Err(NetnsError::Command { command: command.to_string(), failed_lines: String::new(), status: output.status.to_string(), stderr });
    }
    String::from_utf8(output.stdout).map_err(|e| NetnsError::UnreadableLinkState { command: command.to_string(), reason: e.to_string() })
}

/// `ip -batch` reports `Command failed -:N` for each failing line (1-based): " at line N: `CMD`"
/// for those, empty when there are none.
fn failing_batch_lines(batch: &[String], stderr: &str) -> String {
    let failed: Vec<String> = stderr
        .lines()
        .filter_map(|line| line.trim().strip_prefix("Command failed -:"))
        .filter_map(|n| n.trim().parse::<usize>().ok())
        .filter_map(|n| batch.get(n.checked_sub(1)?).map(|cmd| format!("line {n}: `{cmd}`")))
        .collect();
    if failed.is_empty() { String::new() } else { format!(" at input {}", failed.join(", ")) }
}

/// What keeps this process from creating simulated hosts; empty when nothing does.
/// `cap_eff`: the effective capability set (None when unknown, then `euid` decides).
fn requirement_gaps(cap_eff: Option<u64>, euid: u32, ip: Option<&Path>) -> Vec<String> {
    let mut gaps = Vec::new();
    match cap_eff {
        Some(caps) => {
            for (cap, name, why) in [
                (CAP_SYS_ADMIN, "CAP_SYS_ADMIN", "to create and enter namespaces and mount"),
                (CAP_NET_ADMIN, "CAP_NET_ADMIN", "to create and configure network links"),
            ] {
                if caps & (1u64 << cap) == 0 {
                    gaps.push(format!(
                        "{name} ({why}) is not in this process's effective capabilities (euid {euid}{}); run as root",
                        if euid == 0 { ", root without it: a restricted container?" } else { "" }
                    ));
                }
            }
        }
        None if euid != 0 => gaps.push(format!("not running as root (euid {euid}); run as root")),
        None => {}
    }
    if !Path::new("/proc/self/ns/net").exists() {
        gaps.push("the kernel has no network namespaces (no /proc/self/ns/net)".to_string());
    }
    match ip {
        None => gaps.push(IP_MISSING.to_string()),
        Some(ip) => match Command::new(ip).arg("-V").env("LC_ALL", "C").stdin(Stdio::null()).output() {
            Ok(out) if out.status.success() && String::from_utf8_lossy(&out.stdout).contains("iproute2") => {}
            Ok(out) => gaps.push(format!(
                "`{} -V` does not report iproute2 ({}: {}{}); install Debian's iproute2",
                ip.display(),
                out.status,
                String::from_utf8_lossy(&out.stdout).trim(),
                String::from_utf8_lossy(&out.stderr).trim()
            )),
            Err(e) => gaps.push(format!("cannot run `{} -V`: {e}", ip.display())),
        },
    }
    gaps
}

/// The effective capability set, from /proc/self/status.
fn effective_capabilities() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let hex = status.lines().find_map(|line| line.strip_prefix("CapEff:"))?;
    u64::from_str_radix(hex.trim(), 16).ok()
}

/// Root (or CAP_SYS_ADMIN and CAP_NET_ADMIN) and a working iproute2 `ip`; otherwise an error
/// that says exactly what is missing and that `resmon run --hosts` needs it.
pub fn check_supported() -> Result<(), NetnsError> {
    // SAFETY: geteuid has no preconditions.
    let euid = unsafe { libc::geteuid() };
    let gaps = requirement_gaps(effective_capabilities(), euid, ip_binary());
    if gaps.is_empty() { Ok(()) } else { Err(NetnsError::Unsupported { missing: gaps.join("; ") }) }
}

/// The pid in a name this module made (`rsm<pid>-…`), None for other names. Pids too large for
/// any process come back as `u64` all the same (they are dead).
fn owner_pid(name: &str) -> Option<u64> {
    let rest = name.strip_prefix(NAME_PREFIX)?;
    let (digits, _) = rest.split_once('-')?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some(digits.parse::<u64>().unwrap_or(u64::MAX))
}

/// Whether `name` was made by a process that no longer runs (not this one).
fn is_stale(name: &str) -> bool {
    owner_pid(name).is_some_and(|pid| pid != u64::from(std::process::id()) && !i32::try_from(pid).is_ok_and(supervisor::procs::pid_alive))
}

/// Names in `dir` (an absent directory has none).
fn entries(dir: &Path) -> Result<Vec<String>, NetnsError> {
    match std::fs::read_dir(dir) {
        Ok(read) => Ok(read.flatten().filter_map(|e| e.file_name().to_str().map(str::to_string)).collect()),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(source) => Err(NetnsError::Io { action: "list", path: dir.to_path_buf(), source }),
    }
}

/// The namespaces and /dev/shm run directories of the runs of process `pid` that exist (none
/// once its runs ended, cleanly or not: a run that died is swept by the next).
pub fn leftovers_of(pid: u32) -> Vec<String> {
    let mark = format!("{NAME_PREFIX}{pid}-");
    let mut found: Vec<String> = entries(Path::new(NETNS_DIR)).unwrap_or_default().into_iter().filter(|n| n.starts_with(&mark)).collect();
    found.extend(entries(Path::new(HOST_DIRS_ROOT)).unwrap_or_default().into_iter().filter(|n| n.starts_with(&mark)));
    found
}

/// Removes namespaces (and /dev/shm run directories) left by runs whose process died (SIGKILL
/// skips Drop): names `rsm<pid>-…` whose pid is not alive. A dead run's pid reused by a live
/// process keeps its leftovers until that process ends. Tries everything; returns how many
/// namespaces were removed, or the first failure.
pub fn sweep_stale() -> Result<usize, NetnsError> {
    let mut first_error = None;
    let mut removed = 0;
    for namespace in entries(Path::new(NETNS_DIR))?.into_iter().filter(|n| is_stale(n)) {
        match ip(&[], &[format!("netns del {namespace}")]) {
            Ok(()) => removed += 1,
            // Another process's sweep got there first.
            Err(_) if !netns_path(&namespace).exists() => {}
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    let shm = Path::new(HOST_DIRS_ROOT);
    for name in entries(shm)?.into_iter().filter(|n| is_stale(n)) {
        let path = shm.join(&name);
        // Only directories: the run directories are; a file of that name is not this module's.
        if std::fs::symlink_metadata(&path).is_ok_and(|m| m.is_dir())
            && let Err(e) = remove_dir_if_present(&path)
        {
            first_error.get_or_insert(e);
        }
    }
    match first_error {
        Some(e) => {
            tracing::warn!("sweeping stale simulated hosts: removed {removed} namespaces, then: {e}");
            Err(e)
        }
        None => Ok(removed),
    }
}

/// Everything needed to enter a host, prepared in advance (C strings, an open descriptor of
/// /run/netns/NAME) so that [`HostEntry::enter`] performs only raw syscalls and is safe to call
/// from `std::os::unix::process::CommandExt::pre_exec` in a forked child of a multi-threaded
/// parent (no allocation, no locks inside `enter`).
#[derive(Debug)]
pub struct HostEntry {
    /// /run/netns/NAME, opened close-on-exec.
    netns: OwnedFd,
    /// The host's shm directory, bound onto /dev/shm.
    shm_source: CString,
    /// The host's iceoryx2 directory, bound onto /tmp/iceoryx2.
    iceoryx2_source: CString,
    /// `resmon: cannot enter simulated host NAME: `, written to stderr before a failing step's name.
    failure_prefix: Vec<u8>,
}

impl HostEntry {
    fn prepare(host: &Host) -> Result<HostEntry, NetnsError> {
        let netns_file = netns_path(&host.namespace);
        let netns = std::fs::File::open(&netns_file).map_err(io_error("open the network namespace", &netns_file))?;
        let iceoryx2_dir = Path::new(ICEORYX2_DIR);
        match std::fs::DirBuilder::new().mode(0o750).create(iceoryx2_dir) {
            Err(e) if e.kind() != io::ErrorKind::AlreadyExists => return Err(NetnsError::Io { action: "create", path: iceoryx2_dir.into(), source: e }),
            _ => {}
        }
        let c_path = |path: PathBuf| {
            CString::new(path.as_os_str().as_bytes()).map_err(|e| NetnsError::Io {
                action: "use",
                path: path.clone(),
                source: io::Error::new(io::ErrorKind::InvalidInput, e),
            })
        };
        Ok(HostEntry {
            netns: netns.into(),
            shm_source: c_path(host.shm_dir())?,
            iceoryx2_source: c_path(host.iceoryx2_dir())?,
            failure_prefix: format!("resmon: cannot enter simulated host {}: ", host.name).into_bytes(),
        })
    }

    /// Puts the calling thread into the host: setns(CLONE_NEWNET) into its network namespace;
    /// then unshare(CLONE_NEWNS), make `/` recursively private (so nothing propagates back) and
    /// bind-mount the host's directories onto /tmp/iceoryx2 and /dev/shm (in that order: the
    /// sources live under the root namespace's /dev/shm). /sys is not remounted (unlike `ip netns
    /// exec`): tools that read /sys/class/net still see the root namespace. Meant for a forked child before exec
    /// (`pre_exec`). On failure writes which step failed to stderr (the io::Error that `spawn`
    /// returns carries only the errno) and returns the error.
    pub fn enter(&self) -> io::Result<()> {
        // SAFETY: setns on a descriptor we own.
        if unsafe { libc::setns(self.netns.as_raw_fd(), libc::CLONE_NEWNET) } != 0 {
            return Err(self.failure(b"setns(CLONE_NEWNET)\n"));
        }
        // SAFETY: plain syscall.
        if unsafe { libc::unshare(libc::CLONE_NEWNS) } != 0 {
            return Err(self.failure(b"unshare(CLONE_NEWNS)\n"));
        }
        // SAFETY: static NUL-terminated paths; null source/type/data are allowed for a
        // propagation change.
        if unsafe { libc::mount(std::ptr::null(), c"/".as_ptr(), std::ptr::null(), libc::MS_REC | libc::MS_PRIVATE, std::ptr::null()) } != 0 {
            return Err(self.failure(b"making / private (mount MS_REC|MS_PRIVATE)\n"));
        }
        // SAFETY: NUL-terminated paths owned by self; bind mounts ignore type and data.
        if unsafe { libc::mount(self.iceoryx2_source.as_ptr(), ICEORYX2_DIR_C.as_ptr(), std::ptr::null(), libc::MS_BIND, std::ptr::null()) } != 0 {
            return Err(self.failure(b"bind-mounting the host's iceoryx2 directory on /tmp/iceoryx2\n"));
        }
        // SAFETY: as above.
        if unsafe { libc::mount(self.shm_source.as_ptr(), SHM_DIR_C.as_ptr(), std::ptr::null(), libc::MS_BIND, std::ptr::null()) } != 0 {
            return Err(self.failure(b"bind-mounting the host's shm directory on /dev/shm\n"));
        }
        Ok(())
    }

    /// The pending errno, after writing the failure prefix and `step` to stderr (raw writes: no
    /// allocation after fork).
    fn failure(&self, step: &'static [u8]) -> io::Error {
        let error = io::Error::last_os_error();
        for part in [self.failure_prefix.as_slice(), step] {
            // SAFETY: write(2) of a buffer we own; a failed diagnostic write is ignored.
            unsafe { libc::write(libc::STDERR_FILENO, part.as_ptr().cast(), part.len()) };
        }
        error
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;
    use std::net::{SocketAddr, TcpListener, TcpStream};
    use std::os::unix::process::CommandExt;
    use std::process::Output;
    use std::sync::mpsc;

    /// The tests need root; without it they fail with check_supported's message.
    fn require_support() {
        if let Err(e) = check_supported() {
            panic!("these tests need root and iproute2: {e}");
        }
    }

    /// A run tag no other test (or concurrent test process) uses.
    fn unique_tag(name: &str) -> String {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        format!("{name}{}", COUNTER.fetch_add(1, Ordering::Relaxed))
    }

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    fn netns_list() -> String {
        let out = Command::new(ip_binary().expect("ip")).args(["netns", "list"]).output().expect("ip netns list");
        assert!(out.status.success(), "ip netns list: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).to_string()
    }

    /// Names in `ip netns list` (lines are `NAME` or `NAME (id: N)`).
    fn listed_namespaces() -> HashSet<String> {
        netns_list().lines().filter_map(|l| l.split_whitespace().next()).map(str::to_string).collect()
    }

    /// This process's namespaces made under `tag` (`rsm<pid>-<seq>-<tag>-…` or `….switch`).
    fn namespaces_with_tag(tag: &str) -> Vec<String> {
        let own = format!("{NAME_PREFIX}{}-", std::process::id());
        listed_namespaces()
            .into_iter()
            .filter(|n| {
                n.strip_prefix(&own)
                    .and_then(|rest| rest.split_once('-'))
                    .is_some_and(|(_, rest)| rest.strip_prefix(tag).is_some_and(|r| r.starts_with('-') || r.starts_with('.')))
            })
            .collect()
    }

    /// Runs `f` on a thread that has entered network namespace `namespace`.
    fn in_namespace<T: Send + 'static>(namespace: &str, f: impl FnOnce() -> T + Send + 'static) -> std::thread::JoinHandle<T> {
        let file = std::fs::File::open(netns_path(namespace)).expect("open namespace");
        std::thread::spawn(move || {
            // SAFETY: setns on an open descriptor; network namespaces are per thread.
            let rc = unsafe { libc::setns(file.as_raw_fd(), libc::CLONE_NEWNET) };
            assert_eq!(rc, 0, "setns: {}", io::Error::last_os_error());
            f()
        })
    }

    fn accept_within(listener: &TcpListener, timeout: Duration) -> (TcpStream, SocketAddr) {
        listener.set_nonblocking(true).expect("nonblocking");
        let deadline = Instant::now() + timeout;
        loop {
            match listener.accept() {
                Ok((stream, peer)) => {
                    stream.set_nonblocking(false).expect("blocking");
                    return (stream, peer);
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock && Instant::now() < deadline => std::thread::sleep(Duration::from_millis(10)),
                Err(e) => panic!("accept: {e}"),
            }
        }
    }

    #[test]
    fn hosts_reach_each_other_over_tcp_and_not_the_root_namespace() {
        require_support();
        let hosts = SimulatedHosts::create(&unique_tag("tcp"), &names(&["alpha", "beta", "gamma"])).expect("create");
        let a = hosts.address("alpha").expect("alpha");
        let b = hosts.address("beta").expect("beta");
        assert_eq!((a, b, hosts.address("gamma")), (Ipv4Addr::new(169, 254, 1, 1), Ipv4Addr::new(169, 254, 1, 2), Some(Ipv4Addr::new(169, 254, 1, 3))));
        assert_eq!(hosts.address("delta"), None);

        let (ready_tx, ready_rx) = mpsc::channel();
        let server = in_namespace(hosts.namespace("alpha").expect("alpha"), move || {
            let listener = TcpListener::bind((a, 7401)).expect("bind in alpha");
            ready_tx.send(()).expect("ready");
            let (mut stream, peer) = accept_within(&listener, Duration::from_secs(30));
            let mut request = [0u8; 11];
            stream.read_exact(&mut request).expect("read");
            stream.write_all(b"pong from alpha").expect("write");
            (peer, request)
        });
        ready_rx.recv_timeout(Duration::from_secs(30)).expect("alpha listens");
        let client = in_namespace(hosts.namespace("beta").expect("beta"), move || {
            let mut stream = TcpStream::connect_timeout(&SocketAddr::from((a, 7401)), Duration::from_secs(10)).expect("beta connects to alpha");
            stream.write_all(b"ping from b").expect("write");
            let mut reply = Vec::new();
            stream.read_to_end(&mut reply).expect("read");
            reply
        });
        let reply = client.join().expect("client thread");
        let (peer, request) = server.join().expect("server thread");
        assert_eq!(&request, b"ping from b");
        assert_eq!(reply, b"pong from alpha");
        assert_eq!(peer.ip(), std::net::IpAddr::V4(b), "alpha sees beta's address as the peer");

        // Isolation: a listener on the root namespace's loopback is reachable from the root
        // namespace but not from beta (whose loopback is its own).
        let root_listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).expect("bind root");
        let root_port = root_listener.local_addr().expect("addr").port();
        let target = SocketAddr::from((Ipv4Addr::LOCALHOST, root_port));
        assert!(TcpStream::connect_timeout(&target, Duration::from_secs(5)).is_ok(), "the root namespace reaches its own listener");
        let from_beta = in_namespace(hosts.namespace("beta").expect("beta"), move || TcpStream::connect_timeout(&target, Duration::from_secs(5)).map(|_| ()))
            .join()
            .expect("beta thread");
        let error = from_beta.expect_err("beta must not reach the root namespace's 127.0.0.1");
        assert_eq!(error.kind(), io::ErrorKind::ConnectionRefused, "{error}");
        hosts.remove().expect("remove");
    }

    #[test]
    fn a_link_taken_down_cuts_its_host_off_until_it_comes_back_and_pids_are_per_host() {
        require_support();
        let hosts = SimulatedHosts::create(&unique_tag("link"), &names(&["alpha", "beta"])).expect("create");
        let a = hosts.address("alpha").expect("alpha");
        let connect_from_beta = |hosts: &SimulatedHosts, port: u16, timeout: Duration| {
            let target = SocketAddr::from((a, port));
            in_namespace(hosts.namespace("beta").expect("beta"), move || TcpStream::connect_timeout(&target, timeout).map(|_| ())).join().expect("beta thread")
        };
        // Up: at the first try (whether a link is in service when create and set_link return is
        // checked directly by created_and_restored_links_are_in_service_and_a_missing_link_is_named).
        // Down: a connection attempt times out.
        let (up, down) = (Duration::from_secs(5), Duration::from_millis(500));
        let listener = in_namespace(hosts.namespace("alpha").expect("alpha"), move || TcpListener::bind((a, 7402)).expect("bind in alpha")).join().expect("alpha thread");
        let first = connect_from_beta(&hosts, 7402, up);
        assert!(first.is_ok(), "up: beta reaches alpha: {first:?}");
        hosts.set_link("alpha", false).expect("down");
        let cut = connect_from_beta(&hosts, 7402, down).expect_err("down: beta must not reach alpha");
        assert!(matches!(cut.kind(), io::ErrorKind::TimedOut | io::ErrorKind::HostUnreachable), "{cut}");
        hosts.set_link("alpha", true).expect("up");
        let again = connect_from_beta(&hosts, 7402, up);
        assert!(again.is_ok(), "the link came back up, so beta reaches alpha: {again:?}");
        drop(listener);
        assert!(hosts.set_link("delta", false).unwrap_err().to_string().contains("\"delta\" is not one of the simulated hosts"));

        // A process entered into beta is beta's, not alpha's, and not the root namespace's.
        let mut child = Command::new("sleep");
        child.arg("30");
        let entry = hosts.entry("beta").expect("entry");
        // SAFETY: enter() only makes raw syscalls (see HostEntry).
        unsafe {
            child.pre_exec(move || entry.enter());
        }
        let mut child = child.spawn().expect("sleep in beta");
        let pid = child.id() as i32;
        assert_eq!(hosts.pids("beta").expect("pids"), vec![pid]);
        assert_eq!(hosts.pids("alpha").expect("pids"), Vec::<i32>::new());
        let _ = child.kill();
        let _ = child.wait();
        assert_eq!(hosts.pids("beta").expect("pids"), Vec::<i32>::new());
        hosts.remove().expect("remove");
    }

    #[test]
    fn a_link_carries_traffic_once_up_in_service_and_forwarding() {
        // Shapes as iproute2 6.x prints them with `-j -d link show dev IF` (trimmed).
        let port = |operstate: &str, qdisc: &str, state: &str| {
            format!(r#"[{{"ifname":"h0","operstate":"{operstate}","qdisc":"{qdisc}","linkinfo":{{"info_kind":"veth","info_slave_kind":"bridge","info_slave_data":{{"state":"{state}","priority":32}}}}}}]"#)
        };
        let host = |operstate: &str, qdisc: &str| format!(r#"[{{"ifname":"eth0","operstate":"{operstate}","qdisc":"{qdisc}","linkinfo":{{"info_kind":"veth"}}}}]"#);
        let read = |json: &str| link_not_ready(&serde_json::from_str::<Vec<LinkState>>(json).expect("parse").remove(0));
        assert_eq!(read(&port("UP", "noqueue", "forwarding")), None);
        assert_eq!(read(&host("UP", "noqueue")), None);
        assert_eq!(read(&host("DOWN", "noop")).as_deref(), Some("operstate DOWN, qdisc noop"));
        assert_eq!(read(&host("LOWERLAYERDOWN", "noqueue")).as_deref(), Some("operstate LOWERLAYERDOWN"));
        assert_eq!(read(&port("UP", "noop", "forwarding")).as_deref(), Some("qdisc noop"));
        assert_eq!(read(&port("UP", "noqueue", "disabled")).as_deref(), Some("bridge port disabled"));
        assert_eq!(read(r#"[{"ifname":"eth0","operstate":"UP"}]"#).as_deref(), Some("qdisc none"));
        assert_eq!(read(r#"[{"ifname":"h0","operstate":"UP","qdisc":"noqueue","linkinfo":{"info_slave_kind":"bridge"}}]"#).as_deref(), Some("bridge port unknown"));
    }

    #[test]
    fn created_and_restored_links_are_in_service_and_a_missing_link_is_named() {
        require_support();
        let hosts = SimulatedHosts::create(&unique_tag("ready"), &names(&["a", "b"])).expect("create");
        let ready = |hosts: &SimulatedHosts| {
            [(hosts.switch_namespace(), "h0"), (hosts.switch_namespace(), "h1"), (hosts.namespace("a").unwrap(), "eth0"), (hosts.namespace("b").unwrap(), "eth0")]
                .map(|(ns, interface)| link_not_ready(&link_state(ns, interface).expect("link state")))
        };
        assert_eq!(ready(&hosts), [None, None, None, None]);
        hosts.set_link("b", false).expect("down");
        // The far end's loss of carrier reaches its operstate asynchronously, like a link coming up.
        let deadline = Instant::now() + LINK_READY_TIMEOUT;
        let (port, far_end) = loop {
            let [_, port, _, far_end] = ready(&hosts);
            let down = |s: &Option<String>| s.as_deref().is_some_and(|s| s.contains("operstate DOWN"));
            if (down(&port) && down(&far_end)) || Instant::now() > deadline {
                break (port, far_end);
            }
            std::thread::sleep(LINK_READY_POLL);
        };
        assert!(port.as_deref().is_some_and(|s| s.contains("operstate DOWN")), "{port:?}");
        assert!(far_end.as_deref().is_some_and(|s| s.contains("operstate DOWN")), "no carrier at the far end: {far_end:?}");
        hosts.set_link("b", true).expect("up");
        assert_eq!(ready(&hosts), [None, None, None, None]);
        let missing = link_state(hosts.switch_namespace(), "h9").expect_err("no such link").to_string();
        assert!(missing.contains("-j -d link show dev h9") && missing.contains("does not exist"), "{missing}");
        hosts.remove().expect("remove");
    }

    /// Runs `sh -c script` entered into a host; returns its output.
    fn run_in(entry: HostEntry, script: &str) -> Output {
        let mut command = Command::new("sh");
        command.arg("-c").arg(script);
        // SAFETY: enter() only makes raw syscalls (see HostEntry).
        unsafe {
            command.pre_exec(move || entry.enter());
        }
        command.output().expect("spawn entered child")
    }

    fn stdout_of(output: &Output) -> String {
        assert!(output.status.success(), "child failed ({}): {}", output.status, String::from_utf8_lossy(&output.stderr));
        String::from_utf8_lossy(&output.stdout).to_string()
    }

    /// The IPv4 addresses in `ip -4 -o addr` output (`N: IF inet ADDR/LEN ...`).
    fn inet_addresses(ip_output: &str) -> HashSet<String> {
        ip_output
            .lines()
            .filter_map(|l| {
                let words: Vec<&str> = l.split_whitespace().collect();
                words.iter().position(|w| *w == "inet").and_then(|i| words.get(i + 1)).map(|a| a.to_string())
            })
            .collect()
    }

    #[test]
    fn processes_of_one_host_share_shm_and_iceoryx2_and_others_do_not() {
        require_support();
        let hosts = SimulatedHosts::create(&unique_tag("entry"), &names(&["a", "b"])).expect("create");
        let file = format!("probe-{}-{}", std::process::id(), unique_tag("f"));
        let ip = ip_binary().expect("ip").display().to_string();

        let written = run_in(hosts.entry("a").expect("entry a"), &format!("echo in-a-shm > /dev/shm/{file} && echo in-a-iox > /tmp/iceoryx2/{file}"));
        stdout_of(&written);
        let read = run_in(hosts.entry("a").expect("entry a"), &format!("cat /dev/shm/{file} /tmp/iceoryx2/{file}"));
        assert_eq!(stdout_of(&read), "in-a-shm\nin-a-iox\n", "a second process of host a sees the first one's files");
        let in_b = run_in(
            hosts.entry("b").expect("entry b"),
            &format!("for f in /dev/shm/{file} /tmp/iceoryx2/{file}; do test -e $f && echo present $f; done; echo checked"),
        );
        assert_eq!(stdout_of(&in_b), "checked\n", "host b must not see host a's files");
        for dir in [HOST_DIRS_ROOT, ICEORYX2_DIR] {
            assert!(!Path::new(dir).join(&file).exists(), "{dir}/{file} must not be in the root namespace");
        }

        let a_addrs = inet_addresses(&stdout_of(&run_in(hosts.entry("a").expect("entry a"), &format!("{ip} -4 -o addr"))));
        let b_addrs = inet_addresses(&stdout_of(&run_in(hosts.entry("b").expect("entry b"), &format!("{ip} -4 -o addr"))));
        assert_eq!(a_addrs, HashSet::from(["127.0.0.1/8".to_string(), "169.254.1.1/24".to_string()]));
        assert_eq!(b_addrs, HashSet::from(["127.0.0.1/8".to_string(), "169.254.1.2/24".to_string()]));

        let unknown = hosts.entry("c").expect_err("c is not a host");
        assert!(unknown.to_string().contains("\"c\" is not one of the simulated hosts (a, b)"), "{unknown}");
        hosts.remove().expect("remove");
    }

    #[test]
    fn a_failing_entry_names_the_failed_step() {
        require_support();
        let hosts = SimulatedHosts::create(&unique_tag("fail"), &names(&["a"])).expect("create");
        let entry = hosts.entry("a").expect("entry a");
        // Without the host's shm directory the last step, the /dev/shm bind mount, fails.
        std::fs::remove_dir(hosts.run_directory().join("a/shm")).expect("remove shm dir");
        let stderr = tempfile::NamedTempFile::new().expect("stderr file");
        let mut command = Command::new("true");
        command.stderr(stderr.reopen().expect("reopen"));
        // SAFETY: enter() only makes raw syscalls (see HostEntry).
        unsafe {
            command.pre_exec(move || entry.enter());
        }
        let error = command.status().expect_err("entering must fail");
        assert_eq!(error.raw_os_error(), Some(libc::ENOENT), "{error}");
        let message = std::fs::read_to_string(stderr.path()).expect("read stderr");
        assert_eq!(message, "resmon: cannot enter simulated host a: bind-mounting the host's shm directory on /dev/shm\n");
        hosts.remove().expect("remove");
    }

    #[test]
    fn remove_and_drop_delete_namespaces_and_directories() {
        require_support();
        for explicit in [true, false] {
            let tag = unique_tag(if explicit { "remove" } else { "drop" });
            let hosts = SimulatedHosts::create(&tag, &names(&["x", "y"])).expect("create");
            let namespaces: Vec<String> =
                ["x", "y"].iter().map(|h| hosts.namespace(h).expect("host").to_string()).chain([hosts.switch_namespace().to_string()]).collect();
            let listed = listed_namespaces();
            for ns in &namespaces {
                assert!(listed.contains(ns), "{ns} exists while the run lives");
            }
            let run_dir = hosts.run_directory().to_path_buf();
            for host in ["x", "y"] {
                for sub in ["shm", "iceoryx2"] {
                    assert!(run_dir.join(host).join(sub).is_dir(), "{host}/{sub} exists while the run lives");
                }
            }
            if explicit {
                hosts.remove().expect("remove");
            } else {
                drop(hosts);
            }
            let listed = listed_namespaces();
            for ns in &namespaces {
                assert!(!listed.contains(ns), "{ns} is gone after {}", if explicit { "remove" } else { "drop" });
                assert!(!netns_path(ns).exists());
            }
            assert!(namespaces_with_tag(&tag).is_empty());
            assert!(!run_dir.exists(), "{} is gone", run_dir.display());
        }
    }

    #[test]
    fn bad_input_is_rejected_clearly_and_leaves_nothing() {
        require_support();
        let tag = unique_tag("bad");
        let cases: Vec<(Vec<String>, &str)> = vec![
            (Vec::new(), "no hosts given"),
            (names(&["a", "b", "a"]), "host \"a\" is given more than once"),
            (names(&["a", "b c"]), "host 1 (\"b c\"): character ' ' is not allowed"),
            (names(&["a/b"]), "character '/' is not allowed"),
            (names(&["a.b"]), "character '.' is not allowed"),
            (names(&["ä"]), "character 'ä' is not allowed"),
            (names(&["ok", ""]), "host 1 (\"\"): a host name must have 1..=64 characters, it has 0"),
            (vec!["h".repeat(65)], "it has 65"),
            ((0..=MAX_HOSTS).map(|k| format!("h{k}")).collect(), "201 hosts given, at most 200"),
        ];
        for (hosts, expected) in cases {
            let error = SimulatedHosts::create(&tag, &hosts).expect_err("invalid hosts");
            assert!(matches!(error, NetnsError::InvalidHosts { .. }), "{error:?}");
            assert!(error.to_string().contains(expected), "{error} should contain {expected:?}");
        }
        for (bad_tag, expected) in [("", "it has 0"), ("a b", "character ' '"), ("a.b", "character '.'"), (&*"t".repeat(33), "it has 33")] {
            let error = SimulatedHosts::create(bad_tag, &names(&["a"])).expect_err("invalid tag");
            assert!(matches!(error, NetnsError::InvalidTag { .. }), "{error:?}");
            assert!(error.to_string().contains(expected), "{error} should contain {expected:?}");
        }
        assert_eq!(namespaces_with_tag(&tag), Vec::<String>::new());
    }

    #[test]
    fn failure_while_building_removes_what_was_made() {
        require_support();
        // The run directory's path is taken by a file, so building fails after the namespaces.
        let prefix = format!("{NAME_PREFIX}{}-{}", std::process::id(), unique_tag("partial"));
        let blocker = Path::new(HOST_DIRS_ROOT).join(&prefix);
        std::fs::write(&blocker, b"not a directory").expect("blocker");
        let result = SimulatedHosts::create_under(&prefix, &names(&["p", "q"]));
        let listed = listed_namespaces();
        let leftovers: Vec<&String> = listed.iter().filter(|n| n.starts_with(&prefix)).collect();
        let blocker_kept = std::fs::read(&blocker).ok();
        let _ = std::fs::remove_file(&blocker);
        let error = result.expect_err("the run directory cannot be made");
        assert!(error.to_string().contains(&format!("cannot create {}", blocker.display())), "{error}");
        assert!(leftovers.is_empty(), "namespaces left behind: {leftovers:?}");
        assert_eq!(blocker_kept.as_deref(), Some(&b"not a directory"[..]), "a path that was not the run's is left alone");

        // A namespace name that exists already is refused before anything is made.
        let prefix = format!("{NAME_PREFIX}{}-{}", std::process::id(), unique_tag("taken"));
        let taken = format!("{prefix}-q");
        ip(&[], &[format!("netns add {taken}")]).expect("add taken");
        let result = SimulatedHosts::create_under(&prefix, &names(&["p", "q"]));
        let leftovers: Vec<String> = listed_namespaces().into_iter().filter(|n| n.starts_with(&prefix) && *n != taken).collect();
        let taken_kept = netns_path(&taken).exists();
        let _ = ip(&[], &[format!("netns del {taken}")]);
        let error = result.expect_err("taken name");
        assert!(matches!(&error, NetnsError::NamespaceExists { namespace, .. } if *namespace == taken), "{error:?}");
        assert!(leftovers.is_empty(), "{leftovers:?}");
        assert!(taken_kept, "the existing namespace is not removed");
    }

    /// Deletes a hand-made namespace and directory even when the test fails.
    struct HandMade {
        namespace: String,
        directory: PathBuf,
    }

    impl HandMade {
        fn new(namespace: String) -> HandMade {
            ip(&[], &[format!("netns add {namespace}")]).expect("ip netns add");
            let directory = Path::new(HOST_DIRS_ROOT).join(&namespace);
            std::fs::create_dir_all(directory.join("h/shm")).expect("dir");
            HandMade { namespace, directory }
        }
    }

    impl Drop for HandMade {
        fn drop(&mut self) {
            if netns_path(&self.namespace).exists() {
                let _ = ip(&[], &[format!("netns del {}", self.namespace)]);
            }
            let _ = std::fs::remove_dir_all(&self.directory);
        }
    }

    #[test]
    fn sweep_removes_namespaces_of_dead_pids_only() {
        require_support();
        let pid_max: u64 = std::fs::read_to_string("/proc/sys/kernel/pid_max").expect("pid_max").trim().parse().expect("pid_max number");
        let own = std::process::id();
        // Above pid_max no process can exist; adding our pid keeps concurrent test processes apart.
        let dead_pid = pid_max + u64::from(own);
        // pid 1 is always alive.
        let live_foreign = HandMade::new(format!("{NAME_PREFIX}1-t{own}-live"));
        let ours = SimulatedHosts::create(&unique_tag("sweep"), &names(&["s"])).expect("create");
        let ours_namespace = ours.namespace("s").expect("s").to_string();

        // A concurrent process's sweep may remove our stale namespace first (then ours does
        // not count it), so the count is checked over a few attempts.
        let mut counted = false;
        for attempt in 0..10 {
            let stale = HandMade::new(format!("{NAME_PREFIX}{dead_pid}-t{own}-stale{attempt}"));
            let removed = sweep_stale().expect("sweep");
            assert!(!netns_path(&stale.namespace).exists(), "stale namespace removed");
            assert!(!listed_namespaces().contains(&stale.namespace));
            assert!(!stale.directory.exists(), "stale directory removed");
            if removed >= 1 {
                counted = true;
                break;
            }
        }
        assert!(counted, "sweep_stale never counted the stale namespace it removed");
        assert!(netns_path(&live_foreign.namespace).exists(), "a live pid's namespace is kept");
        assert!(live_foreign.directory.exists(), "a live pid's directory is kept");
        assert!(netns_path(&ours_namespace).exists() && netns_path(ours.switch_namespace()).exists(), "this process's namespaces are kept");
        assert!(ours.run_directory().join("s/shm").is_dir(), "this process's directories are kept");
        ours.remove().expect("remove");
    }

    #[test]
    fn the_largest_layout_connects_first_and_last_host() {
        require_support();
        let all: Vec<String> = (0..MAX_HOSTS).map(|k| format!("n{k}")).collect();
        let hosts = SimulatedHosts::create(&unique_tag("max"), &all).expect("create 200 hosts");
        let first = hosts.address("n0").expect("n0");
        let last = hosts.address("n199").expect("n199");
        assert_eq!((first, last), (Ipv4Addr::new(169, 254, 1, 1), Ipv4Addr::new(169, 254, 1, 200)));
        let (ready_tx, ready_rx) = mpsc::channel();
        let server = in_namespace(hosts.namespace("n199").expect("n199"), move || {
            let listener = TcpListener::bind((last, 80)).expect("bind in n199");
            ready_tx.send(()).expect("ready");
            let (mut stream, peer) = accept_within(&listener, Duration::from_secs(30));
            let mut request = [0u8; 2];
            stream.read_exact(&mut request).expect("read");
            (peer, request)
        });
        ready_rx.recv_timeout(Duration::from_secs(30)).expect("n199 listens");
        in_namespace(hosts.namespace("n0").expect("n0"), move || {
            let mut stream = TcpStream::connect_timeout(&SocketAddr::from((last, 80)), Duration::from_secs(10)).expect("n0 connects to n199");
            stream.write_all(b"hi").expect("write");
        })
        .join()
        .expect("client thread");
        let (peer, request) = server.join().expect("server thread");
        assert_eq!((peer.ip(), &request), (std::net::IpAddr::V4(first), b"hi"));
        hosts.remove().expect("remove");
    }

    #[test]
    fn owner_pid_reads_only_this_modules_names() {
        assert_eq!(owner_pid("rsm123-0-tag-host"), Some(123));
        assert_eq!(owner_pid("rsm99999999999999999999999-x"), Some(u64::MAX));
        for other in ["rsm-1-x", "rsmx-1", "rsm123", "abc123-x", "rsm12a-x", "iox2_rsm1-x"] {
            assert_eq!(owner_pid(other), None, "{other}");
        }
        assert!(!is_stale(&format!("rsm{}-0-x-y", std::process::id())), "own names are never stale");
        assert!(!is_stale("rsm1-0-x-y"), "pid 1 lives");
        assert!(is_stale("rsm99999999999-0-x-y"));
    }

    #[test]
    fn missing_requirements_are_named() {
        let all = u64::MAX;
        assert!(requirement_gaps(Some(all), 0, ip_binary()).is_empty() || ip_binary().is_none());
        let no_sys_admin = requirement_gaps(Some(all & !(1 << CAP_SYS_ADMIN)), 1000, ip_binary()).join("; ");
        assert!(no_sys_admin.contains("CAP_SYS_ADMIN") && no_sys_admin.contains("euid 1000") && !no_sys_admin.contains("CAP_NET_ADMIN"), "{no_sys_admin}");
        let no_caps = requirement_gaps(Some(0), 0, ip_binary()).join("; ");
        assert!(no_caps.contains("CAP_SYS_ADMIN") && no_caps.contains("CAP_NET_ADMIN") && no_caps.contains("restricted container"), "{no_caps}");
        let not_root = requirement_gaps(None, 1000, ip_binary()).join("; ");
        assert!(not_root.contains("not running as root (euid 1000)"), "{not_root}");
        let no_ip = requirement_gaps(Some(all), 0, None).join("; ");
        assert!(no_ip.contains("iproute2") && no_ip.contains("not installed"), "{no_ip}");
        let not_iproute2 = requirement_gaps(Some(all), 0, Some(Path::new("/bin/true"))).join("; ");
        assert!(not_iproute2.contains("/bin/true -V` does not report iproute2"), "{not_iproute2}");
        let message = NetnsError::Unsupported { missing: no_ip }.to_string();
        assert!(message.starts_with("`resmon run --hosts` simulates each host as a Linux network namespace"), "{message}");
    }

    #[test]
    fn batch_failures_name_the_failing_line() {
        require_support();
        let missing = format!("{NAME_PREFIX}{}-{}-absent", std::process::id(), unique_tag("line"));
        let error = ip(&["-force"], &["netns list".to_string(), format!("netns del {missing}")]).expect_err("deleting an absent namespace fails");
        let text = error.to_string();
        assert!(text.contains(&format!("line 2: `netns del {missing}`")), "{text}");
        assert!(text.contains("No such file or directory"), "{text}");
    }
}
