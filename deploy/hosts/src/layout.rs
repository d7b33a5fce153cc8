//! Host layouts: the same process set spread over several machines, each with its own iceoryx2
//! domain, joined by iceoryx2's zenoh link tunnel (one tunnel process per host).
//!
//! The tunnel is `resmon_tunnel` (crate `tunnel`), iceoryx2's zenoh link tunnel library with a
//! cheaper discovery policy than its CLI; it is woken by zenoh arrivals and by every event
//! service the run's processes notify.
//!
//! A layout is a launch file (see [`supervisor::launch`]) with `[tunnel]` and `[[host]]` tables; with
//! no `[[process]]` of its own it takes the embedded paper process set:
//!
//! ```toml
//! [tunnel]
//! command = "resmon_tunnel"            # resolved against the binary directory, then PATH
//! poll_ms = 10                         # propagation when nothing woke the tunnel
//! discovery_ms = 250                   # how soon a new service is bridged
//! port = 7447                          # zenoh's TCP port (a host may set its own)
//! linger_s = 3.0                       # a host's tunnel outlives its processes this long
//! deadline_ms = 5000                   # lockstep deadline of every process across hosts
//!
//! [[host]]
//! name = "base"
//! address = "192.168.10.1"             # where its zenoh listens and its peers connect
//! processes = ["world", "recorder", "base_station"]
//!
//! [[host]]
//! name = "team-a"
//! address = "192.168.10.2"
//! robots = [1, 2, 3, 4, 5]             # the for_each = "robot" processes of these robots
//! ```
//!
//! Every process of the launch file runs on exactly one host. Host k's zenoh listens on its own
//! address and connects to every host listed before it: a full mesh, since zenoh peers do not
//! route for each other with scouting off. Each process gets `--domain <prefix>-<host>`,
//! `--qos bridged` and `--deadline-ms` appended to its arguments (a launch file used with a
//! layout must not set them itself).

use supervisor::launch::{LaunchError, LaunchFile, ProcessSpec, RestartPolicy};
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};
use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// What is wrong with a host layout; each message names the field, host or process.
#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    #[error("cannot read host layout {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("host layout {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("host layout: {field}: {message}")]
    Invalid { field: String, message: String },
    #[error("host layout: {0}")]
    Launch(#[from] LaunchError),
}

type Result<T> = std::result::Result<T, LayoutError>;

fn invalid(field: impl Into<String>, message: impl Into<String>) -> LayoutError {
    LayoutError::Invalid { field: field.into(), message: message.into() }
}

/// The `[tunnel]` table: how every host's zenoh link tunnel runs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TunnelSettings {
    /// The tunnel executable: absolute, or looked up in the binary directory, then on PATH.
    #[serde(default = "default_tunnel_command")]
    pub command: String,
    /// Propagation period when nothing wakes the tunnel. It propagates at once when zenoh brings
    /// data and when a local process notifies any of the run's event services (it listens on
    /// each), so this only bounds the delay of a sample whose notification was lost.
    #[serde(default = "default_poll_ms")]
    pub poll_ms: u64,
    /// Discovery period: how soon a new service is bridged (services appear at start-up; a
    /// restarted process reopens existing ones). A discovery lists and parses every service of
    /// the domain: every 20 ms, three tunnels still took over a core, and a lockstep tick across
    /// hosts 17-22 ms; every 250 ms, 4.9 ms.
    #[serde(default = "default_discovery_ms")]
    pub discovery_ms: u64,
    /// zenoh's TCP port on hosts that do not set their own.
    #[serde(default = "default_port")]
    pub port: u16,
    /// How long a host's tunnel keeps running after the host's processes have finished, so their
    /// last samples (the world's final tick) reach the other hosts.
    #[serde(default = "default_linger_s")]
    pub linger_s: f64,
    /// The lockstep deadline of every process (`--deadline-ms`): a tick's inputs cross the
    /// tunnel up to four times, about 2 ms each, with stalls of tens of ms on a busy machine.
    #[serde(default = "default_deadline_ms")]
    pub deadline_ms: u64,
}

/// The tunnel binary: this workspace's `resmon_tunnel` (iceoryx2's zenoh link tunnel library).
pub const TUNNEL_BINARY: &str = "resmon_tunnel";

