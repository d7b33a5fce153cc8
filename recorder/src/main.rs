//! `recorder`: the process that writes every topic of a run to `RUN_DIR/run.mcap` (see the
//! crate documentation). A thin shell: subscribe to every channel, validate, copy into a bounded
//! queue; a lower-priority thread encodes and writes. It exits after the world's final tick, or on
//! SIGTERM/SIGINT, always finishing the file (summary section and footer).

use clap::Parser;
use iceoryx2::prelude::*;
use runtime::records::{data_path, own_resource_usage, RECORDER_PROCESS};
use runtime::shell::{CommonArgs, ProcessShell, init_logging};
use runtime::wait::{WaitEnd, WaitPace};
use ipc_types::{AgentStatus, BaseDecision, Channel, DesiredGraph, FaultAck, FaultReport, RecorderProgress, SharedMeasurement, VelocityCommand, WorldTick, WorldTruth};
use runtime::{Inbox, InboxStats, Outbox, SenderInboxes};
use recorder::core::{Output, RecorderConfig, RecorderCore, Waiting, queue_capacity, run_facts, stats_wait};
use recorder::live::LiveScene;
use recorder::scene::SceneBuilder;
use recorder::writer::{Scene, WriterThread};
use recorder::{RECORDER_METADATA, RECORDING_FILE, STATS_METADATA};
use std::fs::File;
use std::io::BufWriter;
use std::process::ExitCode;
use std::time::Instant;
use tracing::info;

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
    /// Also serve the recording's scene channels live, over the Foxglove WebSocket protocol, on
    /// this address.
    #[arg(long, value_name = "ADDR:PORT")]
    foxglove: Option<std::net::SocketAddr>,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    runtime::shell::exit_code("recorder", run(&args))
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
        let (ticks, truth, commands) = (Inbox::create(node, names, ctx)?, Inbox::create(node, names, ctx)?, Inbox::create(node, names, ctx)?);
        // One measurement service per robot: follow the whole team.
        let measurements = SenderInboxes::create(names, ctx);
        measurements.follow(node, u128::MAX)?;
        let (statuses, reports, acks) = (Inbox::create(node, names, ctx)?, Inbox::create(node, names, ctx)?, Inbox::create(node, names, ctx)?);
        let (graphs, decisions) = (Inbox::create(node, names, ctx)?, Inbox::create(node, names, ctx)?);
        Ok(Self { ticks, truth, commands, measurements, statuses, reports, acks, graphs, decisions })
    }

    fn stats(&self) -> Vec<(Channel, InboxStats)> {
        use Channel as C;
        vec![
            (C::WorldTick, self.ticks.stats()), (C::WorldTruth, self.truth.stats()), (C::AgentCommand, self.commands.stats()),
            (C::AgentMeasurement, self.measurements.stats()), (C::AgentStatus, self.statuses.stats()), (C::FaultReport, self.reports.stats()),
            (C::FaultAck, self.acks.stats()), (C::DesiredGraph, self.graphs.stats()), (C::BaseDecision, self.decisions.stats()),
        ]
    }

    /// Hands everything pending on every channel to the core, and its captures to the writer in
    /// one batch. World ticks first: they stamp the reports and acks that follow.
    fn drain(&self, ctx: &ipc_types::ValidationContext, core: &mut RecorderCore, w: &WriterThread<BufWriter<File>>) {
        self.ticks.drain(ctx, |m| core.handle_world_tick(m));
        self.truth.drain(ctx, |m| core.handle_world_truth(m));
        self.graphs.drain(ctx, |m| core.handle_desired_graph(m));
        self.decisions.drain(ctx, |m| core.handle_decision(m));
        self.reports.drain(ctx, |m| core.handle_fault_report(m));
        self.acks.drain(ctx, |m| core.handle_fault_ack(m));
        self.measurements.drain(ctx, |m| core.handle_measurement(m));
        self.commands.drain(ctx, |m| core.handle_command(m));
        self.statuses.drain(ctx, |m| core.handle_status(m));
        w.queue(core);
    }
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let (stats_wait, queue_capacity) = (stats_wait(args.stats_wait_s)?, queue_capacity(args.queue_capacity)?);
    let mut shell = ProcessShell::start(&args.common, RECORDER_PROCESS)?;
    let (s, run_dir, ctx) = (shell.scenario.clone(), shell.run_dir().to_path_buf(), shell.ctx);
    let (scenario, path) = (&args.common.scenario, run_dir.join(RECORDING_FILE));
    let scenario_text = std::fs::read_to_string(scenario).map_err(|e| format!("cannot read {}: {e}", scenario.display()))?;
    let facts = run_facts(&scenario.display().to_string(), &s, args.common.mode, &args.common.prefix);
    let layout = run_dir.join(recorder::layout::LAYOUT_FILE);
    std::fs::write(&layout, recorder::layout::layout_text(s.robot_count(), 0)).map_err(|e| format!("cannot write {}: {e}", layout.display()))?;
    let builder = SceneBuilder::new(&s);
    let live = args.foxglove.map(|addr| LiveScene::start(addr, builder.channels(), s.file.team.time_step)).transpose()?;
    if let (Some(live), Some(addr)) = (&live, args.foxglove) {
        info!("serving the scene on ws://{}:{}", addr.ip(), live.port());
    }
    let writer_thread = WriterThread::create(&path, s.file.team.time_step, &scenario_text, facts, Scene { builder, live }, queue_capacity)?;

    let inboxes = Inboxes::open(&shell)?;
    let config = RecorderConfig { robots: s.robot_count(), ctx, stats_wait };
    let mut core = RecorderCore::new(config, Instant::now());
    // In lockstep the world runs at most RECORDER_LAG_TICKS ticks ahead of this progress.
    let mut progress = Outbox::<RecorderProgress>::create(&shell.node, &shell.names, &ctx)?;
    let mut carry_out = |core: &mut RecorderCore| -> Result<(), runtime::IpcError> {
        while let Some(Output::Progress { tick, wake }) = core.poll_output() {
            let p = RecorderProgress { tick };
            if wake { progress.send(&p)? } else { progress.send_without_waking(&p)? };
        }
        Ok(())
    };
    carry_out(&mut core)?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    // Woken once a tick, by the world, it drains every channel then: each connection queues at
    // most a tick or two of samples, well within its depth, and the processes of the loop do
    // not pay a wake-up syscall for the recorder on every message. It blocks at once: it is off
    // the loop's critical path (the world may run RECORDER_LAG_TICKS ahead of it), so a spin
    // would only take CPU from the processes on it.
    let waiter = shell.waiter(&waitset, &[&inboxes.ticks])?.spinning_for(std::time::Duration::ZERO);
    shell.signal_ready()?;
    info!("recording to {}", path.display());

    let mut pace = WaitPace::default();
    while let Some(until) = core.poll_timeout() {
        // One paced wait per tick, so the pace learns the tick period.
        let mut once = WaitPace::default();
        let pace = if core.waiting_for() == Waiting::Ticks { &mut pace } else { &mut once };
        let end = waiter.wait_until_paced(until, pace, || {
            shell.heartbeat();
            inboxes.drain(&ctx, &mut core, &writer_thread);
            for name in core.stats_missing() {
                if let Ok(text) = std::fs::read_to_string(data_path(&run_dir, &format!("{name}.stats.json"))) {
                    core.handle_stats_file(&name, &text);
                }
            }
            core.wait_over()
        })?;
        if end == WaitEnd::Terminate { core.handle_signal(Instant::now()) } else { core.handle_wait_end(Instant::now()) }
        carry_out(&mut core)?;
    }
    inboxes.drain(&ctx, &mut core, &writer_thread);

    let (mut writer, write_failures) = writer_thread.finish(|| shell.heartbeat())?;
    let ending = core.ending(&inboxes.stats(), |c| writer.written(c), write_failures, own_resource_usage(), Some(waiter.counts()))?;
    let gaps = ending.recorder.get("agent_stream_gaps").cloned().unwrap_or_default();
    writer.write_metadata(STATS_METADATA, ending.process_stats)?;
    writer.write_metadata(RECORDER_METADATA, ending.recorder)?;
    writer.finish()?.into_inner().map_err(|e| format!("cannot write {}: {}", path.display(), e.error()))?.sync_all()?;
    ending.stats.write(&run_dir)?;
    let st = &ending.stats;
    info!("recording finished: {} messages received, {} invalid, {} dropped; agent stream gaps {gaps}", st.received, st.invalid, st.dropped);
    Ok(())
}
