//! `recorder`: the process that writes every topic of a run to `RUN_DIR/run.mcap` (see the
//! crate documentation). A thin shell: subscribe to every channel, validate, copy into a bounded
//! queue; a lower-priority thread encodes and writes. It exits after the world's final tick, or on
//! SIGTERM/SIGINT, always finishing the file (summary section and footer).

use clap::Parser;
use crossbeam::channel::{Receiver, Sender, TrySendError};
use iceoryx2::prelude::*;
use runtime::records::{agent_process, data_path, own_resource_usage, ProcessStats, BASE_STATION_PROCESS, RECORDER_PROCESS, WORLD_PROCESS};
use runtime::shell::{CommonArgs, ProcessShell, init_logging};
use runtime::wait::{STARTUP_REPEAT, WaitEnd, WaitPace};
use ipc_types::{AgentStatus, BaseDecision, Channel, DesiredGraph, FaultAck, FaultReport, RecorderProgress, SharedMeasurement, VelocityCommand, WorldTick, WorldTruth};
use runtime::{Inbox, InboxStats, Outbox, SenderInboxes};
use recorder::gaps::StreamGaps;
use recorder::json::*;
use recorder::schema::topic;
use recorder::{Captured, Payload, RECORDER_METADATA, RECORDING_FILE, RUN_METADATA, RecordingWriter, STATS_METADATA};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tracing::{error, info, warn};

#[derive(Debug, Parser)]
#[command(name = "recorder", about = "The resmon recorder: every topic of a run into RUN_DIR/run.mcap")]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// After the final tick: how long to wait for the other processes' stats files, which the
    /// recording embeds (they are written at exit and carried by no topic).
    #[arg(long, default_value_t = 5.0)]
    stats_wait_s: f64,
    /// Messages received but not yet written that may be held; beyond this they are dropped
    /// and counted. The paper run has about 31,000 messages in all.
    #[arg(long, default_value_t = 65536)]
    queue_capacity: usize,
}

/// The writer thread's nice value: encoding and writing yield to the control loop's processes.
const WRITER_NICE: i32 = 10;
/// How long to wait for the next message before touching the heartbeat again.
const IDLE_WAIT: Duration = Duration::from_millis(500);

type FileWriter = RecordingWriter<BufWriter<File>>;

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    runtime::shell::exit_code("recorder", run(&args))
}

/// Everything the receiving side counts.
#[derive(Default)]
struct Counts {
    /// Newest world tick received (stamps reports and acks).
    current_tick: u64,
    queue_full: u64,
    writer_gone: u64,
    world_final: bool,
    /// The world's tick and truth streams: consecutive from tick 0, so any gap is a loss.
    world_gaps: StreamGaps<&'static str>,
    /// Per robot and topic: a gap is a loss or a tick the agent did not answer (restart).
    agent_gaps: StreamGaps<(&'static str, usize)>,
}

fn queue(tx: &Sender<Captured>, counts: &mut Counts, payload: Payload) {
    match tx.try_send(Captured::new(payload, counts.current_tick)) {
        Ok(()) => {}
        Err(TrySendError::Full(_)) => counts.queue_full += 1,
        Err(TrySendError::Disconnected(_)) => counts.writer_gone += 1,
    }
}

struct Inboxes {
    ticks: Inbox<WorldTick>,
    truth: Inbox<WorldTruth>,
    commands: Inbox<VelocityCommand>,
    measurements: SenderInboxes<SharedMeasurement>,
    statuses: Inbox<AgentStatus>,
    reports: Inbox<FaultReport>,
    acks: Inbox<FaultAck>,
    graphs: Inbox<DesiredGraph>,
    decisions: Inbox<BaseDecision>,
}

impl Inboxes {
    fn open(shell: &ProcessShell) -> Result<Self, runtime::IpcError> {
        let (node, names, ctx) = (&shell.node, &shell.names, &shell.ctx);
        Ok(Self {
            ticks: Inbox::create(node, names, ctx)?,
            truth: Inbox::create(node, names, ctx)?,
            commands: Inbox::create(node, names, ctx)?,
            measurements: {
                // One service per robot: follow the whole team.
                let all = SenderInboxes::create(names, ctx);
                all.follow(node, u128::MAX)?;
                all
            },
            statuses: Inbox::create(node, names, ctx)?,
            reports: Inbox::create(node, names, ctx)?,
            acks: Inbox::create(node, names, ctx)?,
            graphs: Inbox::create(node, names, ctx)?,
            decisions: Inbox::create(node, names, ctx)?,
        })
    }