/// Where, in its working directory, the tunnel finds its two configurations.
pub const ZENOH_FILE: &str = "zenoh.json5";
pub const ICEORYX2_FILE: &str = "config/iceoryx2.toml";
/// How long a zenoh publication may wait for a peer's full transmission queue before that
/// peer's session is closed, microseconds (see [`HostLayout::zenoh_config`]).
pub const BLOCK_BEFORE_CLOSE_US: u64 = 250_000;


fn default_tunnel_command() -> String {
    TUNNEL_BINARY.into()
}
fn default_poll_ms() -> u64 {
    10
}
fn default_discovery_ms() -> u64 {
    250
}
fn default_port() -> u16 {
    7447
}
fn default_linger_s() -> f64 {
    3.0
}
fn default_deadline_ms() -> u64 {
    5000
}

impl Default for TunnelSettings {
    fn default() -> Self {
        Self { command: default_tunnel_command(), poll_ms: default_poll_ms(), discovery_ms: default_discovery_ms(), port: default_port(), linger_s: default_linger_s(), deadline_ms: default_deadline_ms() }
    }
}

impl TunnelSettings {
    /// The validated linger time.
    pub fn linger(&self) -> Duration {
        Duration::from_secs_f64(self.linger_s)
    }

    fn validate(&self) -> Result<()> {
        if self.command.trim().is_empty() {
            return Err(invalid("tunnel.command", "is empty"));
        }
        if !(1..=1000).contains(&self.poll_ms) {
            return Err(invalid("tunnel.poll_ms", format!("must be in 1..=1000 ms, got {}", self.poll_ms)));
        }
        if !(1..=10_000).contains(&self.discovery_ms) {
            return Err(invalid("tunnel.discovery_ms", format!("must be in 1..=10000 ms, got {}", self.discovery_ms)));
        }
        if self.port == 0 {
            return Err(invalid("tunnel.port", "must be in 1..=65535, got 0"));
        }
        if !(self.linger_s.is_finite() && (0.0..=600.0).contains(&self.linger_s)) {
            return Err(invalid("tunnel.linger_s", format!("must be a number of seconds in 0..=600, got {}", self.linger_s)));
        }
        if !(1..=86_400_000).contains(&self.deadline_ms) {
            return Err(invalid("tunnel.deadline_ms", format!("must be in 1..=86400000 ms, got {}", self.deadline_ms)));
        }
        Ok(())
    }
}

/// One `[[host]]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostSpec {
    /// `[A-Za-z0-9_-]`, unique; also names the host's iceoryx2 domain and its tunnel process.
    pub name: String,
    /// The address the host's zenoh listens on and its peers connect to: the machine's own on a
    /// real deployment. `resmon run --hosts` replaces it with a link-local address of its own
    /// simulated host, so it may be left out there.
    #[serde(default)]
    pub address: Option<String>,
    /// zenoh's TCP port here (default: `tunnel.port`).
    #[serde(default)]
    pub port: Option<u16>,
    /// Processes of the launch file by their expanded name (`world`, `agent-3`, ...).
    #[serde(default)]
    pub processes: Vec<String>,
    /// Robot ids whose `for_each = "robot"` processes run here.
    #[serde(default)]
    pub robots: Vec<u32>,
}

