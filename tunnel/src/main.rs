//! `resmon_tunnel`: bridges one host's iceoryx2 domain to the other hosts of a run over zenoh,
//! with iceoryx2's link tunnel library: the same bridges as its command-line tunnel
//! (`iox2-link-tunnel-zenoh` of iceoryx2-integrations-zenoh-link-tunnel-cli 0.10.0), which
//! relays publish/subscribe and events and nothing else.
//!
//! It differs in when it works. The CLI runs a discovery (listing the domain's services and
//! parsing each one's static config) before every propagation, on every wake-up. With the ~40
//! services of a 9-robot run that is most of a spin: at a 1 ms poll three tunnels used 175 % of a
//! 2-core machine, and at any poll or in reactive mode a lockstep tick across three hosts took
//! 80 ms (profiled with perf: TOML parsing and Debug formatting in `Link::discover`). This one
//! propagates on every wake-up (zenoh arrivals, the run's local notifications, the poll period)
//! and discovers only every `--discovery-ms` (250 ms: at 20 ms the discoveries alone still took
//! 40 % of a core per tunnel).

use clap::Parser;
use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(Debug, Parser)]
#[command(name = "resmon_tunnel", version, about = "Bridge this host's iceoryx2 domain to the run's other hosts over zenoh")]
struct Args {
    /// zenoh configuration (JSON5): endpoints to listen on and connect to.
    #[arg(long)]
    zenoh_config: PathBuf,
    /// iceoryx2 configuration of this host's domain (TOML, as `resmon iceoryx2-config` prints):
    /// its mirrors of remote services get the defaults of this file.
    #[arg(long)]
    iceoryx2_config: PathBuf,
    /// Propagation period when nothing wakes the tunnel, milliseconds.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=1000))]
    poll_ms: u64,
    /// Discovery period, milliseconds: how soon a new service, local or remote, is bridged.
    #[arg(long, default_value_t = 250, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    discovery_ms: u64,
    /// An event service whose notifications wake the tunnel (repeatable): the run's processes
    /// notify after each send, so their samples cross at once.
    #[arg(long = "listener", value_name = "EVENT_SERVICE")]
    listeners: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
enum TunnelError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path} is not an iceoryx2 configuration: {message}")]
    Iceoryx2Config { path: PathBuf, message: String },
    #[error("{path} is not a zenoh configuration: {message}")]
    ZenohConfig { path: PathBuf, message: String },
    #[error("--listener {name:?}: {message}")]
    Listener { name: String, message: String },
    #[error("{what}: {message}")]
    Iceoryx2 { what: &'static str, message: String },
}

fn iox(what: &'static str) -> impl Fn(&dyn std::fmt::Debug) -> TunnelError {
    move |e| TunnelError::Iceoryx2 { what, message: format!("{e:?}") }
}

fn main() -> ExitCode {
    set_log_level_from_env_or(LogLevel::Warn);
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("resmon_tunnel: {e}");
            ExitCode::FAILURE
        }
    }
}

fn load_iceoryx2_config(path: &PathBuf) -> Result<iceoryx2::config::Config, TunnelError> {
    let text = std::fs::read_to_string(path).map_err(|source| TunnelError::Read { path: path.clone(), source })?;
    toml::from_str(&text).map_err(|e: toml::de::Error| TunnelError::Iceoryx2Config { path: path.clone(), message: e.to_string() })
}

fn run(args: &Args) -> Result<(), TunnelError> {
    let config = load_iceoryx2_config(&args.iceoryx2_config)?;
    let zenoh_config = zenoh::Config::from_file(&args.zenoh_config).map_err(|e| TunnelError::ZenohConfig { path: args.zenoh_config.clone(), message: e.to_string() })?;
    let node = NodeBuilder::new().config(&config).create::<ipc::Service>().map_err(|e| iox("cannot create the tunnel's node")(&e))?;
    let carrier = ZenohCarrier::create(zenoh_config).map_err(|e| iox("cannot open the zenoh session")(&e))?;
    let mut link = Link::new(node, Tunnel::new(carrier, &config));
    // Woken when zenoh brings data.
    let arrivals = link.listener().map_err(|e| iox("cannot create the tunnel's wake listener")(&e))?;
    let mut local = Vec::with_capacity(args.listeners.len());
    for name in &args.listeners {
        let listener_error = |message: String| TunnelError::Listener { name: name.clone(), message };
        let service_name = ServiceName::new(name).map_err(|e| listener_error(format!("not a service name: {e:?}")))?;
        let service = link.node().service_builder(&service_name).event().open_or_create().map_err(|e| listener_error(format!("{e:?}")))?;
        let listener = service.listener_builder().create().map_err(|e| listener_error(format!("{e:?}")))?;
        local.push((service, listener));
    }
    let waitset = WaitSetBuilder::new().create::<ipc::Service>().map_err(|e| iox("cannot create the wait set")(&e))?;
    let _poll = waitset.attach_interval(Duration::from_millis(args.poll_ms)).map_err(|e| iox("cannot attach the poll interval")(&e))?;
    let _arrivals = waitset.attach_notification(&arrivals).map_err(|e| iox("cannot attach the wake listener")(&e))?;
    let mut guards = Vec::with_capacity(local.len());
    for (_, listener) in &local {
        guards.push(waitset.attach_notification(listener).map_err(|e| iox("cannot attach a --listener")(&e))?);
    }
    eprintln!("resmon_tunnel: started (poll {} ms, discovery {} ms, {} listeners)", args.poll_ms, args.discovery_ms, local.len());
    let discovery = Duration::from_millis(args.discovery_ms);
    let mut last_discovery: Option<Instant> = None;
    let mut failures = 0u64;
    waitset
        .wait_and_process(|_| {
            let _ = arrivals.try_wait(|_| {});
            for (_, listener) in &local {
                let _ = listener.try_wait(|_| {});
            }
            if last_discovery.is_none_or(|t| t.elapsed() >= discovery) {
                if let Err(e) = link.discover() {
                    report(&mut failures, &format!("discovery failed: {e:?}"));
                }
                last_discovery = Some(Instant::now());
            }
            if let Err(e) = link.propagate() {
                report(&mut failures, &format!("propagation failed: {e:?}"));
            }
            CallbackProgression::Continue
        })
        .map_err(|e| iox("the wait set failed")(&e))?;
    eprintln!("resmon_tunnel: stopped");
    Ok(())
}

/// Logs the 1st, 2nd, 4th, 8th ... failure: a lasting failure must not flood the log.
fn report(failures: &mut u64, message: &str) {
    *failures += 1;
    if failures.is_power_of_two() {
        eprintln!("resmon_tunnel: {message} ({failures} failures so far)");
    }
}
