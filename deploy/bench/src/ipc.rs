//! The IPC benchmark: this process and a `resmon_bench_peer` process play ping-pong with one
//! payload type at a time, over
//! - iceoryx2 publish/subscribe, busy-polling `receive()` (`poll`),
//! - iceoryx2 publish/subscribe + event, waiting on a WaitSet with [`Waiter::wait_until`] as every resmon
//!   process does (`block`),
//! - a Unix domain stream socket (std::os::unix::net) with spinning non-blocking reads (`poll`)
//!   or blocking reads (`block`), carrying the same bytes,
//! - and the machine's two floors ([`floor`](super::floor)): a raw shared-memory ping-pong
//!   spinning on a sequence word (`shm_floor`, poll) and the same with FUTEX_WAIT/FUTEX_WAKE
//!   (`wake_floor`, block). Each iceoryx2 median is reported as a multiple of the floor of its
//!   wait mode.
//!
//! Each round trip: t0 = clock before sending; the peer stamps its receive time t1 into the
//! echo (the payload's tick/sequence field); t2 = clock when the echo is in hand. Round trip =
//! t2 − t0, one way = t1 − t0 (CLOCK_MONOTONIC is shared by all processes of the machine). Both
//! sides copy the whole payload each way, as `Outbox::send` does.

use super::stats::{human_bytes, human_ns, text_table, Percentiles};
use super::floor::{Direction, FloorRegion};
use super::{sys, BenchError, PrefixGuard};
use core::fmt::Debug;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use runtime::wait::{WaitEnd, Waiter};
use runtime::{create_node, open_event, open_publish_subscribe};
use ipc_types::{iceoryx2_config, AgentStatus, DesiredGraph, EventQos, FaultReport, PubSubQos, SharedMeasurement, VelocityCommand, WorldTick};
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use super::plot::{log_bounds, plot_error};
use plotters::coord::combinators::IntoLogRange;
use plotters::prelude::*;
use reports::plotting::{register_fonts, FONT};

/// Round trips measured per case unless `--iterations` says otherwise.
pub const DEFAULT_ITERATIONS: usize = 100_000;
/// Round trips per case with `--quick`.
pub const QUICK_ITERATIONS: usize = 1_000;
/// The peer's executable (a `[[bin]]` of this package).
pub const PEER_BINARY: &str = "resmon_bench_peer";
/// The stamp that tells the peer to exit.
const STOP_STAMP: u64 = u64::MAX;
/// How long the peer may take to answer its first message.
const PEER_START_TIMEOUT: Duration = Duration::from_secs(10);
/// How long one echo may take before the case fails.
const ECHO_TIMEOUT: Duration = Duration::from_secs(5);
/// Poll loops look at the clock once per this many empty polls.
const SPINS_PER_CLOCK_CHECK: u32 = 1024;

/// `resmon bench ipc`.
#[derive(Debug, Clone, clap::Args)]
pub struct IpcBenchArgs {
    /// A few thousand round trips per case (CI: checks that every figure is produced).
    #[arg(long)]
    pub quick: bool,
    /// Output directory for ipc.csv, ipc_one_way.csv and ipc.png.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Round trips measured per case, after a warm-up of a tenth as many (default 100000, quick 1000).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Do not pin this process and the peer to two different CPUs.
    #[arg(long, conflicts_with = "same_cpu")]
    pub no_pin: bool,
    /// Pin both processes to one CPU (wake-ups without a cross-CPU interrupt); blocking cases
    /// only, since two busy-polling processes on one CPU only measure the scheduler's time slice.
    #[arg(long)]
    pub same_cpu: bool,
    /// Directory holding resmon_bench_peer (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    #[command(flatten)]
    pub cpu_latency: supervisor::cpu_latency::CpuLatencyArg,
}

/// How the two processes talk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    Iceoryx2,
    Uds,
    /// Raw shared memory, spinning (the hardware's floor; wait `poll` only).
    #[value(name = "shm_floor")]
    ShmFloor,
    /// Raw shared memory with a futex wake-up (the kernel's floor; wait `block` only).
    #[value(name = "wake_floor")]
    WakeFloor,
}

/// How a receiver waits for the next message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Wait {
    /// Busy-polling.
    Poll,
    /// Blocking (iceoryx2: event + WaitSet; socket: blocking read).
    Block,
}

impl Transport {
    pub fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Uds => "uds",
            Transport::ShmFloor => "shm_floor",
            Transport::WakeFloor => "wake_floor",
        }
    }

    /// The floor a transport's median is compared with, for wait mode `wait`.
    pub fn floor_of(wait: Wait) -> Transport {
        match wait {
            Wait::Poll => Transport::ShmFloor,
            Wait::Block => Transport::WakeFloor,
        }
    }
}

impl Wait {
    pub fn name(self) -> &'static str {
        match self {
            Wait::Poll => "poll",
            Wait::Block => "block",
        }
    }
}

/// A payload the benchmark sends: a `#[repr(C)]` plain-data type with a u64 field the peer
/// overwrites with its receive time.
///
/// # Safety
/// Every bit pattern, all zeros included, must be a valid value of the type (only integers,
/// floats and arrays of them), so a buffer of received bytes may be viewed as one.
pub unsafe trait BenchPayload: ZeroCopySend + Copy + Debug + 'static {
    /// The u64 stamp.
    fn stamp(&self) -> u64;
    fn set_stamp(&mut self, ns: u64);
}

macro_rules! stamped_message {
    ($($ty:ty => $field:ident),+ $(,)?) => {
        // SAFETY: the wire messages are plain integers and floats (see ipc_types::messages).
        $(unsafe impl BenchPayload for $ty {
            fn stamp(&self) -> u64 { self.$field }
            fn set_stamp(&mut self, ns: u64) { self.$field = ns; }
        })+
    };
}

stamped_message!(
    FaultReport => detected_tick,
    VelocityCommand => tick,
    SharedMeasurement => tick,
    AgentStatus => tick,
    DesiredGraph => decided_tick,
    WorldTick => tick,
);

// SAFETY: bytes; the stamp is the first 8 bytes.
unsafe impl<const N: usize> BenchPayload for [u8; N] {
    fn stamp(&self) -> u64 {
        let mut b = [0u8; 8];
        b.copy_from_slice(&self[..8]);
        u64::from_le_bytes(b)
    }
    fn set_stamp(&mut self, ns: u64) {
        self[..8].copy_from_slice(&ns.to_le_bytes());
    }
}