/// A validated host layout and the launch file it spreads.
#[derive(Debug, Clone, PartialEq)]
pub struct HostLayout {
    pub tunnel: TunnelSettings,
    pub hosts: Vec<HostSpec>,
    pub launch: LaunchFile,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLayout {
    #[serde(default)]
    tunnel: TunnelSettings,
    #[serde(default, rename = "host")]
    hosts: Vec<HostSpec>,
}

/// The processes of one host, ready for its supervisor: its tunnel first, then its share of the
/// launch file.
#[derive(Debug, Clone, PartialEq)]
pub struct HostPlan {
    pub host: String,
    /// The host's iceoryx2 domain: `<prefix>-<host>`.
    pub domain: String,
    /// The zenoh configuration (JSON5) its tunnel reads.
    pub zenoh_config: String,
    pub specs: Vec<ProcessSpec>,
}

impl HostLayout {
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| LayoutError::Read { path: path.into(), source })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses a layout; `default_launch` (a launch file's TOML) supplies `[supervisor]` and the
    /// `[[process]]`es the layout does not define itself.
    pub fn parse_with_default(text: &str, origin: &str, default_launch: &str) -> Result<Self> {
        let parse = |message: String| LayoutError::Parse { origin: origin.into(), message };
        let mut table: toml::Table = toml::from_str(text).map_err(|e| parse(e.to_string()))?;
        let mut own = toml::Table::new();
        for key in ["tunnel", "host"] {
            if let Some(v) = table.remove(key) {
                own.insert(key.into(), v);
            }
        }
        let raw: RawLayout = toml::Value::Table(own).try_into().map_err(|e: toml::de::Error| parse(e.to_string()))?;
        if !table.contains_key("process") {
            let default: toml::Table = toml::from_str(default_launch).map_err(|e| parse(format!("default launch file: {e}")))?;
            for (k, v) in default {
                table.entry(k).or_insert(v);
            }
        }
        let launch_text = toml::to_string(&table).map_err(|e| parse(e.to_string()))?;
        let launch = LaunchFile::from_toml_str(&launch_text)?;
        let layout = Self { tunnel: raw.tunnel, hosts: raw.hosts, launch };
        layout.validate()?;
        Ok(layout)
    }

    /// Parses a layout, defaulting to the paper's process set.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        Self::parse_with_default(text, origin, runner::DEFAULT_LAUNCH_TOML)
    }

    fn validate(&self) -> Result<()> {
        self.tunnel.validate()?;
        if self.hosts.is_empty() {
            return Err(invalid("host", "the layout defines no [[host]]"));
        }
        let mut names = BTreeSet::new();
        for (i, h) in self.hosts.iter().enumerate() {
            let field = |f: &str| format!("host[{i}] ({}).{f}", h.name);
            supervisor::launch::validate_process_name(&h.name).map_err(|m| invalid(field("name"), m))?;
            if h.name.len() > 20 {
                return Err(invalid(field("name"), format!("`{}` is longer than 20 characters (it is part of the host's iceoryx2 domain)", h.name)));
            }
            if !names.insert(h.name.as_str()) {
                return Err(invalid(field("name"), format!("host `{}` is defined twice", h.name)));
            }
            if let Some(a) = &h.address {
                a.parse::<IpAddr>().map_err(|_| invalid(field("address"), format!("`{a}` is not an IPv4 or IPv6 address")))?;
            }
            if h.port == Some(0) {
                return Err(invalid(field("port"), "must be in 1..=65535, got 0"));
            }
            if h.processes.is_empty() && h.robots.is_empty() {
                return Err(invalid(field("processes"), "the host runs nothing: give it processes or robots"));
            }
        }
        Ok(())
    }

    pub fn host(&self, name: &str) -> Result<&HostSpec> {
        self.hosts.iter().find(|h| h.name == name).ok_or_else(|| invalid("host", format!("no host `{name}` in the layout (hosts: {})", self.host_names().join(", "))))
    }

    pub fn host_names(&self) -> Vec<String> {
        self.hosts.iter().map(|h| h.name.clone()).collect()
    }

