//! `base_station`: fault handling and planning, a thin shell around
//! `base_station::station::StationCore` speaking the protocol of docs/protocol.md.

use base_station::journal::{Journal, JournalEntry};
use planner::Policy;
use base_station::station::{reports_in_hand, Fault, StationCore, StatusBoard};
use clap::Parser;
use iceoryx2::prelude::*;
use runtime::records::{data_path, BaseRecord, JsonlWriter, ProcessStats, RecordError, BASE_STATION_PROCESS};
use runtime::shell::{init_logging, CommonArgs, Mode, ProcessShell};
use runtime::wait::{WaitEnd, WaitPace, STARTUP_REPEAT};
use ipc_types::{AgentStatus, BaseDecision, DesiredGraph, FaultAck, FaultReport, ValidationContext, WorldTick, WORLD_TICK_FINAL};
use runtime::{Inbox, Outbox};
use std::process::ExitCode;
use team_model::sensors::SensorSet;
use std::time::{Duration, Instant};
use tracing::{info, warn};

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

/// Chaos testing (`resmon chaos`): milliseconds to pause between accepting a fault and deciding it.
const CHAOS_PLAN_DELAY_ENV: &str = "RESMON_CHAOS_PLAN_DELAY_MS";

/// How long to wait for the next tick before checking again.
const IDLE_WAIT: Duration = Duration::from_secs(1);

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    runtime::shell::exit_code("base_station", run(&args))
}

fn bits_u32(mask: u128) -> Vec<u32> {
    team_model::graph::bits(mask).map(|i| i as u32).collect()
}

/// Publishes the graph last published (`decided_tick = last_decided`) again if that was more
/// than [`STARTUP_REPEAT`] ago: a bridge to another host passes on only what is sent after it
/// connected, and agents there wait for the graph (the start-up one for tick 0).
fn publish_graph_again_if_due(graph_out: &mut Outbox<DesiredGraph>, station: &StationCore, last_decided: u64, sent: &mut Instant) {
    if sent.elapsed() >= STARTUP_REPEAT {
        let _ = graph_out.send(&station.message(last_decided));
        *sent = Instant::now();
    }
}

/// The station's records: each is appended to `base.jsonl`, then sent as a [`BaseDecision`]
/// numbered by its position in the file.
struct Records {
    file: JsonlWriter,
    out: Outbox<BaseDecision>,
    ctx: ValidationContext,
    /// Records in the file.
    count: u64,
}

impl Records {
    fn write(&mut self, record: &BaseRecord) -> Result<(), RecordError> {
        self.file.write(record)?;
        self.file.flush()?;
        self.send(self.count, record);
        self.count += 1;
        Ok(())
    }

    /// Sends the `seq`-th record. The file is the record of the run: a record that fails to go
    /// out is logged, and the run goes on.
    fn send(&mut self, seq: u64, record: &BaseRecord) {
        let sent = record.decision(seq, &self.ctx).map_err(|e| e.to_string()).and_then(|m| {
            // No wake-up: the recorder drains every channel with each world tick.
            self.out.send_without_waking(&m).map_err(|e| e.to_string())
        });
        if let Err(e) = sent {
            warn!("record {seq} of base.jsonl was not sent as a decision: {e}");
        }
    }
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    // Checked before any IPC resource exists; a finite value beyond `Duration` is refused too.
    let grace = Some(args.robot_lost_grace_s)
        .filter(|g| g.is_finite() && *g > 0.0)
        .and_then(|g| Duration::try_from_secs_f64(g).ok())
        .ok_or_else(|| format!("--robot-lost-grace-s must be a positive number of seconds, got {}", args.robot_lost_grace_s))?;
    let mut shell = ProcessShell::start(&args.common, BASE_STATION_PROCESS)?;
    let s = shell.scenario.clone();
    let n = s.robot_count();
    let ctx = shell.ctx.clone();
    let mut station = StationCore::new(&s, args.policy);
    let mut graph_out = Outbox::<DesiredGraph>::create(&shell.node, &shell.names, &ctx)?;
    let mut ack_out = Outbox::<FaultAck>::create(&shell.node, &shell.names, &ctx)?;
    let decisions_out = Outbox::<BaseDecision>::create(&shell.node, &shell.names, &ctx)?;
    let ticks_in = Inbox::<WorldTick>::create(&shell.node, &shell.names, &ctx)?;
    let statuses_in = Inbox::<AgentStatus>::create(&shell.node, &shell.names, &ctx)?;
    let reports_in = Inbox::<FaultReport>::create(&shell.node, &shell.names, &ctx)?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    // Reports need no wake-up: an agent sends them before its status, and a status that no
    // longer counts a sensor the station still has makes the station wait for the report (which
    // may arrive after the status when it crosses hosts).
    let waiter = shell.waiter(&waitset, &[&ticks_in, &statuses_in])?;
    let records_path = data_path(shell.run_dir(), "base.jsonl");
    let file = JsonlWriter::append(&records_path)?;
    let chaos_plan_delay = match std::env::var(CHAOS_PLAN_DELAY_ENV) {
        Ok(v) => Duration::from_millis(v.parse::<u64>().map_err(|e| format!("{CHAOS_PLAN_DELAY_ENV}={v:?}: {e}"))?),
        Err(_) => Duration::ZERO,
    };

