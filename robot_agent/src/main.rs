//! `robot_agent --robot ID`: one robot's process. It wires iceoryx2 and the agent's files to
//! `robot_agent::protocol::AgentProtocol`, the rules of docs/protocol.md.

use clap::Parser;
use iceoryx2::prelude::*;
use runtime::records::{agent_process, data_path, own_cpu_and_sleeps, AgentRecord, JsonlWriter, ProcessStats};
use runtime::shell::{init_logging, CommonArgs, ProcessShell};
use runtime::wait::{WaitCounts, WaitEnd, WaitPace};
use ipc_types::{AgentStatus, DesiredGraph, FaultAck, FaultReport, SharedMeasurement, VelocityCommand, WorldTick};
use runtime::{Doorbell, Inbox, Outbox, SenderInboxes};
use robot_agent::agent::{AgentCore, AgentState};
use robot_agent::protocol::{restore, robot_index, AgentConfig, AgentProtocol, Output, Saved, Waiting};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tracing::{info, warn};

#[derive(Debug, Parser)]
#[command(name = "robot_agent", about = "One resmon robot: sensor sharing, Kalman filter, FCBF controller, fault reports")]
struct Args {
    /// The robot's id (1-based, as in the scenario).
    #[arg(long)]
    robot: usize,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    runtime::shell::exit_code(&format!("robot_agent {}", args.robot), run(&args))
}

/// Where the agent's outputs go.
struct Outlets {
    share: Outbox<SharedMeasurement>,
    command: Outbox<VelocityCommand>,
    status: Outbox<AgentStatus>,
    report: Outbox<FaultReport>,
    records: JsonlWriter,
    state_path: PathBuf,
    /// CPU time, sleeps and waits when the first tick began.
    at_first_tick: Option<(f64, u64, WaitCounts)>,
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let started = Instant::now();
    let robot = args.robot;
    let in_team = |s: &team_model::Scenario| robot_index(robot, s.robot_count()).map(drop);
    let mut shell = ProcessShell::start_checked(&args.common, &agent_process(robot), in_team)?;
    let shell_up = started.elapsed();
    let (s, ctx) = (shell.scenario.clone(), shell.ctx.clone());
    let me = robot_index(robot, s.robot_count())?;
    let mut core = AgentCore::new(&s, me)?;
    let records_path = data_path(shell.run_dir(), &format!("{}.jsonl", agent_process(robot)));
    let state_path = data_path(shell.run_dir(), &format!("{}.state.json", agent_process(robot)));
    restore_after_restart(&mut core, &records_path, &state_path);
    let restored = started.elapsed();
    let mut out = Outlets {
        share: Outbox::create_for_robot(&shell.node, &shell.names, &ctx, me)?,
        command: Outbox::create(&shell.node, &shell.names, &ctx)?,
        status: Outbox::create(&shell.node, &shell.names, &ctx)?,
        report: Outbox::create(&shell.node, &shell.names, &ctx)?,
        records: JsonlWriter::append(&records_path)?,
        state_path,
        at_first_tick: None,
    };
    let ticks_in = Inbox::<WorldTick>::create(&shell.node, &shell.names, &ctx)?;
    // Connected to the measurement services of our graph neighbours only (followed as the graph
    // in force changes): the only robots we may fuse. They ring our doorbell, and we ring theirs
    // (the graph is symmetric).
    let shares_in = SenderInboxes::<SharedMeasurement>::create(&shell.names, &ctx);
    let doorbell = Doorbell::create::<SharedMeasurement>(&shell.node, &shell.names, &ctx, me)?;
    shares_in.follow(&shell.node, core.graph_neighbours())?;
    out.share.set_doorbells(&shell.node, core.graph_neighbours())?;
    let graphs_in = Inbox::<DesiredGraph>::create(&shell.node, &shell.names, &ctx)?;
    let acks_in = Inbox::<FaultAck>::create(&shell.node, &shell.names, &ctx)?;
    // Woken only by what the current wait is for: the tick wait by ticks, the share wait by the
    // doorbell, each on its own WaitSet. With both on one, the tick's notification, which the
    // world sends the agents one after another while the first ones already share, woke most
    // agents a second time in their share wait, and neighbours' rings woke them in the tick wait
    // (their measurements are drained once the tick is in). A wake-up of the other wait stays
    // pending and only makes its next wait return at once. Graphs and acks are drained on these
    // wake-ups: the graph in force for tick t is published before WorldTick(t) (the world waits
    // for it), and an ack is needed only at the next tick. Unwoken listeners stay notified, so
    // their senders skip the wake-up syscall.
    let (tick_waitset, share_waitset) = (WaitSetBuilder::new().create::<ipc::Service>()?, WaitSetBuilder::new().create::<ipc::Service>()?);
    let tick_waiter = shell.waiter(&tick_waitset, &[&ticks_in])?;
    let share_waiter = shell.waiter(&share_waitset, &[&doorbell])?;
    let config = AgentConfig { mode: shell.args.mode, deadline: shell.deadline(), bridged: shell.bridged() };
    let mut agent = AgentProtocol::new(core, s.robot_count(), config, Instant::now());
    let share_waiter = if agent.share_wait_yields() { share_waiter.yielding_while_others_run() } else { share_waiter };
    let waits = || tick_waiter.counts().plus(share_waiter.counts());
    carry_out(&mut agent, &mut out, waits)?;
    shell.signal_ready()?;
    // Where a (re)start's time goes: the scenario, node and config; the predecessor's files; the
    // iceoryx2 ports (a service each, one per graph neighbour among them).
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let ready = started.elapsed();
    info!("ready {:.1} ms after start (shell {:.1} ms, restore {:.1} ms, ports {:.1} ms)", ms(ready), ms(shell_up), ms(restored - shell_up), ms(ready - restored));

