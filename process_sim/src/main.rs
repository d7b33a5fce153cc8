//! `process_sim`: the world process. A thin shell around `process_sim::world::World` speaking the
//! protocol of docs/protocol.md: publish each tick, wait (lockstep) for every live agent's
//! command and the base station's decision for the tick, step.

use clap::Parser;
use iceoryx2::prelude::*;
use runtime::records::{data_path, JsonlWriter, LatencySummary, ProcessStats, WorldRecord, WORLD_PROCESS};
use runtime::shell::{init_logging, CommonArgs, Mode, ProcessShell};
use runtime::wait::{WaitEnd, WaitPace};
use ipc_types::{AgentStatus, DesiredGraph, RecorderProgress, VelocityCommand, WorldTick, WorldTruth, WORLD_TICK_FINAL, WORLD_TICK_GRAPH_SEEN, graph_covers_tick};
use runtime::{Inbox, Outbox};
use process_sim::barrier::TickBarrier;
use process_sim::recorder_gate::RecorderGate;
use process_sim::world::World;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tracing::{info, warn};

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

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let mut shell = ProcessShell::start(&args.common, WORLD_PROCESS)?;
    let s = shell.scenario.clone();
    let n = s.robot_count();
    let everyone = team_model::graph::all_robots(n);
    let mut world = World::from_scenario(&s)?;
    let mut tick_out = Outbox::<WorldTick>::create(&shell.node, &shell.names, &shell.ctx)?;
    let mut truth_out = Outbox::<WorldTruth>::create(&shell.node, &shell.names, &shell.ctx)?;
    let commands = Inbox::<VelocityCommand>::create(&shell.node, &shell.names, &shell.ctx)?;
    let graphs = Inbox::<DesiredGraph>::create(&shell.node, &shell.names, &shell.ctx)?;
    let recorder_progress = Inbox::<RecorderProgress>::create(&shell.node, &shell.names, &shell.ctx)?;
    let mut recorder = RecorderGate::default();
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let mut records = JsonlWriter::append(&data_path(shell.run_dir(), "world.jsonl"))?;
    shell.signal_ready()?;

    // Start-up: every agent's hello and the base station's first graph.
    let ctx = shell.ctx.clone();
    let mut hello = 0u128;
    let mut alive = everyone;
    let mut decided: Option<u64> = None; // decided_tick of the newest graph; u64::MAX = "before tick 0"
    let startup = Instant::now() + Duration::from_secs(args.startup_timeout_s);
    // Statuses matter only for the hellos: the inbox closes after start-up, so the agents'
    // statuses of every tick do not wake the world.
    let statuses = Inbox::<AgentStatus>::create(&shell.node, &shell.names, &shell.ctx)?;
    let startup_waiter = shell.waiter(&waitset, &[&commands, &statuses, &graphs])?;
    let end = startup_waiter.wait_until(startup, || {
        statuses.drain(&ctx, |m| {
            if m.tick == AgentStatus::HELLO {
                hello |= 1u128 << m.robot;
            }
        });
        graphs.drain(&ctx, |g| {
            alive = g.alive;
            decided = Some(g.decided_tick);
        });
        recorder_progress.drain(&ctx, |p| recorder.receive(p, None));
        hello & everyone == everyone && decided.is_some()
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
        WaitEnd::Ready => info!("all {n} agents and the base station are up"),
        WaitEnd::Terminate => return Ok(()),
        WaitEnd::Deadline => return Err(format!("start-up timed out: agents up {hello:b}, base station graph {}", decided.is_some()).into()),
    }

    let ticks = s.file.team.ticks;
    let period = Duration::from_secs_f64(s.file.team.time_step);
    let mut deadline_misses = 0u64;
    let mut late_ticks = 0u64;
    let mut msg = Box::new(WorldTick::zeroed());
    let mut truth = Box::new(WorldTruth::zeroed());
    let started = Instant::now();
    let mut tick_times_us = Vec::with_capacity(ticks as usize);
    let mut tick_pace = WaitPace::default();
    for t in 0..ticks {
        let tick_started = Instant::now();
        let readings = world.sense();
        // Lockstep: the base station's graph of tick t-1 (of start-up, for tick 0) is in force
        // at tick t; say whether we had it, so agents across hosts wait for it.
        let graph_seen = graph_covers_tick(decided, t);
        fill_tick(&mut msg, &world, &readings, s.drones.unwrap_or(0), alive, if graph_seen { WORLD_TICK_GRAPH_SEEN } else { 0 })?;
        truth.tick = t;
        truth.time_s = world.time();
        truth.set_state(world.state().as_slice())?;
        truth_out.send(&truth)?;
        tick_out.send(&msg)?;
        records.write(&WorldRecord { tick: t, time_s: world.time(), state: world.state().iter().cloned().collect(), poses: world.poses().to_vec() })?;

        let mut barrier = TickBarrier::new(t);
        let tick_deadline = match shell.args.mode {
            Mode::Lockstep => Instant::now() + shell.deadline(),
            Mode::Realtime => started + period * (t as u32 + 1),
        };
        let end = waiter.wait_until_paced(tick_deadline, &mut tick_pace, || {
            // A restarted agent gets this tick from the history.
            let _ = tick_out.update_connections();
            commands.drain(&ctx, |c| {
                if barrier.command(c.robot, c.tick) {
                    let _ = world.command(c.robot as usize, c.tick, c.v, c.omega);
                }
            });
            graphs.drain(&ctx, |g| {
                alive = g.alive;
                decided = Some(g.decided_tick);
            });
            recorder_progress.drain(&ctx, |p| recorder.receive(p, Some(t)));
            shell.args.mode == Mode::Lockstep && barrier.complete(alive, decided, recorder.allows(t + 1))
        })?;
        match end {
            WaitEnd::Terminate => break,
            WaitEnd::Deadline if shell.args.mode == Mode::Lockstep => {
                deadline_misses += 1;
                if barrier.missing(alive) != 0 || !graph_covers_tick(decided, t + 1) {
                    warn!("tick {t}: deadline passed; missing commands from {:?}, base station at {:?}", missing(barrier.missing(alive)), decided);
                }
                if !recorder.allows(t + 1) {
                    warn!("tick {t}: deadline passed; the recorder has received ticks only up to {:?}; no longer waiting for it", recorder.waiting_for().and_then(|n| n.checked_sub(1)));
                    recorder.give_up();
                }
            }
            WaitEnd::Deadline if barrier.missing(alive) != 0 => late_ticks += 1,
            _ => {}
        }
        tick_times_us.push(tick_started.elapsed().as_secs_f64() * 1e6);
        world.step();
        shell.heartbeat();
    }
    let loop_s = started.elapsed().as_secs_f64();
    let readings = world.sense();
    fill_tick(&mut msg, &world, &readings, s.drones.unwrap_or(0), alive, WORLD_TICK_FINAL)?;
    tick_out.send(&msg)?;
    records.flush()?;
    let tick_latency_us = Some(LatencySummary::from_samples(tick_times_us, loop_s));
    let mut stats = ProcessStats { process: WORLD_PROCESS.into(), deadline_misses, tick_latency_us, late_ticks, ..Default::default() };
    for st in [commands.stats(), statuses_stats, graphs.stats(), recorder_progress.stats()] {
        stats.absorb(&st);
    }
    stats.invalid += recorder.implausible();
    stats.write(shell.run_dir())?;
    info!("world finished at tick {} ({} deadline misses)", world.tick(), deadline_misses);
    Ok(())
}

fn missing(mask: u128) -> Vec<usize> {
    team_model::graph::bits(mask).map(|i| i + 1).collect()
}

fn fill_tick(msg: &mut WorldTick, world: &World, readings: &[process_sim::world::Readings], drones: usize, alive: u128, flags: u32) -> Result<(), ipc_types::InvalidMessage> {
    msg.tick = world.tick();
    msg.time_s = world.time();
    msg.robot_count = readings.len() as u32;
    msg.drone_count = drones as u32;
    msg.flags = flags;
    msg.alive = alive;
    for (i, (r, p)) in readings.iter().zip(world.poses()).enumerate() {
        msg.poses[i] = *p;
        msg.readings[i].set(r.sensors, &r.rows)?;
    }
    Ok(())
}