    // A restarted base station replays its journal, then re-plans a decision that was in flight.
    let (mut journal, entries) = Journal::open(&data_path(shell.run_dir(), "base.journal"))?;
    let in_flight = station.restore(&entries);
    if !entries.is_empty() {
        info!("replayed {} journal entries: epoch {}, {} decision(s) in flight", entries.len(), station.epoch(), in_flight.len());
    }
    let mut pending_decisions = in_flight;
    // Journaled before recorded: restore the records a crash in between left out.
    let recorded = if entries.is_empty() { Vec::new() } else { runtime::records::read_jsonl::<BaseRecord>(&records_path)? };
    let mut records = Records { file, out: decisions_out, ctx, count: recorded.len() as u64 };
    // The predecessor may have died between writing a record and sending it: all again.
    for (seq, r) in recorded.iter().enumerate() {
        records.send(seq as u64, r);
    }
    let missing = base_station::journal::unrecorded(&entries, recorded.len());
    if !missing.is_empty() {
        info!("restoring {} record(s) from the journal", missing.len());
        for r in &missing {
            records.write(r)?;
        }
    }

    graph_out.send(&station.message(u64::MAX))?;
    shell.signal_ready()?;
    let everyone: u128 = team_model::graph::all_robots(n);
    let mut deadline_misses = 0u64;
    let mut last_seen = vec![Instant::now(); n];
    let mut statuses = StatusBoard::new(n);
    let (mut tick_pace, mut status_pace) = (WaitPace::default(), WaitPace::default());
    let mut ticks_seen = false;
    let mut graph_sent = Instant::now();
    // decided_tick of the graph last published (u64::MAX: the start-up graph).
    let mut last_decided = u64::MAX;
    let bridged = shell.bridged();
    loop {
        let mut tick: Option<Box<WorldTick>> = None;
        let end = waiter.wait_until_paced(Instant::now() + IDLE_WAIT, &mut tick_pace, || {
            // Late subscribers (a restarted agent) get the last graph from the history, a late
            // recorder the decisions.
            let _ = graph_out.update_connections();
            let _ = records.out.update_connections();
            // Until the first tick, the start-up graph again now and then.
            if !ticks_seen {
                publish_graph_again_if_due(&mut graph_out, &station, last_decided, &mut graph_sent);
            }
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
        ticks_seen = true;
        if w.flags & WORLD_TICK_FINAL != 0 {
            info!("final tick {}: flushing records", w.tick);
            break;
        }
        let t = w.tick;
        // Lockstep: every alive agent's status of this tick (or a later one); their reports were
        // sent before it. Robots heard from at all during this tick (bit mask), and per robot the
        // sensors of the reports received.
        let mut heard = 0u128;
        let mut reported = vec![0 as SensorSet; n];
        for f in &pending_decisions {
            reported[f.robot] |= 1 << f.sensor;
        }
        let mut reports = Vec::new();
        let on_status = |m: &AgentStatus, heard: &mut u128, board: &mut StatusBoard| {
            *heard |= 1u128 << m.robot;
            board.record(m.robot as usize, m.tick, m.healthy_sensors);
        };
        let alive = station.alive();
        if shell.args.mode == Mode::Lockstep {
            let end = waiter.wait_until_paced(Instant::now() + shell.deadline(), &mut status_pace, || {
                // A restarted agent's hello wakes us: it gets the graph in force from the
                // history, which it waits for before answering this tick.
                let _ = graph_out.update_connections();
                // Across hosts also here: an agent whose host bridged the graph service after the
                // last start-up repeat waits for the graph before answering this tick.
                if bridged {
                    publish_graph_again_if_due(&mut graph_out, &station, last_decided, &mut graph_sent);
                }
                statuses_in.drain(&ctx, |m| on_status(m, &mut heard, &mut statuses));
                reports_in.drain(&ctx, |r| {
                    reported[r.robot as usize] |= 1 << r.sensor;
                    reports.push(*r);
                });
                statuses.answered(t) & everyone & alive == everyone & alive && reports_in_hand(station.resources(), &statuses.believed_failed(t), &reported)
            })?;
            match end {
                WaitEnd::Terminate => break,
                WaitEnd::Deadline => {
                    deadline_misses += 1;
                    warn!("tick {t}: no status from {:?}", team_model::graph::bits(w.alive & !statuses.answered(t)).map(|i| i + 1).collect::<Vec<_>>());
                }
                WaitEnd::Ready => {}
            }
        } else {
            statuses_in.drain(&ctx, |m| on_status(m, &mut heard, &mut statuses));
        }
        let poses = &w.poses[..n];

        // Lost robots (silent past the grace period) and robots that came back.
        let now = Instant::now();
        for i in team_model::graph::bits(heard) {
            last_seen[i] = now;
        }
        let lost = team_model::graph::bits(alive).filter(|&i| now.duration_since(last_seen[i]) > grace).fold(0u128, |m, i| m | 1u128 << i);
        let rejoined = heard & everyone & !alive;
        if let Some(record) = station.change_team(lost, rejoined, t, poses) {
            warn!("team changed: {record:?}");
            journal.append(&JournalEntry::TeamChanged { lost: bits_u32(lost), rejoined: bits_u32(rejoined), state: station.team_state(t), record: base_station::journal::record_json(&record) })?;
            records.write(&record)?;
        }

        reports_in.drain(&ctx, |r| reports.push(*r));
        for r in &reports {
            let f = Fault { detected_tick: r.detected_tick, robot: r.robot as usize, sensor: r.sensor as usize };
            if station.is_new(&f) && !pending_decisions.contains(&f) {
                // On disk before anything else: an acknowledged fault is never lost.
                journal.append(&JournalEntry::FaultAccepted { robot: r.robot, sensor: r.sensor, detected_tick: r.detected_tick, received_tick: t })?;
                pending_decisions.push(f);
            }
        }
        // Chaos testing only: a pause between accepting and deciding, so a kill can land mid-plan.
        if chaos_plan_delay > Duration::ZERO && !pending_decisions.is_empty() {
            std::thread::sleep(chaos_plan_delay);
        }
        // Decide in (tick, robot, sensor) order so the decisions do not depend on arrival order.
        pending_decisions.sort();
        for fault in std::mem::take(&mut pending_decisions) {
            if let Some(record) = station.decide(fault, t, poses) {
                info!("fault: robot {} sensor {} (tick {}): {:?}", fault.robot + 1, fault.sensor + 1, fault.detected_tick, record);
                journal.append(&JournalEntry::Decision { robot: fault.robot as u32, sensor: fault.sensor as u32, detected_tick: fault.detected_tick, state: station.team_state(t), record: base_station::journal::record_json(&record) })?;
                records.write(&record)?;
            }
        }
        // Acknowledged once journaled and decided; duplicates too (at-least-once delivery).
        for r in reports {
            ack_out.send(&FaultAck { robot: r.robot, sensor: r.sensor, report_id: r.report_id })?;
        }
        if let Some(record) = station.check_assembly(t, poses) {
            info!("assembled: {record:?}");
            if let BaseRecord::Assembled { epoch, tick } = record {
                journal.append(&JournalEntry::Assembled { epoch, tick })?;
            }
            records.write(&record)?;
        }
        graph_out.send(&station.message(t))?;
        (last_decided, graph_sent) = (t, Instant::now());
    }
    records.file.flush()?;
    let mut stats = ProcessStats { process: BASE_STATION_PROCESS.into(), deadline_misses, ..Default::default() };
    for st in [ticks_in.stats(), statuses_in.stats(), reports_in.stats()] {
        stats.absorb(&st);
    }
    stats.write(shell.run_dir())?;
    Ok(())
}