    let (mut tick_pace, mut shares_pace, mut follow_failures) = (WaitPace::default(), WaitPace::default(), 0u64);
    while let Some(deadline) = agent.poll_timeout() {
        let end = if agent.waiting_for() == Waiting::Tick {
            let end = tick_waiter.wait_until_paced(deadline, &mut tick_pace, || {
                // A restarted neighbour gets our last measurement, and a restarted base station
                // our last status and reports, from the history.
                let _ = (out.share.update_connections(), out.status.update_connections(), out.report.update_connections());
                graphs_in.drain(&ctx, |g| agent.handle_desired_graph(g));
                acks_in.drain(&ctx, |a| agent.handle_fault_ack(a));
                ticks_in.drain(&ctx, |t| agent.handle_world_tick(t));
                if agent.tick_pending() {
                    // The graph in force at this tick was published before it: one that arrived
                    // between the drains above must not be missed.
                    graphs_in.drain(&ctx, |g| agent.handle_desired_graph(g));
                }
                let neighbours = agent.graph_neighbours();
                if let Err(e) = shares_in.follow(&shell.node, neighbours).and_then(|_| out.share.set_doorbells(&shell.node, neighbours)) {
                    follow_failures += 1;
                    if follow_failures.is_power_of_two() {
                        warn!("cannot follow the measurements of every graph neighbour ({follow_failures} failures so far): {e}");
                    }
                }
                // Each look at the followed robots walks their connections (a quarter of an
                // agent's CPU at N = 64 when it ran on every wake-up of this wait): only once
                // a tick is here (before it, none is wanted).
                shares_in.drain_wanted(&ctx, agent.shares_wanted(), |m| agent.take_share(m));
                agent.ready()
            })?;
            shell.heartbeat();
            end
        } else {
            share_waiter.wait_until_paced(deadline, &mut shares_pace, || {
                // A restarted neighbour gets our measurement of this tick from the history.
                let _ = out.share.update_connections();
                // Only the neighbours still missing: the others sent theirs of this tick.
                shares_in.drain_wanted(&ctx, agent.shares_wanted(), |m| agent.take_share(m));
                agent.ready()
            })?
        };
        match end {
            WaitEnd::Terminate => break,
            WaitEnd::Deadline => agent.handle_timeout(Instant::now())?,
            WaitEnd::Ready => agent.advance(Instant::now())?,
        }
        carry_out(&mut agent, &mut out, waits)?;
    }
    out.records.flush()?;
    let (cpu_ms, sleeps) = own_cpu_and_sleeps();
    let (deadline_misses, qp_fallbacks) = (agent.deadline_misses(), agent.core().qp_fallbacks());
    let mut stats = ProcessStats { process: agent_process(robot), deadline_misses, qp_fallbacks, ..Default::default() };
    if let Some((cpu_at, sleeps_at, waits_at)) = out.at_first_tick {
        stats.loop_cpu_ms = Some(cpu_ms - cpu_at);
        stats.loop_sleeps = Some(sleeps - sleeps_at);
        stats.loop_waits = Some(waits().since(waits_at));
    }
    for st in [ticks_in.stats(), shares_in.stats(), doorbell.stats(), graphs_in.stats(), acks_in.stats()] {
        stats.absorb(&st);
    }
    stats.write(shell.run_dir())?;
    Ok(())
}

