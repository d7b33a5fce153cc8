//! `base_station`: fault handling and planning. It wires iceoryx2, the journal and `base.jsonl`
//! to `base_station::protocol::StationProtocol`, the rules of docs/protocol.md.

use base_station::journal::Journal;
use planner::Policy;
use base_station::protocol::{plan_delay, robot_lost_grace, Output, Saved, StationConfig, StationProtocol, Waiting, PLAN_DELAY_ENV};
use base_station::station::StationCore;
use clap::Parser;
use iceoryx2::prelude::*;
use runtime::records::{data_path, read_jsonl, BaseRecord, JsonlWriter, ProcessStats, BASE_STATION_PROCESS};
use runtime::shell::{init_logging, CommonArgs, ProcessShell};
use runtime::wait::{WaitEnd, WaitPace};
use ipc_types::{AgentStatus, BaseDecision, DesiredGraph, FaultAck, FaultReport, ValidationContext, WorldTick};
use runtime::{Inbox, Outbox};
use std::process::ExitCode;
use std::time::Instant;
use tracing::warn;

#[derive(Debug, Parser)]
#[command(name = "base_station", about = "The resmon base station: fault handling, OHO checks, reconfiguration planning")]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Planner policy: exact, paper, misdp:E, greedy or random:S.
    #[arg(long, default_value = "exact")]
    policy: Policy,
    /// An agent silent this long (wall time) is treated as a lost robot.
    #[arg(long, default_value_t = 3.0)]
    robot_lost_grace_s: f64,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    runtime::shell::exit_code("base_station", run(&args))
}

/// Where the station's outputs go.
struct Outlets {
    journal: Journal,
    records: JsonlWriter,
    graph: Outbox<DesiredGraph>,
    ack: Outbox<FaultAck>,
    decisions: Outbox<BaseDecision>,
    ctx: ValidationContext,
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let grace = robot_lost_grace(args.robot_lost_grace_s)?;
    let plan_delay = plan_delay(std::env::var(PLAN_DELAY_ENV).ok().as_deref())?;
    let mut shell = ProcessShell::start(&args.common, BASE_STATION_PROCESS)?;
    let ctx = shell.ctx.clone();
    let graph = Outbox::<DesiredGraph>::create(&shell.node, &shell.names, &ctx)?;
    let ack = Outbox::<FaultAck>::create(&shell.node, &shell.names, &ctx)?;
    let decisions = Outbox::<BaseDecision>::create(&shell.node, &shell.names, &ctx)?;
    let ticks_in = Inbox::<WorldTick>::create(&shell.node, &shell.names, &ctx)?;
    let statuses_in = Inbox::<AgentStatus>::create(&shell.node, &shell.names, &ctx)?;
    let reports_in = Inbox::<FaultReport>::create(&shell.node, &shell.names, &ctx)?;
    // Reports need no wake-up: an agent sends them before its status, and a status that no
    // longer counts a sensor the station still has makes the station wait for the report (which
    // may arrive after the status when it crosses hosts). The tick wait and the status wait each
    // have their own WaitSet, as the agent's do: statuses that come before the tick no longer
    // wake the tick wait, nor a late tick notification the status wait.
    let (tick_waitset, status_waitset) = (WaitSetBuilder::new().create::<ipc::Service>()?, WaitSetBuilder::new().create::<ipc::Service>()?);
    let tick_waiter = shell.waiter(&tick_waitset, &[&ticks_in])?;
    let status_waiter = shell.waiter(&status_waitset, &[&statuses_in])?;
    let records_path = data_path(shell.run_dir(), "base.jsonl");
    let records = JsonlWriter::append(&records_path)?;
    let (journal, entries) = Journal::open(&data_path(shell.run_dir(), "base.journal"))?;
    // A fresh journal: a fresh run, nothing to restore.
    let recorded = if entries.is_empty() { Vec::new() } else { read_jsonl::<BaseRecord>(&records_path)? };
    let config = StationConfig { mode: shell.args.mode, deadline: shell.deadline(), bridged: shell.bridged(), robot_lost_grace: grace, plan_delay };
    let core = StationCore::new(&shell.scenario, args.policy);
    let mut station = StationProtocol::new(core, config, &Saved { journal: entries, records: recorded }, Instant::now());
    let status_waiter = if station.status_wait_yields() { status_waiter.yielding_while_others_run() } else { status_waiter };
    let mut out = Outlets { journal, records, graph, ack, decisions, ctx: ctx.clone() };
    carry_out(&mut station, &mut out)?;
    shell.signal_ready()?;