/// Every payload of the sweep, smallest first: the real messages and fixed byte arrays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PayloadKind {
    FaultReport,
    VelocityCommand,
    Bytes64,
    Bytes256,
    SharedMeasurement,
    AgentStatus,
    Bytes1K,
    DesiredGraph,
    Bytes4K,
    Bytes16K,
    Bytes64K,
    WorldTick,
}

/// Calls `$body` with `$T` bound to the Rust type of payload `$kind`.
macro_rules! with_payload {
    ($kind:expr, $T:ident => $body:expr) => {
        match $kind {
            PayloadKind::FaultReport => { type $T = FaultReport; $body }
            PayloadKind::VelocityCommand => { type $T = VelocityCommand; $body }
            PayloadKind::Bytes64 => { type $T = [u8; 64]; $body }
            PayloadKind::Bytes256 => { type $T = [u8; 256]; $body }
            PayloadKind::SharedMeasurement => { type $T = SharedMeasurement; $body }
            PayloadKind::AgentStatus => { type $T = AgentStatus; $body }
            PayloadKind::Bytes1K => { type $T = [u8; 1024]; $body }
            PayloadKind::DesiredGraph => { type $T = DesiredGraph; $body }
            PayloadKind::Bytes4K => { type $T = [u8; 4096]; $body }
            PayloadKind::Bytes16K => { type $T = [u8; 16384]; $body }
            PayloadKind::Bytes64K => { type $T = [u8; 65536]; $body }
            PayloadKind::WorldTick => { type $T = WorldTick; $body }
        }
    };
}

impl PayloadKind {
    pub const ALL: [PayloadKind; 12] = [
        PayloadKind::FaultReport,
        PayloadKind::VelocityCommand,
        PayloadKind::Bytes64,
        PayloadKind::Bytes256,
        PayloadKind::SharedMeasurement,
        PayloadKind::AgentStatus,
        PayloadKind::Bytes1K,
        PayloadKind::DesiredGraph,
        PayloadKind::Bytes4K,
        PayloadKind::Bytes16K,
        PayloadKind::Bytes64K,
        PayloadKind::WorldTick,
    ];

    /// Name in tables, service names and the peer's command line.
    pub fn label(self) -> &'static str {
        match self {
            PayloadKind::FaultReport => "FaultReport",
            PayloadKind::VelocityCommand => "VelocityCommand",
            PayloadKind::Bytes64 => "u8x64",
            PayloadKind::Bytes256 => "u8x256",
            PayloadKind::SharedMeasurement => "SharedMeasurement",
            PayloadKind::AgentStatus => "AgentStatus",
            PayloadKind::Bytes1K => "u8x1024",
            PayloadKind::DesiredGraph => "DesiredGraph",
            PayloadKind::Bytes4K => "u8x4096",
            PayloadKind::Bytes16K => "u8x16384",
            PayloadKind::Bytes64K => "u8x65536",
            PayloadKind::WorldTick => "WorldTick",
        }
    }

    /// Bytes on the wire (`size_of` the type).
    pub fn size(self) -> usize {
        with_payload!(self, T => std::mem::size_of::<T>())
    }

    pub fn from_label(label: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.label() == label)
    }
}

/// The figures of one (transport, wait, payload) case, in nanoseconds.
#[derive(Debug, Clone)]
pub struct IpcRow {
    pub transport: Transport,
    pub wait: Wait,
    pub payload: PayloadKind,
    pub round_trip: Percentiles,
    pub one_way: Percentiles,
}

/// What `resmon bench ipc` produced.
#[derive(Debug, Clone)]
pub struct IpcReport {
    pub table: String,
    pub rows: Vec<IpcRow>,
    pub out_dir: PathBuf,
    /// Files written: ipc.csv, ipc_one_way.csv, ipc.png.
    pub files: Vec<PathBuf>,
}

/// Where the two processes run.
#[derive(Debug, Clone)]
struct Placement {
    allowed: Vec<usize>,
    bench_cpu: Option<usize>,
    peer_cpu: Option<usize>,
}

impl Placement {
    fn describe(&self) -> String {
        let pins = match (self.bench_cpu, self.peer_cpu) {
            (Some(a), Some(b)) if a == b => format!("bench process and peer both pinned to CPU {a}"),
            (Some(a), Some(b)) => format!("bench process pinned to CPU {a}, peer to CPU {b}"),
            _ => "not pinned".to_string(),
        };
        format!("placement: {pins} (allowed CPUs {}); scheduling {} (the peer inherits it)", sys::cpu_list(&self.allowed), sys::scheduling_policy())
    }
}

/// Everything a case needs.
struct Plan {
    prefix: String,
    iterations: usize,
    warmup: usize,
    peer_exe: PathBuf,
    peer_cpu: Option<usize>,
    socket_dir: PathBuf,
}