    /// Which host each expanded process runs on: every process on exactly one host, every name
    /// and robot a host lists in the launch file's expansion.
    pub fn assign(&self, specs: &[ProcessSpec], robot_ids: &[u32]) -> Result<BTreeMap<String, Vec<ProcessSpec>>> {
        let mut out: BTreeMap<String, Vec<ProcessSpec>> = self.hosts.iter().map(|h| (h.name.clone(), Vec::new())).collect();
        for (i, h) in self.hosts.iter().enumerate() {
            for p in &h.processes {
                if !specs.iter().any(|s| &s.name == p) {
                    return Err(invalid(format!("host[{i}] ({}).processes", h.name), format!("no process `{p}` in the launch file (processes: {})", specs.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", "))));
                }
            }
            for r in &h.robots {
                if !robot_ids.contains(r) {
                    return Err(invalid(format!("host[{i}] ({}).robots", h.name), format!("robot {r} is not in the team 1..={}", robot_ids.len())));
                }
            }
        }
        for spec in specs {
            let on: Vec<&HostSpec> = self.hosts.iter().filter(|h| h.processes.contains(&spec.name) || spec.robot.is_some_and(|r| h.robots.contains(&r))).collect();
            match on.as_slice() {
                [] => return Err(invalid("host", format!("process `{}` runs on no host", spec.name))),
                [h] => out.entry(h.name.clone()).or_default().push(spec.clone()),
                many => return Err(invalid("host", format!("process `{}` is on more than one host: {}", spec.name, many.iter().map(|h| h.name.as_str()).collect::<Vec<_>>().join(", ")))),
            }
        }
        Ok(out)
    }

    /// zenoh's endpoint of host `index` at `address`.
    fn endpoint(&self, index: usize, address: IpAddr) -> String {
        let port = self.hosts[index].port.unwrap_or(self.tunnel.port);
        match address {
            IpAddr::V4(a) => format!("tcp/{a}:{port}"),
            IpAddr::V6(a) => format!("tcp/[{a}]:{port}"),
        }
    }

    /// The address of every host: `overrides` first (a simulated host's), else the layout's.
    pub fn addresses(&self, overrides: &BTreeMap<String, IpAddr>) -> Result<Vec<IpAddr>> {
        self.hosts
            .iter()
            .enumerate()
            .map(|(i, h)| match (overrides.get(&h.name), &h.address) {
                (Some(a), _) => Ok(*a),
                (None, Some(a)) => a.parse().map_err(|_| invalid(format!("host[{i}] ({}).address", h.name), format!("`{a}` is not an IP address"))),
                (None, None) => Err(invalid(format!("host[{i}] ({}).address", h.name), "is not set (only `resmon run --hosts` assigns addresses itself)")),
            })
            .collect()
    }

    /// The zenoh configuration of host `index`: peer mode, listening on its own endpoint,
    /// connecting to every host before it, no scouting (explicit endpoints only: the default
    /// multicast scouting and `[::]` listener advertise nothing usable on link-local networks),
    /// and blocking congestion control on every key: zenoh's default drops a sample when the
    /// transmission queue stays full for 1 ms, which lost whole WorldTicks on a busy 2-core host.
    /// A peer whose queue stays full for [`BLOCK_BEFORE_CLOSE_US`] (its link is down) has its
    /// session closed instead of holding the tunnel (zenoh's default is 5 s, in which every other
    /// host's traffic waits too); connecting peers retry every 0.2–1 s, so a link that comes back
    /// is used again within about a second.
    pub fn zenoh_config(&self, index: usize, addresses: &[IpAddr]) -> String {
        let listen = self.endpoint(index, addresses[index]);
        let connect: Vec<String> = (0..index).map(|j| format!("\"{}\"", self.endpoint(j, addresses[j]))).collect();
        format!(
            "{{\n  mode: \"peer\",\n  listen: {{ endpoints: [\"{listen}\"] }},\n  connect: {{ endpoints: [{}], retry: {{ period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2 }} }},\n  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},\n  qos: {{ publication: [{{ key_exprs: [\"**\"], config: {{ congestion_control: \"block\" }} }}] }},\n  transport: {{ link: {{ tx: {{ queue: {{ congestion_control: {{ block: {{ wait_before_close: {BLOCK_BEFORE_CLOSE_US} }} }} }} }} }} }},\n}}\n",
            connect.join(", ")
        )
    }

    /// The plan of host `name`: its tunnel (working directory `tunnel_dir`, which must hold
    /// `zenoh.json5` and `config/iceoryx2.toml`) and its processes with the host's domain.
    pub fn plan(&self, name: &str, specs: &[ProcessSpec], robot_ids: &[u32], prefix: &str, addresses: &[IpAddr], tunnel_program: &Path, tunnel_dir: &Path) -> Result<HostPlan> {
        self.host(name)?;
        let index = self.hosts.iter().position(|h| h.name == name).unwrap_or_default();
        let domain = host_domain(prefix, name);
        ipc_types::validate_run_prefix(&domain).map_err(|e| invalid(format!("host[{index}] ({name}).name"), format!("the domain `{domain}` is not valid: {e}")))?;
        let mut assigned = self.assign(specs, robot_ids)?;
        let mut tunnel = ProcessSpec::new(tunnel_process_name(name), tunnel_program.display().to_string());
        tunnel.args = ["--zenoh-config", ZENOH_FILE, "--iceoryx2-config", ICEORYX2_FILE].map(String::from).to_vec();
        tunnel.args.extend(["--poll-ms".into(), self.tunnel.poll_ms.to_string(), "--discovery-ms".into(), self.tunnel.discovery_ms.to_string()]);
        let names = ipc_types::ServiceNames::new(prefix).map_err(|e| invalid("prefix", e.to_string()))?;
        for service in names.notified_event_services(robot_ids.len()).map_err(|e| invalid("prefix", e.to_string()))? {
            tunnel.args.extend(["--listener".into(), service.as_str().to_string()]);
        }
        tunnel.cwd = Some(tunnel_dir.to_path_buf());
        // The tunnel creates no ready file; a crashed one is restarted, and the processes it
        // serves only wait for their inputs meanwhile.
        tunnel.wait_ready = false;
        tunnel.restart = RestartPolicy::OnFailure;
        tunnel.max_restarts = 3;
        tunnel.critical = true;
        let mut plan_specs = vec![tunnel];
        for mut spec in assigned.remove(name).unwrap_or_default() {
            spec.args.extend(["--domain".into(), domain.clone(), "--qos".into(), "bridged".into(), "--deadline-ms".into(), self.tunnel.deadline_ms.to_string()]);
            plan_specs.push(spec);
        }
        Ok(HostPlan { host: name.into(), domain, zenoh_config: self.zenoh_config(index, addresses), specs: plan_specs })
    }
}