/// Sends, records and saves what the agent asks for; `waits` are the counts so far of the
/// agent's waits.
fn carry_out(agent: &mut AgentProtocol, out: &mut Outlets, waits: impl Fn() -> WaitCounts) -> Result<(), Box<dyn std::error::Error>> {
    while let Some(o) = agent.poll_output() {
        match o {
            Output::Share { to } => {
                out.at_first_tick.get_or_insert_with(|| {
                    let (cpu_ms, sleeps) = own_cpu_and_sleeps();
                    (cpu_ms, sleeps, waits())
                });
                out.share.send_to(agent.share(), to).map(drop)?
            }
            Output::ShareAgain { to } => {
                let _ = out.share.send_to(agent.share(), to);
            }
            Output::Status => out.status.send(agent.status()).map(drop)?,
            Output::Report(r) => out.report.send(&r).map(drop)?,
            Output::Record(r) => out.records.write(&r).and_then(|_| out.records.flush())?,
            Output::Command(c) => out.command.send(&c).map(drop)?,
            Output::SaveState(st) => save_state(&out.state_path, &st),
        }
    }
    Ok(())
}

/// Reads what a crashed predecessor left, and restores it.
fn restore_after_restart(core: &mut AgentCore, records: &Path, state: &Path) {
    let state_text = std::fs::read_to_string(state).ok();
    let saved = Saved {
        state: state_text.and_then(|text| serde_json::from_str::<AgentState>(&text).map_err(|e| warn!("cannot read {}: {e}; starting fresh", state.display())).ok()),
        last_record: runtime::records::read_last_jsonl::<AgentRecord>(records).ok().flatten(),
    };
    let restored = restore(core, &saved);
    match (restored.state, &saved.state) {
        (Some(true), Some(st)) => info!("restored fault state: {} unacknowledged reports", st.pending.len()),
        (Some(false), _) => warn!("{} belongs to another robot; ignored", state.display()),
        _ => {}
    }
    if let Some(tick) = restored.estimate_of {
        info!("restored the estimate of tick {tick}");
    }
}

/// Saves the agent's state atomically (write, then rename).
fn save_state(path: &Path, st: &AgentState) {
    let tmp = path.with_extension("json.tmp");
    let ok = serde_json::to_vec(st).ok().and_then(|bytes| std::fs::write(&tmp, bytes).ok()).and_then(|_| std::fs::rename(&tmp, path).ok());
    if ok.is_none() {
        warn!("cannot save {}", path.display());
    }
}