/// Runs every case and writes ipc.csv, ipc_one_way.csv and ipc.png.
pub fn run(args: &IpcBenchArgs) -> Result<IpcReport, BenchError> {
    let out_dir = super::output_dir(args.out.as_deref())?;
    let iterations = args.iterations.unwrap_or(if args.quick { QUICK_ITERATIONS } else { DEFAULT_ITERATIONS });
    if iterations == 0 {
        return Err(BenchError::Argument("--iterations must be at least 1".into()));
    }
    let peer_dir = super::binary_dir(args.bin_dir.as_deref(), PEER_BINARY)?;
    let allowed = sys::affinity().map_err(BenchError::io("sched_getaffinity"))?;
    if allowed.is_empty() {
        return Err(BenchError::Missing("sched_getaffinity reported no CPU".into()));
    }
    let placement = match (args.same_cpu, !args.no_pin && allowed.len() >= 2) {
        (true, _) => Placement { allowed: allowed.clone(), bench_cpu: Some(allowed[0]), peer_cpu: Some(allowed[0]) },
        (false, true) => Placement { allowed: allowed.clone(), bench_cpu: Some(allowed[0]), peer_cpu: Some(allowed[1]) },
        (false, false) => Placement { allowed: allowed.clone(), bench_cpu: None, peer_cpu: None },
    };
    let waits: &[Wait] = if args.same_cpu { &[Wait::Block] } else { &[Wait::Poll, Wait::Block] };
    let guard = PrefixGuard::new("ipc");
    let socket_dir = tempfile_dir(&guard.prefix)?;
    let plan = Plan { prefix: guard.prefix.clone(), iterations, warmup: (iterations / 10).max(100), peer_exe: peer_dir.join(PEER_BINARY), peer_cpu: placement.peer_cpu, socket_dir: socket_dir.clone() };

    let latency = args.cpu_latency.hold()?;
    let _restore = AffinityRestore(allowed.clone());
    if let Some(cpu) = placement.bench_cpu {
        sys::set_affinity(&[cpu]).map_err(BenchError::io(format!("cannot pin the benchmark to CPU {cpu}")))?;
    }
    let mut rows = Vec::new();
    let mut result = Ok(());
    'cases: for payload in PayloadKind::ALL {
        for (transport, wait, _) in CASES.into_iter().filter(|(_, w, _)| waits.contains(w)) {
            match measure_case(&plan, transport, wait, payload) {
                Ok(row) => rows.push(row),
                Err(e) => {
                    result = Err(e);
                    break 'cases;
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&socket_dir);
    result?;

    let files = vec![out_dir.join("ipc.csv"), out_dir.join("ipc_one_way.csv"), out_dir.join("ipc.png")];
    super::write_file(&files[0], &csv(&rows, |r| &r.round_trip))?;
    super::write_file(&files[1], &csv(&rows, |r| &r.one_way))?;
    ipc_latency(&files[2], &rows)?;
    let mut table = String::new();
    table.push_str(&format!("resmon bench ipc: {iterations} round trips per case after {} warm-up\n", plan.warmup));
    table.push_str(&super::machine_description());
    table.push('\n');
    table.push_str(&placement.describe());
    table.push('\n');
    table.push_str(&supervisor::cpu_latency::describe(latency.as_ref()));
    table.push_str("\n\n");
    table.push_str(&render_table(&rows));
    table.push_str(&format!("\nfiles: {}\n", files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", ")));
    Ok(IpcReport { table, rows, out_dir, files })
}

/// Restores the CPU affinity the process had before pinning.
struct AffinityRestore(Vec<usize>);

impl Drop for AffinityRestore {
    fn drop(&mut self) {
        let _ = sys::set_affinity(&self.0);
    }
}

fn tempfile_dir(prefix: &str) -> Result<PathBuf, BenchError> {
    let dir = std::env::temp_dir().join(format!("resmon-bench-{prefix}"));
    std::fs::create_dir_all(&dir).map_err(BenchError::io(format!("cannot create {}", dir.display())))?;
    Ok(dir)
}

/// The CSV of one latency (round trip or one way); `p50_over_floor` is the row's median over
/// the median of its wait mode's floor for the same payload (empty if that was not measured).
pub fn csv(rows: &[IpcRow], pick: impl Fn(&IpcRow) -> &Percentiles) -> String {
    let mut s = String::from("transport,wait,payload_bytes,p50_ns,p90_ns,p99_ns,p999_ns,max_ns,p50_over_floor\n");
    for r in rows {
        let p = pick(r);
        let over = find(rows, Transport::floor_of(r.wait), r.wait, r.payload).map(|f| format!("{:.3}", p.p50 / pick(f).p50)).unwrap_or_default();
        s.push_str(&format!("{},{},{},{:.0},{:.0},{:.0},{:.0},{:.0},{over}\n", r.transport.name(), r.wait.name(), r.payload.size(), p.p50, p.p90, p.p99, p.p999, p.max));
    }
    s
}

fn find(rows: &[IpcRow], t: Transport, w: Wait, p: PayloadKind) -> Option<&IpcRow> {
    rows.iter().find(|r| r.transport == t && r.wait == w && r.payload == p)
}

/// A transport's median round trip divided by the floor's of the same wait mode and payload
/// (poll: `shm_floor`, block: `wake_floor`).
pub fn floor_ratio(rows: &[IpcRow], transport: Transport, wait: Wait, payload: PayloadKind) -> Option<f64> {
    let row = find(rows, transport, wait, payload)?;
    let floor = find(rows, Transport::floor_of(wait), wait, payload)?;
    Some(row.round_trip.p50 / floor.round_trip.p50)
}

/// Largest payload the busy-polling target applies to.
pub const POLL_TARGET_MAX_BYTES: usize = 1024;
/// Targets: iceoryx2 busy-polling within this multiple of `shm_floor` (payloads up to
/// [`POLL_TARGET_MAX_BYTES`]), blocking within this multiple of `wake_floor` (every payload).
pub const POLL_TARGET_RATIO: f64 = 2.5;
pub const BLOCK_TARGET_RATIO: f64 = 1.3;

fn render_table(rows: &[IpcRow]) -> String {
    let mut out = String::from("Round trip (RTT) and one way, per case:\n");
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.transport.name().into(),
                r.wait.name().into(),
                r.payload.label().into(),
                r.payload.size().to_string(),
                human_ns(r.one_way.p50),
                human_ns(r.round_trip.p50),
                human_ns(r.round_trip.p90),
                human_ns(r.round_trip.p99),
                human_ns(r.round_trip.p999),
                human_ns(r.round_trip.max),
            ]
        })
        .collect();
    out.push_str(&text_table(&["transport", "wait", "payload", "bytes", "1-way p50", "RTT p50", "RTT p90", "RTT p99", "RTT p99.9", "RTT max"], &body));
    out.push_str("\nMedian round trip against the machine's floors (× = iceoryx2 ÷ floor of the same wait mode):\n");
    let med = |t, w, p| find(rows, t, w, p).map(|r| human_ns(r.round_trip.p50)).unwrap_or_else(|| "-".into());
    let times = |v: Option<f64>| v.map(|x| format!("{x:.2}×")).unwrap_or_else(|| "-".into());
    let body: Vec<Vec<String>> = PayloadKind::ALL
        .iter()
        .map(|&p| {
            vec![
                p.label().into(),
                human_bytes(p.size() as f64),
                med(Transport::ShmFloor, Wait::Poll, p),
                med(Transport::Iceoryx2, Wait::Poll, p),
                times(floor_ratio(rows, Transport::Iceoryx2, Wait::Poll, p)),
                med(Transport::Uds, Wait::Poll, p),
                med(Transport::WakeFloor, Wait::Block, p),
                med(Transport::Iceoryx2, Wait::Block, p),
                times(floor_ratio(rows, Transport::Iceoryx2, Wait::Block, p)),
                med(Transport::Uds, Wait::Block, p),
            ]
        })
        .collect();
    out.push_str(&text_table(&["payload", "size", "shm floor", "ice poll", "poll ×", "uds poll", "wake floor", "ice block", "block ×", "uds block"], &body));
    // The worst ratio over the payloads a target covers.
    let worst = |wait, max_bytes: usize| {
        PayloadKind::ALL
            .iter()
            .filter(|p| p.size() <= max_bytes)
            .filter_map(|&p| floor_ratio(rows, Transport::Iceoryx2, wait, p).map(|x| (x, p)))
            .max_by(|a, b| a.0.total_cmp(&b.0))
    };
    let verdict = |v: Option<(f64, PayloadKind)>, target: f64| match v {
        Some((x, p)) => format!("worst {x:.2}× ({}): {}", p.label(), if x <= target { "met" } else { "NOT met" }),
        None => "-".into(),
    };
    out.push_str(&format!(
        "\ntargets: iceoryx2 poll ≤ {POLL_TARGET_RATIO}× shm floor at ≤ {} — {}; iceoryx2 block ≤ {BLOCK_TARGET_RATIO}× wake floor — {}\n",
        human_bytes(POLL_TARGET_MAX_BYTES as f64),
        verdict(worst(Wait::Poll, POLL_TARGET_MAX_BYTES), POLL_TARGET_RATIO),
        verdict(worst(Wait::Block, usize::MAX), BLOCK_TARGET_RATIO)
    ));
    out
}