    fn stats(&self) -> Vec<(Channel, InboxStats)> {
        vec![
            (Channel::WorldTick, self.ticks.stats()),
            (Channel::WorldTruth, self.truth.stats()),
            (Channel::AgentCommand, self.commands.stats()),
            (Channel::AgentMeasurement, self.measurements.stats()),
            (Channel::AgentStatus, self.statuses.stats()),
            (Channel::FaultReport, self.reports.stats()),
            (Channel::FaultAck, self.acks.stats()),
            (Channel::DesiredGraph, self.graphs.stats()),
            (Channel::BaseDecision, self.decisions.stats()),
        ]
    }

    /// Receives everything pending on every channel into the queue. World ticks first: they
    /// stamp the reports and acks that follow. Returns the number of world ticks received.
    fn drain(&self, ctx: &ipc_types::ValidationContext, tx: &Sender<Captured>, c: &mut Counts) -> usize {
        let ticks = self.ticks.drain(ctx, |m| {
            if m.flags & ipc_types::WORLD_TICK_FINAL != 0 {
                c.world_final = true;
            }
            c.world_gaps.see("world/tick", m.tick, true);
            c.current_tick = c.current_tick.max(m.tick);
            queue(tx, c, Payload::WorldTick(m.into()));
        });
        self.truth.drain(ctx, |m| {
            c.world_gaps.see("world/truth", m.tick, true);
            queue(tx, c, Payload::WorldTruth(m.into()));
        });
        self.graphs.drain(ctx, |m| queue(tx, c, Payload::DesiredGraph(m.into())));
        self.decisions.drain(ctx, |m| {
            // Validated on receipt, so it converts.
            if let Ok(d) = DecisionJson::new(m, ctx) {
                queue(tx, c, Payload::Decision(d));
            }
        });
        self.reports.drain(ctx, |m| queue(tx, c, Payload::FaultReport(m.into())));
        self.acks.drain(ctx, |m| queue(tx, c, Payload::FaultAck(m.into())));
        self.measurements.drain(ctx, |m| {
            c.agent_gaps.see(("agent/measurement", m.robot as usize + 1), m.tick, false);
            queue(tx, c, Payload::Measurement(m.into()));
        });
        self.commands.drain(ctx, |m| {
            c.agent_gaps.see(("agent/command", m.robot as usize + 1), m.tick, false);
            queue(tx, c, Payload::Command(m.into()));
        });
        self.statuses.drain(ctx, |m| {
            if m.tick != BEFORE_TICK_0 {
                c.agent_gaps.see(("agent/status", m.robot as usize + 1), m.tick, false);
            }
            queue(tx, c, Payload::Status(m.into()));
        });
        ticks
    }
}

/// Writes what arrives until the queue closes; returns the writer and its failures.
fn write_loop(mut writer: FileWriter, rx: Receiver<Captured>) -> (FileWriter, u64) {
    // Linux: the nice value of a thread is its own (setpriority(2) with a thread id).
    // SAFETY: plain syscalls on the calling thread.
    unsafe {
        let tid = libc::gettid();
        if libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, WRITER_NICE) != 0 {
            warn!("cannot lower the writer thread's priority");
        }
    }
    let mut failures = 0u64;
    for c in rx.iter() {
        if let Err(e) = writer.write(&c) {
            if failures == 0 {
                error!("writing {}: {e}", RECORDING_FILE);
            }
            failures += 1;
        }
    }
    (writer, failures)
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    if !(args.stats_wait_s.is_finite() && args.stats_wait_s >= 0.0) {
        return Err(format!("--stats-wait-s must be a non-negative number, got {}", args.stats_wait_s).into());
    }
    if args.queue_capacity == 0 {
        return Err("--queue-capacity must be at least 1".into());
    }
    let mut shell = ProcessShell::start(&args.common, RECORDER_PROCESS)?;
    let s = shell.scenario.clone();
    let run_dir = shell.run_dir().to_path_buf();
    let path = run_dir.join(RECORDING_FILE);
    let scenario_text = std::fs::read_to_string(&args.common.scenario).map_err(|e| format!("cannot read {}: {e}", args.common.scenario.display()))?;
    let file = File::create(&path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    let mut writer = RecordingWriter::create(BufWriter::new(file), s.file.team.time_step)?;
    writer.attach_scenario(&scenario_text)?;
    let facts = [
        ("scenario_file", args.common.scenario.display().to_string()),
        ("robots", s.robot_count().to_string()),
        ("ticks", s.file.team.ticks.to_string()),
        ("time_step_s", s.file.team.time_step.to_string()),
        ("mode", args.common.mode.to_string()),
        ("prefix", args.common.prefix.clone()),
        ("protocol_version", ipc_types::PROTOCOL_VERSION.to_string()),
        ("recorder_version", env!("CARGO_PKG_VERSION").to_string()),
    ];
    writer.write_metadata(RUN_METADATA, facts.into_iter().map(|(k, v)| (k.to_string(), v)).collect())?;
    writer.flush()?;

    let inboxes = Inboxes::open(&shell)?;
    // In lockstep the world runs at most RECORDER_LAG_TICKS ticks ahead of this progress.
    let mut progress = Outbox::<RecorderProgress>::create(&shell.node, &shell.names, &shell.ctx)?;
    progress.send(&RecorderProgress { tick: RecorderProgress::HELLO })?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    // Woken once a tick, by the world, it drains every channel then: each connection queues at
    // most a tick or two of samples, well within its depth, and the processes of the loop do
    // not pay a wake-up syscall for the recorder on every message.
    let waiter = shell.waiter(&waitset, &[&inboxes.ticks])?;
    let (tx, rx) = crossbeam::channel::bounded::<Captured>(args.queue_capacity);
    let writer_thread = std::thread::Builder::new().name("mcap-writer".into()).spawn(move || write_loop(writer, rx))?;
    shell.signal_ready()?;
    info!("recording to {}", path.display());

    let ctx = shell.ctx;
    let mut counts = Counts::default();
    let mut terminated = false;
    let mut pace = WaitPace::default();
    let mut seen_a_tick = false;
    while !counts.world_final {
        let mut ticks = 0;
        // One wait per tick, so the pace learns the tick period.
        let end = waiter.wait_until_paced(Instant::now() + if seen_a_tick { IDLE_WAIT } else { STARTUP_REPEAT }, &mut pace, || {
            ticks = inboxes.drain(&ctx, &tx, &mut counts);
            ticks > 0 || counts.world_final
        })?;
        shell.heartbeat();
        if end == WaitEnd::Terminate {
            terminated = true;
            break;
        }
        seen_a_tick |= ticks > 0;
        if !seen_a_tick {
            progress.send_without_waking(&RecorderProgress { tick: RecorderProgress::HELLO })?;
        } else if ticks > 0 {
            let now = RecorderProgress { tick: counts.current_tick };
            // Keeping up, it received one tick, and the world, at most one tick further, needs
            // no wake-up (RECORDER_LAG_TICKS >= 2). Having fallen behind, it may be waited for.
            if ticks == 1 { progress.send_without_waking(&now)? } else { progress.send(&now)? };
        }
    }
    // The other processes write their counters when they exit, right after the final tick and
    // after their last messages: the final tick's statuses may trail it, so keep receiving until
    // every stats file is in (or the wait ends), then once more.
    let expected: Vec<String> = [WORLD_PROCESS, BASE_STATION_PROCESS].map(String::from).into_iter().chain((1..=s.robot_count()).map(agent_process)).collect();
    let mut others = BTreeMap::new();
    let stats_deadline = Instant::now() + if terminated { Duration::ZERO } else { Duration::from_secs_f64(args.stats_wait_s) };
    let _ = waiter.wait_until(stats_deadline, || {
        shell.heartbeat();
        inboxes.drain(&ctx, &tx, &mut counts);
        for name in &expected {
            if !others.contains_key(name)
                && let Some(text) = read_stats(&run_dir, name)
            {
                others.insert(name.clone(), text);
            }
        }
        others.len() == expected.len()
    })?;
    inboxes.drain(&ctx, &tx, &mut counts);
    if others.len() < expected.len() {
        let missing: Vec<&String> = expected.iter().filter(|n| !others.contains_key(*n)).collect();
        warn!("no stats from {missing:?}: the recording's counters leave them out");
    }

    drop(tx);
    // The writer drains its backlog; stay visibly alive meanwhile.
    while !writer_thread.is_finished() {
        shell.heartbeat();
        std::thread::sleep(Duration::from_millis(20));
    }
    let (mut writer, write_failures) = writer_thread.join().map_err(|_| "the writer thread panicked")?;
    let mut stats = ProcessStats { process: RECORDER_PROCESS.into(), ..Default::default() };
    let mut received = BTreeMap::new();
    for (channel, st) in inboxes.stats() {
        stats.absorb(&st);
        received.insert(topic(channel), serde_json::json!({ "received": st.received, "invalid": st.invalid, "written": writer.written(channel) }));
    }
    stats.dropped += counts.queue_full + counts.writer_gone + counts.world_gaps.total() + write_failures;
    (stats.cpu_ms, stats.max_rss_kib) = own_resource_usage();
    others.insert(RECORDER_PROCESS.into(), serde_json::to_string(&stats)?);
    let gaps: BTreeMap<String, u64> = counts.agent_gaps.skipped().iter().map(|((t, robot), n)| (format!("{t}/{robot}"), *n)).collect();
    let own = [
        ("topics", serde_json::to_string(&received)?),
        ("world_stream_gaps", serde_json::to_string(counts.world_gaps.skipped())?),
        ("agent_stream_gaps", serde_json::to_string(&gaps)?),
        ("queue_full", counts.queue_full.to_string()),
        ("write_failures", write_failures.to_string()),
        ("ended_by", if counts.world_final { "final tick" } else { "signal" }.to_string()),
    ];
    writer.write_metadata(STATS_METADATA, others)?;
    writer.write_metadata(RECORDER_METADATA, own.into_iter().map(|(k, v)| (k.to_string(), v)).collect())?;
    let out = writer.finish()?;
    out.into_inner().map_err(|e| format!("cannot write {}: {}", path.display(), e.error()))?.sync_all()?;
    stats.write(&run_dir)?;
    info!("recording finished: {} messages received, {} invalid, {} dropped; agent stream gaps {gaps:?}", stats.received, stats.invalid, stats.dropped);
    Ok(())
}

/// A process's stats file as compact JSON, once it is complete.
fn read_stats(run_dir: &Path, name: &str) -> Option<String> {
    let text = std::fs::read_to_string(data_path(run_dir, &format!("{name}.stats.json"))).ok()?;
    // A file being written does not parse yet.
    let parsed: ProcessStats = serde_json::from_str(&text).ok()?;
    serde_json::to_string(&parsed).ok()
}