/// A host's iceoryx2 domain: the run prefix and the host name.
pub fn host_domain(prefix: &str, host: &str) -> String {
    format!("{prefix}-{host}")
}

/// The supervisor's name for a host's tunnel process.
pub fn tunnel_process_name(host: &str) -> String {
    format!("tunnel-{host}")
}

/// Where the tunnel executable `command` is: an absolute or relative path as given, else in
/// `bin_dir`, else on PATH; an error saying how to install it otherwise.
pub fn find_tunnel(command: &str, bin_dir: &Path) -> std::result::Result<PathBuf, String> {
    let given = Path::new(command);
    if given.components().count() > 1 {
        return if given.is_file() { Ok(given.to_path_buf()) } else { Err(format!("the zenoh link tunnel {} does not exist", given.display())) };
    }
    let mut places = vec![bin_dir.to_path_buf()];
    places.extend(std::env::var_os("PATH").map(|p| std::env::split_paths(&p).collect::<Vec<_>>()).unwrap_or_default());
    places
        .iter()
        .map(|dir| dir.join(command))
        .find(|p| p.is_file())
        .ok_or_else(|| format!("the zenoh link tunnel `{command}` is in neither {} nor PATH; build it with `cargo build --release -p tunnel`", bin_dir.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const LAYOUT: &str = r#"
[tunnel]
poll_ms = 2
deadline_ms = 4000

[[host]]
name = "base"
address = "10.0.0.1"
processes = ["world", "recorder", "base_station"]

[[host]]
name = "team-a"
address = "10.0.0.2"
port = 7500
robots = [1, 2, 3, 4, 5]

[[host]]
name = "team-b"
address = "fe80::2"
robots = [6, 7, 8, 9]
"#;

    fn vars() -> BTreeMap<String, String> {
        [("scenario", "/s.toml"), ("run_dir", "/run"), ("prefix", "p1"), ("mode", "lockstep"), ("robot_lost_grace_s", "3"), ("policy", "exact")].into_iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
    }

    fn ids() -> Vec<u32> {
        (1..=9).collect()
    }

    fn specs(layout: &HostLayout) -> Vec<ProcessSpec> {
        layout.launch.expand(&vars(), &ids()).expect("expand")
    }

    #[test]
    fn a_layout_without_processes_spreads_the_paper_process_set() {
        let layout = HostLayout::from_toml_str(LAYOUT, "test").expect("valid");
        assert_eq!(layout.launch, LaunchFile::from_toml_str(runner::DEFAULT_LAUNCH_TOML).expect("paper"));
        assert_eq!((layout.tunnel.command.as_str(), layout.tunnel.poll_ms, layout.tunnel.discovery_ms, layout.tunnel.port, layout.tunnel.deadline_ms), ("resmon_tunnel", 2, 250, 7447, 4000));
        let all = specs(&layout);
        let assigned = layout.assign(&all, &ids()).expect("assign");
        let names = |h: &str| assigned[h].iter().map(|s| s.name.clone()).collect::<Vec<_>>();
        assert_eq!(names("base"), ["world", "recorder", "base_station"]);
        assert_eq!(names("team-a"), ["agent-1", "agent-2", "agent-3", "agent-4", "agent-5"]);
        assert_eq!(names("team-b"), ["agent-6", "agent-7", "agent-8", "agent-9"]);
        // Every process exactly once.
        assert_eq!(assigned.values().map(Vec::len).sum::<usize>(), all.len());
    }

    #[test]
    fn a_host_plan_has_its_tunnel_first_and_its_processes_in_its_domain() {
        let layout = HostLayout::from_toml_str(LAYOUT, "test").expect("valid");
        let addresses = layout.addresses(&BTreeMap::new()).expect("addresses");
        let plan = layout.plan("team-a", &specs(&layout), &ids(), "p1", &addresses, Path::new("/bin/tunnel"), Path::new("/run/hosts/team-a")).expect("plan");
        assert_eq!(plan.domain, "p1-team-a");
        assert_eq!(plan.specs[0].name, "tunnel-team-a");
        let args = &plan.specs[0].args;
        assert_eq!(args[..8], ["--zenoh-config", "zenoh.json5", "--iceoryx2-config", "config/iceoryx2.toml", "--poll-ms", "2", "--discovery-ms", "250"]);
        // Woken by every event service the run's processes notify: 9 channels' events and the
        // 9 robots' measurement doorbells.
        let listened: Vec<&str> = args[8..].chunks(2).map(|pair| {
            assert_eq!(pair[0], "--listener");
            pair[1].as_str()
        }).collect();
        assert_eq!(listened.len(), 9 + 9, "{listened:?}");
        assert!(listened.contains(&"resmon/p1/recorder/progress/event"), "{listened:?}");
        assert!(listened.contains(&"resmon/p1/world/tick/event") && listened.contains(&"resmon/p1/agent/measurement/doorbell-8"), "{listened:?}");
        assert!(listened.iter().all(|l| l.starts_with("resmon/p1/")));
        assert_eq!(plan.specs[0].cwd.as_deref(), Some(Path::new("/run/hosts/team-a")));
        assert!(!plan.specs[0].wait_ready);
        assert_eq!(plan.specs.len(), 6);
        for s in &plan.specs[1..] {
            let tail: Vec<&str> = s.args[s.args.len() - 6..].iter().map(String::as_str).collect();
            assert_eq!(tail, ["--domain", "p1-team-a", "--qos", "bridged", "--deadline-ms", "4000"], "{}", s.name);
        }
        // Listens on its own port, connects to the host before it only.
        assert!(plan.zenoh_config.contains(r#"listen: { endpoints: ["tcp/10.0.0.2:7500"] }"#), "{}", plan.zenoh_config);
        assert!(plan.zenoh_config.contains(r#"connect: { endpoints: ["tcp/10.0.0.1:7447"], retry"#), "{}", plan.zenoh_config);
        // A peer that cannot take data is closed after a quarter second, not after zenoh's 5 s.
        assert!(plan.zenoh_config.contains("block: { wait_before_close: 250000 }"), "{}", plan.zenoh_config);
        let last = layout.zenoh_config(2, &addresses);
        assert!(last.contains(r#"listen: { endpoints: ["tcp/[fe80::2]:7447"] }"#), "{last}");
        assert!(last.contains(r#"connect: { endpoints: ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7500"], retry"#), "{last}");
        assert!(layout.zenoh_config(0, &addresses).contains("connect: { endpoints: [], retry"));
    }

    #[test]
    fn simulated_addresses_override_the_layout_and_are_required_otherwise() {
        let text = LAYOUT.replace("address = \"10.0.0.2\"\n", "");
        let layout = HostLayout::from_toml_str(&text, "test").expect("an address may be left out");
        let err = layout.addresses(&BTreeMap::new()).expect_err("team-a has no address").to_string();
        assert!(err.contains("host[1] (team-a).address") && err.contains("not set"), "{err}");
        let overrides: BTreeMap<String, IpAddr> = layout.host_names().into_iter().zip(["169.254.1.1", "169.254.1.2", "169.254.1.3"]).map(|(h, a)| (h, a.parse().expect("ip"))).collect();
        let addresses = layout.addresses(&overrides).expect("all simulated");
        assert_eq!(addresses[1], "169.254.1.2".parse::<IpAddr>().expect("ip"));
        assert!(layout.zenoh_config(2, &addresses).contains("tcp/169.254.1.2:7500"));
    }

    #[test]
    fn bad_layouts_are_refused_naming_what_is_wrong() {
        let cases: &[(&str, &str, &str)] = &[
            ("poll_ms = 2", "poll_ms = 0", "tunnel.poll_ms"),
            ("poll_ms = 2", "discovery_ms = 0", "tunnel.discovery_ms"),
            ("deadline_ms = 4000", "deadline_ms = 0", "tunnel.deadline_ms"),
            ("deadline_ms = 4000", "linger_s = -1.0", "tunnel.linger_s"),
            ("deadline_ms = 4000", "colour = 1", "unknown field `colour`"),
            ("name = \"team-b\"", "name = \"team-a\"", "defined twice"),
            ("name = \"team-b\"", "name = \"team b\"", "host[2] (team b).name"),
            ("name = \"team-b\"", "name = \"a-very-long-host-name-indeed\"", "longer than 20"),
            ("address = \"fe80::2\"", "address = \"robot-9.local\"", "not an IPv4 or IPv6 address"),
            ("port = 7500", "port = 0", "host[1] (team-a).port"),
            ("robots = [6, 7, 8, 9]", "robots = []", "runs nothing"),
        ];
        for (from, to, expected) in cases {
            assert!(LAYOUT.contains(from), "{from}");
            let err = HostLayout::from_toml_str(&LAYOUT.replacen(from, to, 1), "test").expect_err(to).to_string();
            assert!(err.contains(expected), "{to}: {err}");
        }
        let err = HostLayout::from_toml_str("[tunnel]\n", "x.toml").expect_err("no hosts").to_string();
        assert!(err.contains("no [[host]]"), "{err}");
        let err = HostLayout::from_toml_str("[[host]\n", "x.toml").expect_err("bad toml").to_string();
        assert!(err.starts_with("host layout x.toml:"), "{err}");
    }

    #[test]
    fn every_process_runs_on_exactly_one_host() {
        let check = |from: &str, to: &str, expected: &str| {
            let layout = HostLayout::from_toml_str(&LAYOUT.replacen(from, to, 1), "test").expect("parses");
            let err = layout.assign(&specs(&layout), &ids()).expect_err(to).to_string();
            assert!(err.contains(expected), "{to}: {err}");
        };
        check("robots = [6, 7, 8, 9]", "robots = [6, 7, 8]", "process `agent-9` runs on no host");
        check("robots = [6, 7, 8, 9]", "robots = [5, 6, 7, 8, 9]", "`agent-5` is on more than one host: team-a, team-b");
        check("robots = [6, 7, 8, 9]", "robots = [6, 7, 8, 9, 10]", "robot 10 is not in the team 1..=9");
        check("\"base_station\"]", "\"base_station\", \"agent-6\"]", "`agent-6` is on more than one host: base, team-b");
        check("\"base_station\"]", "\"base-station\"]", "no process `base-station` in the launch file");
    }

    #[test]
    fn the_tunnel_is_found_in_the_binary_directory_or_refused_with_how_to_install_it() {
        let dir = tempfile::tempdir().expect("tempdir");
        let err = find_tunnel("no-such-tunnel-binary", dir.path()).expect_err("missing");
        assert!(err.contains("cargo build") && err.contains("no-such-tunnel-binary"), "{err}");
        std::fs::write(dir.path().join("my-tunnel"), "").expect("write");
        assert_eq!(find_tunnel("my-tunnel", dir.path()), Ok(dir.path().join("my-tunnel")));
        assert!(find_tunnel("/nonexistent/tunnel", dir.path()).expect_err("absent").contains("does not exist"));
    }
}