// ---------------------------------------------------------------------------------------------
// The two ends of one case.

/// One end of a ping-pong channel.
trait Exchange<T> {
    fn send(&mut self, msg: &T) -> Result<(), BenchError>;
    /// The next message's stamp, or `None` if nothing arrived before `deadline`.
    fn receive(&mut self, deadline: Instant) -> Result<Option<u64>, BenchError>;
}

fn measure_case(plan: &Plan, transport: Transport, wait: Wait, payload: PayloadKind) -> Result<IpcRow, BenchError> {
    let (round_trip, one_way) = with_payload!(payload, T => match transport {
        Transport::Iceoryx2 => {
            let end = IceoryxEnd::<T>::open(&plan.prefix, payload, wait, Side::Bench)?;
            let mut attached = end.attach()?;
            let peer = PeerProcess::spawn(plan, transport, wait, payload, None)?;
            ping_pong::<T, _>(&mut attached, plan, peer)?
        }
        Transport::Uds => {
            let path = plan.socket_dir.join(format!("{}-{}.sock", payload.label(), wait.name()));
            let _ = std::fs::remove_file(&path);
            let listener = UnixListener::bind(&path).map_err(BenchError::io(format!("cannot bind {}", path.display())))?;
            let mut peer = PeerProcess::spawn(plan, transport, wait, payload, Some(PeerChannel::Socket(&path)))?;
            let stream = accept_before(&listener, Instant::now() + PEER_START_TIMEOUT, &mut peer)?;
            let _ = std::fs::remove_file(&path);
            let mut end = SocketEnd::<T>::new(stream, wait)?;
            ping_pong::<T, _>(&mut end, plan, peer)?
        }
        Transport::ShmFloor | Transport::WakeFloor => {
            let region = FloorRegion::create(std::mem::size_of::<T>()).map_err(BenchError::io("floor region"))?;
            let peer = PeerProcess::spawn(plan, transport, wait, payload, Some(PeerChannel::Floor(region.raw_fd())))?;
            let mut end = FloorEnd::<T>::new(region, Side::Bench, transport);
            ping_pong::<T, _>(&mut end, plan, peer)?
        }
    });
    let stats = |v: &[u64], what: &str| Percentiles::of_u64(v).ok_or_else(|| BenchError::Peer(format!("{} {} {}: no {what} samples", transport.name(), wait.name(), payload.label())));
    Ok(IpcRow { transport, wait, payload, round_trip: stats(&round_trip, "round-trip")?, one_way: stats(&one_way, "one-way")? })
}

/// Warm-up and measured round trips; returns (round trip, one way) in ns. Stops the peer.
fn ping_pong<T: BenchPayload, E: Exchange<T>>(end: &mut E, plan: &Plan, mut peer: PeerProcess) -> Result<(Vec<u64>, Vec<u64>), BenchError> {
    let mut msg = zeroed_box::<T>();
    // First contact: an iceoryx2 sample sent before the peer subscribed is lost, so retry.
    let started = Instant::now();
    loop {
        msg.set_stamp(0);
        end.send(&msg)?;
        if end.receive(Instant::now() + Duration::from_millis(20))?.is_some() {
            break;
        }
        peer.check_alive()?;
        if started.elapsed() > PEER_START_TIMEOUT {
            return Err(peer.failure("did not answer its first message"));
        }
    }
    let total = plan.warmup + plan.iterations;
    let mut round_trip = Vec::with_capacity(plan.iterations);
    let mut one_way = Vec::with_capacity(plan.iterations);
    for i in 0..total {
        msg.set_stamp(i as u64 + 1);
        let deadline = Instant::now() + ECHO_TIMEOUT;
        let t0 = sys::now_ns();
        end.send(&msg)?;
        let t1 = loop {
            match end.receive(deadline)? {
                // An echo stamped before t0 answers an earlier first-contact message.
                Some(stamp) if stamp >= t0 => break stamp,
                Some(_) => continue,
                None => return Err(peer.failure(&format!("no echo within {ECHO_TIMEOUT:?} at round trip {i}"))),
            }
        };
        let t2 = sys::now_ns();
        if i >= plan.warmup {
            round_trip.push(t2 - t0);
            one_way.push(t1 - t0);
        }
    }
    msg.set_stamp(STOP_STAMP);
    end.send(&msg)?;
    peer.finish();
    Ok((round_trip, one_way))
}

/// A zeroed payload on the heap (WorldTick is ~68 KiB).
fn zeroed_box<T: BenchPayload>() -> Box<T> {
    // SAFETY: BenchPayload guarantees that all-zero bytes are a valid T.
    unsafe { Box::<T>::new_zeroed().assume_init() }
}

fn bytes_of<T: BenchPayload>(v: &T) -> &[u8] {
    // SAFETY: a BenchPayload is plain data; its buffers are created zeroed (padding included)
    // and only written field-wise or byte-wise, so every byte is initialised.
    unsafe { std::slice::from_raw_parts(v as *const T as *const u8, std::mem::size_of::<T>()) }
}

fn bytes_of_mut<T: BenchPayload>(v: &mut T) -> &mut [u8] {
    // SAFETY: every bit pattern is a valid T (BenchPayload), so any bytes may be written.
    unsafe { std::slice::from_raw_parts_mut(v as *mut T as *mut u8, std::mem::size_of::<T>()) }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Bench,
    Peer,
}

fn iceoryx_error<E: Debug>(operation: &'static str) -> impl FnOnce(E) -> BenchError {
    move |e| BenchError::Peer(format!("iceoryx2 {operation} failed: {e:?}"))
}