    let (mut tick_pace, mut status_pace) = (WaitPace::default(), WaitPace::default());
    while let Some(deadline) = station.poll_timeout() {
        let waiting = station.waiting_for();
        let (waiter, pace) = if waiting == Waiting::Tick { (&tick_waiter, &mut tick_pace) } else { (&status_waiter, &mut status_pace) };
        let end = waiter.wait_until_paced(deadline, pace, || {
            // Late subscribers (a restarted agent, whose hello wakes us during a status wait)
            // get the graph in force from the history, a late recorder the decisions.
            let _ = out.graph.update_connections();
            if waiting == Waiting::Tick {
                let _ = out.decisions.update_connections();
                ticks_in.drain(&ctx, |t| station.handle_world_tick(t));
            } else {
                statuses_in.drain(&ctx, |m| station.handle_status(m));
                reports_in.drain(&ctx, |r| station.handle_report(r));
            }
            station.ready()
        })?;
        shell.heartbeat();
        if waiting == Waiting::Statuses {
            // Reports queued before the statuses that ended the wait count at this tick.
            reports_in.drain(&ctx, |r| station.handle_report(r));
        }
        match end {
            WaitEnd::Terminate => break,
            WaitEnd::Deadline => station.handle_timeout(Instant::now()),
            WaitEnd::Ready => station.advance(Instant::now()),
        }
        carry_out(&mut station, &mut out)?;
    }
    out.records.flush()?;
    let mut stats = ProcessStats { process: BASE_STATION_PROCESS.into(), deadline_misses: station.deadline_misses(), ..Default::default() };
    [ticks_in.stats(), statuses_in.stats(), reports_in.stats()].iter().for_each(|st| stats.absorb(st));
    stats.write(shell.run_dir())?;
    Ok(())
}

/// Journals, records, acknowledges and publishes what the station asks for, in its order.
fn carry_out(station: &mut StationProtocol, out: &mut Outlets) -> Result<(), Box<dyn std::error::Error>> {
    while let Some(o) = station.poll_output() {
        match o {
            Output::JournalAppend(e) => out.journal.append(&e)?,
            Output::Record { seq, record } => {
                out.records.write(&record).and_then(|_| out.records.flush())?;
                out.send_record(seq, &record);
            }
            Output::RecordAgain { seq, record } => out.send_record(seq, &record),
            Output::Ack(a) => out.ack.send(&a).map(drop)?,
            Output::PublishGraph(g) => out.graph.send(&g).map(drop)?,
            Output::PublishGraphAgain(g) => drop(out.graph.send(&g)),
            Output::Pause(d) => std::thread::sleep(d),
        }
    }
    Ok(())
}

impl Outlets {
    /// Sends line `seq` of `base.jsonl`. The file is the record of the run: a record that fails
    /// to go out is logged, and the run goes on.
    fn send_record(&mut self, seq: u64, record: &BaseRecord) {
        let sent = record.decision(seq, &self.ctx).map_err(|e| e.to_string()).and_then(|m| {
            // No wake-up: the recorder drains every channel with each world tick.
            self.decisions.send_without_waking(&m).map_err(|e| e.to_string())
        });
        if let Err(e) = sent {
            warn!("record {seq} of base.jsonl was not sent as a decision: {e}");
        }
    }
}
