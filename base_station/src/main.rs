//! `base_station`: fault handling and planning, a thin shell around
//! `base_station::station::StationCore` speaking the protocol of docs/protocol.md.

use base_station::planner::Policy;
use base_station::station::{Fault, StationCore};
use clap::Parser;
use iceoryx2::prelude::*;
use ipc_types::records::{data_path, JsonlWriter, ProcessStats};
use ipc_types::runtime::{init_logging, wait_until, CommonArgs, Mode, ProcessShell, WaitEnd};
use ipc_types::{AgentStatus, DesiredGraph, FaultAck, FaultReport, Inbox, Outbox, WorldTick, WORLD_TICK_FINAL};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tracing::{error, info, warn};

#[derive(Debug, Parser)]
#[command(name = "base_station", about = "The resmon base station: fault handling, OHO checks, reconfiguration planning")]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Planner policy: exact, paper, misdp:E, greedy or random:S.
    #[arg(long, default_value = "exact")]
    policy: Policy,
}

/// How long to wait for the next tick before checking again.
const IDLE_WAIT: Duration = Duration::from_secs(1);

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            error!("base_station: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let mut shell = ProcessShell::start(&args.common, "base_station")?;
    let s = shell.scenario.clone();
    let n = s.robot_count();
    let ctx = shell.ctx.clone();
    let mut station = StationCore::new(&s, args.policy);
    let mut graph_out = Outbox::<DesiredGraph>::create(&shell.node, &shell.names, &ctx)?;
    let mut ack_out = Outbox::<FaultAck>::create(&shell.node, &shell.names, &ctx)?;
    let ticks_in = Inbox::<WorldTick>::create(&shell.node, &shell.names, &ctx)?;
    let statuses_in = Inbox::<AgentStatus>::create(&shell.node, &shell.names, &ctx)?;
    let reports_in = Inbox::<FaultReport>::create(&shell.node, &shell.names, &ctx)?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let _g1 = waitset.attach_notification(ticks_in.listener())?;
    let _g2 = waitset.attach_notification(statuses_in.listener())?;
    let _g3 = waitset.attach_notification(reports_in.listener())?;
    let mut records = JsonlWriter::append(&data_path(shell.run_dir(), "base.jsonl"))?;

    graph_out.send(&station.message(u64::MAX))?;
    shell.signal_ready()?;
    let everyone: u128 = if n >= 128 { u128::MAX } else { (1u128 << n) - 1 };
    let mut deadline_misses = 0u64;
    loop {
        let mut tick: Option<Box<WorldTick>> = None;
        let end = wait_until(&waitset, Instant::now() + IDLE_WAIT, || {
            // Late subscribers (a restarted agent) get the last graph from the history.
            let _ = graph_out.update_connections();
            ticks_in.drain(&ctx, |t| {
                if tick.as_ref().is_none_or(|old| t.tick > old.tick || t.flags & WORLD_TICK_FINAL != 0) {
                    tick = Some(Box::new(*t));
                }
            });
            tick.is_some()
        })?;
        shell.heartbeat();
        match end {
            WaitEnd::Terminate => break,
            WaitEnd::Deadline => continue,
            WaitEnd::Ready => {}
        }
        let Some(w) = tick else { continue };
        if w.flags & WORLD_TICK_FINAL != 0 {
            info!("final tick {}: flushing records", w.tick);
            break;
        }
        let t = w.tick;
        // Lockstep: every alive agent's status of this tick; their reports were sent before it.
        let mut answered = 0u128;
        if shell.args.mode == Mode::Lockstep {
            let end = wait_until(&waitset, Instant::now() + shell.deadline(), || {
                statuses_in.drain(&ctx, |m| {
                    if m.tick == t {
                        answered |= 1u128 << m.robot;
                    }
                });
                answered & everyone & w.alive == everyone & w.alive
            })?;
            match end {
                WaitEnd::Terminate => break,
                WaitEnd::Deadline => {
                    deadline_misses += 1;
                    warn!("tick {t}: no status from {:?}", team_model::graph::bits(w.alive & !answered).map(|i| i + 1).collect::<Vec<_>>());
                }
                WaitEnd::Ready => {}
            }
        } else {
            statuses_in.drain(&ctx, |_| {});
        }
        let mut faults = Vec::new();
        reports_in.drain(&ctx, |r| faults.push((*r, Fault { detected_tick: r.detected_tick, robot: r.robot as usize, sensor: r.sensor as usize })));
        // Apply in (tick, robot, sensor) order so the decisions do not depend on arrival order.
        faults.sort_by_key(|(_, f)| *f);
        let poses = &w.poses[..n];
        for (report, fault) in faults {
            if let Some(record) = station.decide(fault, t, poses) {
                info!("fault: robot {} sensor {} (tick {}): {:?}", fault.robot + 1, fault.sensor + 1, fault.detected_tick, record);
                records.write(&record)?;
                records.flush()?;
            }
            // Acknowledged after the decision is recorded, duplicates too (at-least-once delivery).
            ack_out.send(&FaultAck { robot: report.robot, sensor: report.sensor, report_id: report.report_id })?;
        }
        if let Some(record) = station.check_assembly(t, poses) {
            info!("assembled: {record:?}");
            records.write(&record)?;
        }
        graph_out.send(&station.message(t))?;
    }
    records.flush()?;
    let mut stats = ProcessStats { process: "base_station".into(), deadline_misses, ..Default::default() };
    for st in [ticks_in.stats(), statuses_in.stats(), reports_in.stats()] {
        stats.absorb(&st);
    }
    stats.write(shell.run_dir())?;
    Ok(())
}