/// QoS of the benchmark services: one publisher and one subscriber each, the runtime's queue
/// depth and overflow policy.
const BENCH_QOS: PubSubQos = PubSubQos {
    max_publishers: 2,
    max_subscribers: 2,
    max_nodes: 4,
    history_size: 0,
    subscriber_max_buffer_size: 4,
    subscriber_max_borrowed_samples: 2,
    enable_safe_overflow: true,
};
const BENCH_EVENT_QOS: EventQos = EventQos { max_notifiers: 2, max_listeners: 2, max_nodes: 4, event_id_max_value: ipc_types::services::EVENT_ID_MAX_VALUE };

/// An iceoryx2 end: publisher + notifier towards the other side, subscriber + listener from it.
struct IceoryxEnd<T: BenchPayload> {
    wait: Wait,
    publisher: Publisher<ipc::Service, T, ()>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
    waitset: WaitSet<ipc::Service>,
    // Port factories and the node must outlive the ports.
    _services: (runtime::PubSubService<T>, runtime::PubSubService<T>, runtime::EventService, runtime::EventService),
    _node: Node<ipc::Service>,
}

impl<T: BenchPayload> IceoryxEnd<T> {
    fn open(prefix: &str, payload: PayloadKind, wait: Wait, side: Side) -> Result<Self, BenchError> {
        let config = iceoryx2_config(prefix, 1)?;
        let node = create_node(&config, if side == Side::Bench { "bench" } else { "bench-peer" })?;
        let name = |dir: &str| -> Result<ServiceName, BenchError> {
            let text = format!("resmon/{prefix}/bench/{}/{}/{dir}", payload.label(), wait.name());
            ServiceName::new(&text).map_err(|e| BenchError::Peer(format!("service name {text:?}: {e:?}")))
        };
        let (out_dir, in_dir) = if side == Side::Bench { ("ping", "pong") } else { ("pong", "ping") };
        let out_service = open_publish_subscribe::<T>(&node, &name(out_dir)?, &BENCH_QOS)?;
        let in_service = open_publish_subscribe::<T>(&node, &name(in_dir)?, &BENCH_QOS)?;
        let out_event = open_event(&node, &name(&format!("{out_dir}/event"))?, &BENCH_EVENT_QOS)?;
        let in_event = open_event(&node, &name(&format!("{in_dir}/event"))?, &BENCH_EVENT_QOS)?;
        let publisher = out_service.publisher_builder().create().map_err(iceoryx_error("create publisher"))?;
        let subscriber = in_service.subscriber_builder().create().map_err(iceoryx_error("create subscriber"))?;
        let notifier = out_event.notifier_builder().create().map_err(iceoryx_error("create notifier"))?;
        let listener = in_event.listener_builder().create().map_err(iceoryx_error("create listener"))?;
        let waitset = WaitSetBuilder::new().create::<ipc::Service>().map_err(iceoryx_error("create waitset"))?;
        Ok(Self { wait, publisher, subscriber, notifier, listener, waitset, _services: (out_service, in_service, out_event, in_event), _node: node })
    }

    /// Publishes a copy of `msg` with `stamp` (and notifies in block mode), as `Outbox::send` does.
    fn publish(&self, msg: &T, stamp: Option<u64>) -> Result<(), BenchError> {
        let mut sample = self.publisher.loan_uninit().map_err(iceoryx_error("loan"))?;
        sample.payload_mut().write(*msg);
        // SAFETY: written on the line above.
        let mut sample = unsafe { sample.assume_init() };
        if let Some(s) = stamp {
            sample.payload_mut().set_stamp(s);
        }
        sample.send().map_err(iceoryx_error("send"))?;
        if self.wait == Wait::Block {
            self.notifier.notify().map_err(iceoryx_error("notify"))?;
        }
        Ok(())
    }

    /// Attaches the listener to the WaitSet once (block mode), as the runtime does at start-up.
    fn attach(&self) -> Result<AttachedEnd<'_, T>, BenchError> {
        let waiter = match self.wait {
            Wait::Poll => None,
            Wait::Block => Some(Waiter::new(&self.waitset, &[&self.listener])?),
        };
        Ok(AttachedEnd { end: self, waiter })
    }
}

/// An [`IceoryxEnd`] with its listener attached (block mode).
struct AttachedEnd<'a, T: BenchPayload> {
    end: &'a IceoryxEnd<T>,
    waiter: Option<Waiter<'a>>,
}

impl<T: BenchPayload> AttachedEnd<'_, T> {
    /// Waits for the next sample and hands it to `on_sample`.
    fn next<R>(&self, deadline: Instant, mut on_sample: impl FnMut(&T) -> R) -> Result<Option<R>, BenchError> {
        let end = self.end;
        match &self.waiter {
            None => {
                let mut spins = 0u32;
                loop {
                    if let Some(s) = end.subscriber.receive().map_err(iceoryx_error("receive"))? {
                        return Ok(Some(on_sample(s.payload())));
                    }
                    spins += 1;
                    if spins % SPINS_PER_CLOCK_CHECK == 0 && Instant::now() >= deadline {
                        return Ok(None);
                    }
                    std::hint::spin_loop();
                }
            }
            Some(waiter) => {
                let mut out = None;
                let mut failure = None;
                let end = waiter.wait_until(deadline, || {
                    match end.subscriber.receive() {
                        Ok(Some(s)) => {
                            out = Some(on_sample(s.payload()));
                            true
                        }
                        Ok(None) => false,
                        Err(e) => {
                            failure = Some(format!("{e:?}"));
                            true
                        }
                    }
                })?;
                if let Some(f) = failure {
                    return Err(BenchError::Peer(format!("iceoryx2 receive failed: {f}")));
                }
                if end == WaitEnd::Terminate {
                    return Err(BenchError::Peer("interrupted by a signal".into()));
                }
                Ok(out)
            }
        }
    }
}

impl<T: BenchPayload> Exchange<T> for AttachedEnd<'_, T> {
    fn send(&mut self, msg: &T) -> Result<(), BenchError> {
        self.end.publish(msg, None)
    }

    fn receive(&mut self, deadline: Instant) -> Result<Option<u64>, BenchError> {
        // The bench side reads the stamp in place (zero-copy); the socket side must copy.
        self.next(deadline, |m| m.stamp())
    }
}

/// One side of a floor ping-pong: writes its direction's payload and sequence, reads the other's.
struct FloorEnd<T: BenchPayload> {
    region: FloorRegion,
    side: Side,
    block: bool,
    /// Last sequence released on our direction / seen on the other.
    sent: u32,
    seen: u32,
    _payload: std::marker::PhantomData<T>,
}

