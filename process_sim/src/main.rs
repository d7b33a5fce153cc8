//! `process_sim`: the world process. It wires iceoryx2 and the world's record to
//! `process_sim::protocol::WorldProtocol`, the rules of docs/protocol.md.

use clap::Parser;
use iceoryx2::prelude::*;
use runtime::records::{data_path, JsonlWriter, WORLD_PROCESS};
use runtime::shell::{init_logging, CommonArgs, ProcessShell};
use runtime::wait::{WaitEnd, WaitPace};
use ipc_types::{AgentStatus, DesiredGraph, RecorderProgress, VelocityCommand, WorldTick, WorldTruth};
use runtime::{Inbox, Outbox};
use process_sim::protocol::{Output, WorldConfig, WorldProtocol};
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(Debug, Parser)]
#[command(name = "process_sim", about = "The resmon world: quadrotor swarm, robot bodies, simulated sensors")]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// How long to wait for every agent and the base station to come up (at most a day:
    /// `Instant + timeout` must not overflow).
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=86_400))]
    startup_timeout_s: u64,
}

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    runtime::shell::exit_code("process_sim", run(&args))
}

/// Where the world's outputs go.
struct Outlets {
    tick: Outbox<WorldTick>,
    truth: Outbox<WorldTruth>,
    records: JsonlWriter,
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let mut shell = ProcessShell::start(&args.common, WORLD_PROCESS)?;
    let config = WorldConfig { mode: shell.args.mode, deadline: shell.deadline(), startup_timeout: Duration::from_secs(args.startup_timeout_s) };
    let mut world = WorldProtocol::new(&shell.scenario, config, Instant::now())?;
    let mut out = Outlets {
        tick: Outbox::create(&shell.node, &shell.names, &shell.ctx)?,
        truth: Outbox::create(&shell.node, &shell.names, &shell.ctx)?,
        records: JsonlWriter::append(&data_path(shell.run_dir(), "world.jsonl"))?,
    };
    let commands = Inbox::<VelocityCommand>::create(&shell.node, &shell.names, &shell.ctx)?;
    let graphs = Inbox::<DesiredGraph>::create(&shell.node, &shell.names, &shell.ctx)?;
    let recorder_progress = Inbox::<RecorderProgress>::create(&shell.node, &shell.names, &shell.ctx)?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    shell.signal_ready()?;

    let ctx = shell.ctx.clone();
    // Statuses matter only for the hellos: the inbox closes after start-up, so the agents'
    // statuses of every tick do not wake the world.
    let statuses = Inbox::<AgentStatus>::create(&shell.node, &shell.names, &shell.ctx)?;
    let startup_waiter = shell.waiter(&waitset, &[&commands, &statuses, &graphs])?;
    let end = startup_waiter.wait_until(world.poll_timeout().unwrap_or_else(Instant::now), || {
        statuses.drain(&ctx, |m| world.handle_status(m));
        graphs.drain(&ctx, |g| world.handle_desired_graph(g));
        recorder_progress.drain(&ctx, |p| world.handle_recorder_progress(p));
        world.ready()
    })?;
    drop(startup_waiter);
    let statuses_stats = statuses.stats();
    drop(statuses);
    // Woken once a tick, by the base station's graph: it decides a tick only with every alive
    // robot's status, and a robot sends its command before its status, so the commands are
    // queued by then (a late one is found on the next look, at most 25 ms later). The recorder
    // wakes the world only when it has fallen behind, which is when the world may wait for it.
    let waiter = shell.waiter(&waitset, &[&graphs, &recorder_progress])?;
    match end {
        WaitEnd::Ready => world.advance(Instant::now()),
        WaitEnd::Terminate => return Ok(()),
        WaitEnd::Deadline => world.handle_timeout(Instant::now())?,
    }

    let mut tick_pace = WaitPace::default();
    while let Some(deadline) = world.begin_tick(Instant::now())? {
        carry_out(&mut world, &mut out)?;
        let end = waiter.wait_until_paced(deadline, &mut tick_pace, || {
            // A restarted agent gets this tick from the history.
            let _ = out.tick.update_connections();
            commands.drain(&ctx, |c| world.handle_command(c));
            graphs.drain(&ctx, |g| world.handle_desired_graph(g));
            recorder_progress.drain(&ctx, |p| world.handle_recorder_progress(p));
            world.ready()
        })?;
        match end {
            WaitEnd::Terminate => break,
            WaitEnd::Deadline => world.handle_timeout(Instant::now())?,
            WaitEnd::Ready => world.advance(Instant::now()),
        }
        shell.heartbeat();
    }
    world.finish(Instant::now())?;
    carry_out(&mut world, &mut out)?;
    out.records.flush()?;
    let mut stats = world.stats();
    for st in [commands.stats(), statuses_stats, graphs.stats(), recorder_progress.stats()] {
        stats.absorb(&st);
    }
    stats.write(shell.run_dir())?;
    Ok(())
}

/// Publishes and records what the world asks for.
fn carry_out(world: &mut WorldProtocol, out: &mut Outlets) -> Result<(), Box<dyn std::error::Error>> {
    while let Some(o) = world.poll_output() {
        match o {
            Output::Truth => out.truth.send(world.truth()).map(drop)?,
            Output::Tick => out.tick.send(world.world_tick()).map(drop)?,
            Output::Record(r) => out.records.write(&r)?,
        }
    }
    Ok(())
}