impl<T: BenchPayload> FloorEnd<T> {
    fn new(region: FloorRegion, side: Side, transport: Transport) -> Self {
        Self { region, side, block: transport == Transport::WakeFloor, sent: 0, seen: 0, _payload: std::marker::PhantomData }
    }

    fn directions(&self) -> (Direction, Direction) {
        match self.side {
            Side::Bench => (Direction::Ping, Direction::Pong),
            Side::Peer => (Direction::Pong, Direction::Ping),
        }
    }
}

impl<T: BenchPayload> Exchange<T> for FloorEnd<T> {
    fn send(&mut self, msg: &T) -> Result<(), BenchError> {
        let (out, _) = self.directions();
        // SAFETY: our direction's payload is ours to write (the peer has echoed the last one).
        unsafe { std::ptr::copy_nonoverlapping(msg as *const T, self.region.payload_ptr(out) as *mut T, 1) };
        self.sent = self.sent.wrapping_add(1);
        self.region.release(out, self.sent, self.block);
        Ok(())
    }

    fn receive(&mut self, deadline: Instant) -> Result<Option<u64>, BenchError> {
        let (_, incoming) = self.directions();
        let Some(seq) = self.region.acquire(incoming, self.seen, self.block, deadline) else { return Ok(None) };
        self.seen = seq;
        // Read in place, as the iceoryx2 end reads its sample. SAFETY: the peer finished the
        // payload before releasing `seq`.
        Ok(Some(unsafe { &*(self.region.payload_ptr(incoming) as *const T) }.stamp()))
    }
}

/// A Unix stream socket end: whole payloads, written and read as bytes.
struct SocketEnd<T: BenchPayload> {
    stream: UnixStream,
    wait: Wait,
    buffer: Box<T>,
}

impl<T: BenchPayload> SocketEnd<T> {
    fn new(stream: UnixStream, wait: Wait) -> Result<Self, BenchError> {
        stream.set_nonblocking(wait == Wait::Poll).map_err(BenchError::io("socket set_nonblocking"))?;
        if wait == Wait::Block {
            stream.set_read_timeout(Some(ECHO_TIMEOUT)).map_err(BenchError::io("socket set_read_timeout"))?;
        }
        Ok(Self { stream, wait, buffer: zeroed_box::<T>() })
    }

    fn write_message(&mut self, msg: &T) -> Result<(), BenchError> {
        let mut bytes = bytes_of(msg);
        while !bytes.is_empty() {
            match self.stream.write(bytes) {
                Ok(0) => return Err(BenchError::Peer("socket closed while writing".into())),
                Ok(n) => bytes = &bytes[n..],
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock || e.kind() == std::io::ErrorKind::Interrupted => std::hint::spin_loop(),
                Err(e) => return Err(BenchError::Io { what: "socket write".into(), source: e }),
            }
        }
        Ok(())
    }

    /// Reads one whole message into the buffer; `Ok(false)` on a clean end of stream before it.
    fn read_message(&mut self, deadline: Instant) -> Result<Option<bool>, BenchError> {
        let size = std::mem::size_of::<T>();
        let mut filled = 0;
        let mut spins = 0u32;
        while filled < size {
            let buf = &mut bytes_of_mut(&mut *self.buffer)[filled..];
            match self.stream.read(buf) {
                Ok(0) if filled == 0 => return Ok(Some(false)),
                Ok(0) => return Err(BenchError::Peer("socket closed in the middle of a message".into())),
                Ok(n) => filled += n,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock || e.kind() == std::io::ErrorKind::TimedOut => {
                    if self.wait == Wait::Block {
                        return Ok(None); // the read timeout passed
                    }
                    spins += 1;
                    if spins % SPINS_PER_CLOCK_CHECK == 0 && Instant::now() >= deadline {
                        return Ok(None);
                    }
                    std::hint::spin_loop();
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(BenchError::Io { what: "socket read".into(), source: e }),
            }
        }
        Ok(Some(true))
    }
}

impl<T: BenchPayload> Exchange<T> for SocketEnd<T> {
    fn send(&mut self, msg: &T) -> Result<(), BenchError> {
        self.write_message(msg)
    }

    fn receive(&mut self, deadline: Instant) -> Result<Option<u64>, BenchError> {
        match self.read_message(deadline)? {
            Some(true) => Ok(Some(self.buffer.stamp())),
            Some(false) => Err(BenchError::Peer("the peer closed the socket".into())),
            None => Ok(None),
        }
    }
}

fn accept_before(listener: &UnixListener, deadline: Instant, peer: &mut PeerProcess) -> Result<UnixStream, BenchError> {
    listener.set_nonblocking(true).map_err(BenchError::io("socket set_nonblocking"))?;
    loop {
        match listener.accept() {
            Ok((stream, _)) => return Ok(stream),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                peer.check_alive()?;
                if Instant::now() >= deadline {
                    return Err(peer.failure("did not connect to the socket"));
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(BenchError::Io { what: "socket accept".into(), source: e }),
        }
    }
}

/// How the peer reaches the benchmark process besides iceoryx2.
enum PeerChannel<'a> {
    Socket(&'a Path),
    /// The inherited fd of a floor's shared region.
    Floor(std::os::fd::RawFd),
}

/// The peer child: killed (and reaped) on drop unless it exited.
struct PeerProcess {
    child: Option<Child>,
    what: String,
}

impl PeerProcess {
    fn spawn(plan: &Plan, transport: Transport, wait: Wait, payload: PayloadKind, channel: Option<PeerChannel>) -> Result<Self, BenchError> {
        let mut cmd = Command::new(&plan.peer_exe);
        cmd.args(["--prefix", &plan.prefix, "--transport", transport.name(), "--wait", wait.name(), "--payload", payload.label()]);
        match channel {
            Some(PeerChannel::Socket(s)) => {
                cmd.arg("--socket").arg(s);
            }
            Some(PeerChannel::Floor(fd)) => {
                cmd.args(["--floor-fd", &fd.to_string()]);
            }
            None => {}
        }
        if let Some(cpu) = plan.peer_cpu {
            cmd.args(["--cpu", &cpu.to_string()]);
        }
        cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::piped());
        let child = cmd.spawn().map_err(BenchError::io(format!("cannot start {}", plan.peer_exe.display())))?;
        Ok(Self { child: Some(child), what: format!("{} {} {}", transport.name(), wait.name(), payload.label()) })
    }

    fn check_alive(&mut self) -> Result<(), BenchError> {
        let exited = self.child.as_mut().and_then(|c| c.try_wait().ok().flatten());
        match exited {
            Some(status) => Err(self.failure(&format!("exited early ({status})"))),
            None => Ok(()),
        }
    }

    /// An error naming the case, with the peer's stderr.
    fn failure(&mut self, what: &str) -> BenchError {
        let mut stderr = String::new();
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
            if let Some(mut e) = c.stderr.take() {
                let _ = e.read_to_string(&mut stderr);
            }
        }
        BenchError::Peer(format!("peer ({}) {what}{}", self.what, if stderr.trim().is_empty() { String::new() } else { format!(": {}", stderr.trim()) }))
    }

    /// Waits briefly for the peer's clean exit after the stop message, then kills it.
    fn finish(&mut self) {
        if let Some(mut c) = self.child.take() {
            let deadline = Instant::now() + Duration::from_secs(2);
            while Instant::now() < deadline {
                if let Ok(Some(_)) = c.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for PeerProcess {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The peer process.

/// Command line of `resmon_bench_peer` (started by `resmon bench ipc`, not by users).
#[derive(Debug, Clone, clap::Parser)]
#[command(name = "resmon_bench_peer", about = "The echoing peer of `resmon bench ipc` (started by it)")]
pub struct PeerArgs {
    /// iceoryx2 prefix of the benchmark run.
    #[arg(long)]
    pub prefix: String,
    #[arg(long, value_enum)]
    pub transport: Transport,
    #[arg(long, value_enum)]
    pub wait: Wait,
    /// Payload label (FaultReport, u8x1024, WorldTick, …).
    #[arg(long)]
    pub payload: String,
    /// Unix socket to connect to (transport uds).
    #[arg(long)]
    pub socket: Option<PathBuf>,
    /// Inherited fd of the shared region (transports shm_floor and wake_floor).
    #[arg(long)]
    pub floor_fd: Option<i32>,
    /// Pin to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
}

/// Echoes every message back, stamped with its receive time, until the stop message, the end
/// of the socket stream, or the parent's death (PR_SET_PDEATHSIG).
pub fn run_peer(args: &PeerArgs) -> Result<(), BenchError> {
    // SAFETY: prctl(PR_SET_PDEATHSIG) only sets a flag of the calling process.
    unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) };
    if let Some(cpu) = args.cpu {
        sys::set_affinity(&[cpu]).map_err(BenchError::io(format!("cannot pin the peer to CPU {cpu}")))?;
    }
    ipc_types::validate_run_prefix(&args.prefix)?;
    let payload = PayloadKind::from_label(&args.payload).ok_or_else(|| {
        BenchError::Argument(format!("unknown payload {:?}; one of {}", args.payload, PayloadKind::ALL.map(|k| k.label()).join(", ")))
    })?;
    with_payload!(payload, T => match args.transport {
        Transport::Iceoryx2 => echo_iceoryx2::<T>(args, payload),
        Transport::Uds => echo_socket::<T>(args),
        Transport::ShmFloor | Transport::WakeFloor => echo_floor::<T>(args),
    })
}

fn echo_floor<T: BenchPayload>(args: &PeerArgs) -> Result<(), BenchError> {
    let fd = args.floor_fd.ok_or_else(|| BenchError::Argument("--floor-fd is required with the floor transports".into()))?;
    // SAFETY: the benchmark process made this memfd for T and passed its number; nothing else
    // in this process uses it.
    let region = unsafe { FloorRegion::inherit(fd, std::mem::size_of::<T>()) }.map_err(BenchError::io(format!("floor region fd {fd}")))?;
    let mut end = FloorEnd::<T>::new(region, Side::Peer, args.transport);
    loop {
        // A long deadline: the parent's death ends this process (PDEATHSIG).
        let Some(seq) = end.region.acquire(Direction::Ping, end.seen, end.block, Instant::now() + Duration::from_secs(3600)) else { continue };
        let t1 = sys::now_ns();
        end.seen = seq;
        // SAFETY: the ping payload is a T the other side finished writing before it released
        // `seq`, and it writes no more until this echo arrives.
        let msg: &T = unsafe { &*(end.region.payload_ptr(Direction::Ping) as *const T) };
        if msg.stamp() == STOP_STAMP {
            return Ok(());
        }
        // Copies the whole payload, as the iceoryx2 peer copies the sample it echoes.
        let out = end.region.payload_ptr(Direction::Pong) as *mut T;
        // SAFETY: the pong payload is ours to write until we release it; the two do not overlap.
        unsafe {
            std::ptr::copy_nonoverlapping(msg as *const T, out, 1);
            (*out).set_stamp(t1);
        }
        end.sent = end.sent.wrapping_add(1);
        end.region.release(Direction::Pong, end.sent, end.block);
    }
}

fn echo_iceoryx2<T: BenchPayload>(args: &PeerArgs, payload: PayloadKind) -> Result<(), BenchError> {
    let end = IceoryxEnd::<T>::open(&args.prefix, payload, args.wait, Side::Peer)?;
    let attached = end.attach()?;
    loop {
        // A long deadline: the parent's death ends this process (PDEATHSIG).
        let echoed = attached.next(Instant::now() + Duration::from_secs(3600), |m| {
            let t1 = sys::now_ns();
            if m.stamp() == STOP_STAMP {
                return Ok(false);
            }
            end.publish(m, Some(t1)).map(|_| true)
        })?;
        match echoed {
            Some(Ok(true)) | None => {}
            Some(Ok(false)) => return Ok(()),
            Some(Err(e)) => return Err(e),
        }
    }
}

fn echo_socket<T: BenchPayload>(args: &PeerArgs) -> Result<(), BenchError> {
    let path = args.socket.as_ref().ok_or_else(|| BenchError::Argument("--socket is required with --transport uds".into()))?;
    let deadline = Instant::now() + PEER_START_TIMEOUT;
    let stream = loop {
        match UnixStream::connect(path) {
            Ok(s) => break s,
            Err(e) if Instant::now() < deadline => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(BenchError::Io { what: format!("cannot connect to {}", path.display()), source: e }),
        }
    };
    let mut end = SocketEnd::<T>::new(stream, args.wait)?;
    // Blocking reads wait for the parent indefinitely (its death closes the socket).
    end.stream.set_read_timeout(None).map_err(BenchError::io("socket set_read_timeout"))?;
    loop {
        match end.read_message(Instant::now() + Duration::from_secs(3600))? {
            Some(false) => return Ok(()),
            None => continue,
            Some(true) => {}
        }
        let t1 = sys::now_ns();
        if end.buffer.stamp() == STOP_STAMP {
            return Ok(());
        }
        end.buffer.set_stamp(t1);
        let msg = std::mem::replace(&mut end.buffer, zeroed_box::<T>());
        end.write_message(&msg)?;
        end.buffer = msg;
    }
}

/// Every case measured for each payload, in this order (each floor next to what it bounds), and
/// its colour in the plot.
const CASES: [(Transport, Wait, RGBColor); 6] = [
    (Transport::ShmFloor, Wait::Poll, RGBColor(0, 0, 0)),
    (Transport::Iceoryx2, Wait::Poll, RGBColor(0, 114, 178)),
    (Transport::Uds, Wait::Poll, RGBColor(213, 94, 0)),
    (Transport::WakeFloor, Wait::Block, RGBColor(128, 128, 128)),
    (Transport::Iceoryx2, Wait::Block, RGBColor(86, 180, 233)),
    (Transport::Uds, Wait::Block, RGBColor(230, 159, 0)),
];

/// Two panels (median and 99th percentile round trip) over payload size, log-log.
fn ipc_latency(path: &Path, rows: &[IpcRow]) -> Result<(), BenchError> {
    register_fonts();
    let err = plot_error(path);
    let root = BitMapBackend::new(path, (1400, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(format!("{e:?}")))?;
    let panels = root.split_evenly((1, 2));
    let (x0, x1) = log_bounds(rows.iter().map(|r| r.payload.size() as f64));
    let (y0, y1) = log_bounds(rows.iter().flat_map(|r| [r.round_trip.p50, r.round_trip.p99]));
    let picks: [(&str, fn(&IpcRow) -> f64); 2] = [("median round trip", |r| r.round_trip.p50), ("99th percentile round trip", |r| r.round_trip.p99)];
    for (panel, (title, pick)) in panels.iter().zip(picks) {
        let mut chart = ChartBuilder::on(panel)
            .caption(title, (FONT, 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(|e| err(format!("{e:?}")))?;
        chart
            .configure_mesh()
            .x_desc("payload (bytes)")
            .y_desc("latency (ns)")
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .draw()
            .map_err(|e| err(format!("{e:?}")))?;
        for (t, w, color) in CASES {
            let mut points: Vec<(f64, f64)> = rows.iter().filter(|r| r.transport == t && r.wait == w).map(|r| (r.payload.size() as f64, pick(r))).collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))
                .map_err(|e| err(format!("{e:?}")))?
                .label(format!("{} {}", t.name(), w.name()))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, color.filled()))).map_err(|e| err(format!("{e:?}")))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(format!("{e:?}")))?;
    }
    root.present().map_err(|e| err(format!("{e:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_sizes_cover_the_real_messages_in_ascending_order() {
        let sizes: Vec<usize> = PayloadKind::ALL.iter().map(|k| k.size()).collect();
        assert!(sizes.windows(2).all(|w| w[0] < w[1]), "{sizes:?}");
        assert_eq!(PayloadKind::SharedMeasurement.size(), std::mem::size_of::<SharedMeasurement>());
        assert!(PayloadKind::WorldTick.size() > 64 * 1024);
        for k in PayloadKind::ALL {
            assert_eq!(PayloadKind::from_label(k.label()), Some(k));
        }
        assert_eq!(PayloadKind::from_label("nope"), None);
    }

    #[test]
    fn stamps_round_trip_through_every_payload() {
        for k in PayloadKind::ALL {
            with_payload!(k, T => {
                let mut m = zeroed_box::<T>();
                assert_eq!(m.stamp(), 0);
                m.set_stamp(0x1234_5678_9abc_def0);
                assert_eq!(m.stamp(), 0x1234_5678_9abc_def0, "{}", k.label());
                // The stamp survives the trip through bytes, as on the socket.
                let mut back = zeroed_box::<T>();
                bytes_of_mut(&mut *back).copy_from_slice(bytes_of(&*m));
                assert_eq!(back.stamp(), m.stamp());
            });
        }
    }

    #[test]
    fn every_payload_is_aligned_in_the_floor_region() {
        for k in PayloadKind::ALL {
            with_payload!(k, T => {
                assert_eq!(crate::floor::PAYLOAD_OFFSET % std::mem::align_of::<T>(), 0, "{}", k.label());
                let region = FloorRegion::create(std::mem::size_of::<T>()).expect("a floor region");
                for d in [Direction::Ping, Direction::Pong] {
                    assert!(region.payload_ptr(d).cast::<T>().is_aligned(), "{} {d:?}", k.label());
                }
            });
        }
    }

    #[test]
    fn csv_has_the_documented_header_and_one_line_per_case() {
        let p = Percentiles::of(&[1.0, 2.0, 3.0]).unwrap();
        let row = |transport, wait, p50| IpcRow { transport, wait, payload: PayloadKind::Bytes1K, round_trip: Percentiles { p50, ..p }, one_way: p };
        let rows = vec![
            row(Transport::ShmFloor, Wait::Poll, 1.0),
            row(Transport::Iceoryx2, Wait::Poll, 2.0),
            row(Transport::Uds, Wait::Poll, 20.0),
            row(Transport::Iceoryx2, Wait::Block, 30.0),
        ];
        let text = csv(&rows, |r| &r.round_trip);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "transport,wait,payload_bytes,p50_ns,p90_ns,p99_ns,p999_ns,max_ns,p50_over_floor");
        assert_eq!(lines[1], "shm_floor,poll,1024,1,3,3,3,3,1.000");
        assert_eq!(lines[2], "iceoryx2,poll,1024,2,3,3,3,3,2.000");
        // No wake floor measured: the ratio is left empty.
        assert_eq!(lines[4], "iceoryx2,block,1024,30,3,3,3,3,");
        assert_eq!(lines.len(), 5);
        assert_eq!(floor_ratio(&rows, Transport::Uds, Wait::Poll, PayloadKind::Bytes1K), Some(20.0));
        assert_eq!(floor_ratio(&rows, Transport::Iceoryx2, Wait::Block, PayloadKind::Bytes1K), None);
    }

    #[test]
    fn floor_transports_have_the_documented_names() {
        use clap::ValueEnum;
        for (t, w, _) in CASES {
            assert_eq!(Transport::from_str(t.name(), false), Ok(t));
            assert_eq!(Transport::floor_of(w).name(), if w == Wait::Poll { "shm_floor" } else { "wake_floor" });
        }
    }
}
