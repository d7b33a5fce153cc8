//! `robot_agent --robot ID`: one robot's process, a thin shell around `robot_agent::agent::AgentCore`
//! speaking the protocol of docs/protocol.md.

use clap::Parser;
use iceoryx2::prelude::*;
use ipc_types::records::{agent_process, data_path, AgentRecord, JsonlWriter, ProcessStats};
use ipc_types::runtime::{init_logging, CommonArgs, Mode, ProcessShell, WaitEnd, WaitPace, STARTUP_REPEAT};
use ipc_types::{AgentStatus, DesiredGraph, Doorbell, FaultAck, FaultReport, Inbox, Outbox, RobotReadings, SenderInboxes, SharedMeasurement, VelocityCommand, WorldTick, WORLD_TICK_FINAL, WORLD_TICK_GRAPH_SEEN, graph_covers_tick};
use robot_agent::agent::{AgentCore, AgentState, GraphInForce, Rows};
use robot_agent::controller::ControlMode;
use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use team_model::graph::bits;
use team_model::sensors::set_members;
use team_model::Graph;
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

/// Realtime mode: how long to wait for neighbours' measurements of a tick.
const REALTIME_SHARE_WAIT: Duration = Duration::from_millis(10);
/// How long to wait for the next tick before checking again (the world may still be starting).
const IDLE_WAIT: Duration = Duration::from_secs(1);

fn main() -> ExitCode {
    init_logging();
    let args = Args::parse();
    ipc_types::runtime::exit_code(&format!("robot_agent {}", args.robot), run(&args))
}

/// The graph a `DesiredGraph` message describes.
pub fn graph_in_force(g: &DesiredGraph) -> GraphInForce {
    let n = g.robot_count as usize;
    let mut graph = Graph::empty(n).unwrap_or_else(|_| Graph::empty(0).expect("empty graph"));
    for i in 0..n {
        for j in bits(g.adjacency[i]).filter(|&j| j > i && j < n) {
            graph.add_edge(i, j);
        }
    }
    GraphInForce { epoch: g.epoch, graph, resources: g.resources[..n].to_vec(), alive: g.alive }
}

/// Adopts `g` if its epoch is newer (converting only then: the base station republishes the
/// graph every tick), and notes the tick it was decided at in `decided` (a start-up graph, sent
/// again by a restarted base station, does not take back a decided one).
fn take_graph(core: &mut AgentCore, decided: &mut Option<u64>, g: &DesiredGraph) {
    if !(g.decided_tick == u64::MAX && decided.is_some_and(|d| d != u64::MAX)) {
        *decided = Some(g.decided_tick);
    }
    if core.would_adopt(g.epoch) {
        core.adopt_graph(graph_in_force(g));
    }
}

fn run(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let started = Instant::now();
    let robot = args.robot;
    let in_team = |s: &team_model::Scenario| {
        if (1..=s.robot_count()).contains(&robot) { Ok(()) } else { Err(format!("--robot {robot} is not in the scenario's team 1..={}", s.robot_count())) }
    };
    let mut shell = ProcessShell::start_checked(&args.common, &agent_process(robot), in_team)?;
    let s = shell.scenario.clone();
    let me = args.robot - 1;
    let mut core = AgentCore::new(&s, me)?;
    let ctx = shell.ctx.clone();
    let mut share_out = Outbox::<SharedMeasurement>::create_for_robot(&shell.node, &shell.names, &ctx, me)?;
    let mut command_out = Outbox::<VelocityCommand>::create(&shell.node, &shell.names, &ctx)?;
    let mut status_out = Outbox::<AgentStatus>::create(&shell.node, &shell.names, &ctx)?;
    let mut report_out = Outbox::<FaultReport>::create(&shell.node, &shell.names, &ctx)?;
    let ticks_in = Inbox::<WorldTick>::create(&shell.node, &shell.names, &ctx)?;
    // Connected to the measurement services of our graph neighbours only (followed as the graph
    // in force changes): the only robots we may fuse. They ring our doorbell, and we ring theirs
    // (the graph is symmetric).
    let shares_in = SenderInboxes::<SharedMeasurement>::create(&shell.names, &ctx);
    let doorbell = Doorbell::create::<SharedMeasurement>(&shell.node, &shell.names, &ctx, me)?;
    shares_in.follow(&shell.node, core.graph_neighbours())?;
    share_out.set_doorbells(&shell.node, core.graph_neighbours())?;
    let graphs_in = Inbox::<DesiredGraph>::create(&shell.node, &shell.names, &ctx)?;
    let acks_in = Inbox::<FaultAck>::create(&shell.node, &shell.names, &ctx)?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    // Woken only by what a tick waits for. Graphs and acks are drained on those wake-ups: the
    // graph in force for tick t is published before WorldTick(t) (the world waits for it), and
    // an ack is needed only at the next tick. Unwoken listeners stay notified, so their senders
    // skip the wake-up syscall.
    let waiter = shell.waiter(&waitset, &[&ticks_in, &doorbell])?;
    let records_path = data_path(shell.run_dir(), &format!("{}.jsonl", agent_process(args.robot)));
    let state_path = data_path(shell.run_dir(), &format!("{}.state.json", agent_process(args.robot)));
    restore_after_restart(&mut core, &records_path, &state_path);
    let mut saved_state = core.state();
    let mut records = JsonlWriter::append(&records_path)?;

    let mut status = Box::new(AgentStatus::zeroed());
    status.robot = me as u32;
    status.tick = AgentStatus::HELLO;
    status.healthy_sensors = core.believed_healthy();
    status_out.send(&status)?;
    shell.signal_ready()?;
    info!("ready {:.1} ms after start", started.elapsed().as_secs_f64() * 1e3);

    // Measurements shared by others, by tick (they may arrive before our own WorldTick).
    let mut shared: BTreeMap<u64, Vec<Rows>> = BTreeMap::new();
    let mut share = Box::new(SharedMeasurement::zeroed());
    let mut deadline_misses = 0u64;
    let mut follow_failures = 0u64;
    let mut cpu_ms_at_first_tick: Option<f64> = None;
    let mut input = TickInput::default();
    // decided_tick of the newest graph received.
    let mut graph_decided: Option<u64> = None;
    let lockstep = shell.args.mode == Mode::Lockstep;
    // Across hosts only: the robots our last measurement went to, and when it was last sent
    // (see resend_share_if_due).
    let bridged = shell.bridged();
    let mut share_sent: Option<(u128, Instant)> = None;
    let (mut tick_pace, mut shares_pace) = (WaitPace::default(), WaitPace::default());
    loop {
        input.pending = false;
        let end = waiter.wait_until_paced(Instant::now() + IDLE_WAIT, &mut tick_pace, || {
            // A restarted neighbour gets our last measurement, and a restarted base station our
            // last status and reports, from the history.
            let _ = share_out.update_connections();
            let _ = status_out.update_connections();
            let _ = report_out.update_connections();
            resend_share_if_due(&mut share_out, &share, &mut share_sent);
            graphs_in.drain(&ctx, |g| take_graph(&mut core, &mut graph_decided, g));
            acks_in.drain(&ctx, |a| {
                if a.robot as usize == me {
                    core.acknowledge(a.sensor as usize, a.report_id);
                }
            });
            // Keep the newest tick: in realtime mode an older one is stale.
            ticks_in.drain(&ctx, |t| input.take_if_newer(t, me, s.robot_count()));
            if input.pending {
                // The graph in force at this tick was published before it: one that arrived
                // between the drains above must not be missed.
                graphs_in.drain(&ctx, |g| take_graph(&mut core, &mut graph_decided, g));
            }
            let neighbours = core.graph_neighbours();
            if let Err(e) = shares_in.follow(&shell.node, neighbours).and_then(|_| share_out.set_doorbells(&shell.node, neighbours)) {
                follow_failures += 1;
                if follow_failures.is_power_of_two() {
                    warn!("cannot follow the measurements of every graph neighbour ({follow_failures} failures so far): {e}");
                }
            }
            // Measurements of a tick come only after the tick: drain them once it is here (each
            // look at the followed robots walks their connections, a quarter of an agent's CPU
            // at N = 64 when it ran on every wake-up of this wait).
            if input.pending {
                collect_shares(&shares_in, &ctx, u128::MAX, me, &core, &mut shared);
            }
            // Lockstep: with the graph in force too (across hosts it may come after the tick).
            input.pending && !(lockstep && input.graph_seen && !graph_covers_tick(graph_decided, input.tick))
        })?;
        shell.heartbeat();
        match end {
            WaitEnd::Terminate => break,
            WaitEnd::Deadline if !input.pending => {
                // Until the first tick, re-announce: a world that started after our hello still
                // hears us. Later a quiet spell means the world is held (e.g. by a paused
                // recorder); repeating the last status would only duplicate it on the wire and
                // in the recording.
                if status.tick == AgentStatus::HELLO {
                    status_out.send(&status)?;
                }
                continue;
            }
            WaitEnd::Deadline => {
                deadline_misses += 1;
                warn!("tick {}: the graph in force did not arrive (newest decided at tick {graph_decided:?}); going on with epoch {}", input.tick, core.epoch());
            }
            WaitEnd::Ready => {}
        }
        if !input.pending {
            continue;
        }
        if input.last {
            info!("final tick {}: flushing records", input.tick);
            break;
        }
        let t = input.tick;
        cpu_ms_at_first_tick.get_or_insert_with(|| ipc_types::records::own_resource_usage().0);
        let poses = &input.poses[..];
        let own = core.observe_own(t, input.own.sensors_with_data, input.own.values());
        share.robot = me as u32;
        share.tick = t;
        share.epoch = core.epoch();
        share.set_rows(own.sensors, &own.values)?;
        // Fusion is symmetric (same graph, alive set and poses on both ends), so the robots we
        // expect measurements from are the ones that expect ours: wake only those.
        let expected = core.fused_neighbours(poses);
        let expected_mask = expected.iter().fold(0u128, |m, &j| m | 1u128 << j);
        share_out.send_to(&share, expected_mask)?;
        share_sent = bridged.then(|| (expected_mask, Instant::now()));
        let wait = match shell.args.mode {
            Mode::Lockstep => shell.deadline(),
            Mode::Realtime => REALTIME_SHARE_WAIT,
        };
        let end = waiter.wait_until_paced(Instant::now() + wait, &mut shares_pace, || {
            // A restarted neighbour gets our measurement of this tick from the history.
            let _ = share_out.update_connections();
            resend_share_if_due(&mut share_out, &share, &mut share_sent);
            let heard = |shared: &BTreeMap<u64, Vec<Rows>>| shared.get(&t).map_or(0, |v| v.iter().fold(0u128, |m, r| m | 1u128 << r.robot));
            // Only the neighbours still missing: the others sent theirs of this tick.
            let missing = expected_mask & !heard(&shared);
            collect_shares(&shares_in, &ctx, missing, me, &core, &mut shared);
            expected_mask & !heard(&shared) == 0
        })?;
        if end == WaitEnd::Terminate {
            break;
        }
        let mut this_tick = shared.remove(&t).unwrap_or_default();
        shared.retain(|&k, _| k > t);
        this_tick.retain(|r| expected.contains(&r.robot));
        this_tick.sort_by_key(|r| r.robot); // fuse in a fixed order: lockstep runs are reproducible
        if end == WaitEnd::Deadline && shell.args.mode == Mode::Lockstep {
            deadline_misses += 1;
            warn!("tick {t}: missing measurements from {:?}", expected.iter().filter(|j| !this_tick.iter().any(|r| r.robot == **j)).map(|j| j + 1).collect::<Vec<_>>());
        }
        let out = core.finish_tick(t, poses, &own, &this_tick);
        let state = core.state();
        if state != saved_state {
            save_state(&state_path, &state);
            saved_state = state;
        }

        for r in &out.reports {
            report_out.send(&FaultReport { robot: me as u32, sensor: r.sensor as u32, detected_tick: r.detected_tick, report_id: r.report_id })?;
            info!("reported failure of sensor {} (first silent at tick {}), report {}", r.sensor + 1, r.detected_tick, r.report_id);
        }
        // Recorded (to the page cache) before the command: a crash after the world moved on
        // loses no tick of the record, and a restarted agent finds its latest estimate.
        records.write(&AgentRecord {
            tick: t,
            robot: args.robot,
            epoch: core.epoch(),
            healthy_sensors: set_members(core.believed_healthy()).map(|k| k + 1).collect(),
            oho: out.oho,
            lambda_min: if out.lambda_min.is_finite() { out.lambda_min } else { 0.0 },
            estimate: core.estimate().iter().cloned().collect(),
            neighbours_heard: bits(out.neighbours_heard).map(|j| j + 1).collect(),
            qp_mode: match out.mode {
                ControlMode::Nominal => "nominal",
                ControlMode::FcbfSlack => "fcbf_slack",
                ControlMode::Stopped => "stopped",
            }
            .into(),
        })?;
        records.flush()?;
        command_out.send(&VelocityCommand { robot: me as u32, tick: t, v: out.v, omega: out.omega, epoch: core.epoch() })?;
        status.tick = t;
        status.epoch = core.epoch();
        status.healthy_sensors = core.believed_healthy();
        status.oho = out.oho as u8;
        status.qp_fallback = (out.mode != ControlMode::Nominal) as u8;
        status.lambda_min = if out.lambda_min.is_finite() { out.lambda_min } else { 0.0 };
        status.neighbours_heard = out.neighbours_heard;
        status.set_estimate(core.estimate().as_slice())?;
        status.unacked_reports = core.unacked_reports() as u32;
        status_out.send(&status)?;
    }
    records.flush()?;
    let loop_cpu_ms = cpu_ms_at_first_tick.map(|at_start| ipc_types::records::own_resource_usage().0 - at_start);
    let mut stats = ProcessStats { process: agent_process(args.robot), deadline_misses, qp_fallbacks: core.qp_fallbacks(), loop_cpu_ms, ..Default::default() };
    for st in [ticks_in.stats(), shares_in.stats(), doorbell.stats(), graphs_in.stats(), acks_in.stats()] {
        stats.absorb(&st);
    }
    stats.write(shell.run_dir())?;
    Ok(())
}

/// What an agent needs of a WorldTick, copied out of the sample: the team's poses and its own
/// readings (a whole WorldTick is 68 KiB, and every agent used to copy it every tick).
#[derive(Default)]
struct TickInput {
    /// A tick was taken since the last reset.
    pending: bool,
    tick: u64,
    /// The world's final tick: flush and exit.
    last: bool,
    /// The world had the graph in force at this tick when it sent it (`WORLD_TICK_GRAPH_SEEN`).
    graph_seen: bool,
    poses: Vec<[f64; 3]>,
    own: RobotReadings,
}

impl TickInput {
    /// Takes `t` unless a newer tick (or the final one) is already pending.
    fn take_if_newer(&mut self, t: &WorldTick, me: usize, robots: usize) {
        let is_final = t.flags & WORLD_TICK_FINAL != 0;
        if self.pending && !(t.tick > self.tick || is_final) {
            return;
        }
        self.pending = true;
        self.tick = t.tick;
        self.last = is_final;
        self.graph_seen = t.flags & WORLD_TICK_GRAPH_SEEN != 0;
        self.poses.clear();
        self.poses.extend_from_slice(&t.poses[..robots]);
        self.own = t.readings[me];
    }
}

/// After a crash: the saved fault-detection state and unacknowledged reports, and the last
/// recorded estimate (the filter restarts from it with the prior covariance).
fn restore_after_restart(core: &mut AgentCore, records: &std::path::Path, state: &std::path::Path) {
    if let Ok(text) = std::fs::read_to_string(state) {
        match serde_json::from_str::<AgentState>(&text) {
            Ok(st) if core.restore(&st) => info!("restored fault state: {} unacknowledged reports", st.pending.len()),
            Ok(_) => warn!("{} belongs to another robot; ignored", state.display()),
            Err(e) => warn!("cannot read {}: {e}; starting fresh", state.display()),
        }
    }
    if let Ok(Some(last)) = ipc_types::records::read_last_jsonl::<AgentRecord>(records) {
        if core.restore_estimate(last.tick, &last.estimate) {
            info!("restored the estimate of tick {}", last.tick);
        }
    }
}

/// Saves the agent's state atomically (write, then rename).
fn save_state(path: &std::path::Path, st: &AgentState) {
    let tmp = path.with_extension("json.tmp");
    let ok = serde_json::to_vec(st).ok().and_then(|bytes| std::fs::write(&tmp, bytes).ok()).and_then(|_| std::fs::rename(&tmp, path).ok());
    if ok.is_none() {
        warn!("cannot save {}", path.display());
    }
}

/// Across hosts (`sent` is kept only there), sends our last measurement again if it went out
/// more than [`STARTUP_REPEAT`] ago (to the robots it went to): a neighbour on another host whose tunnel bridged our
/// measurement service only after we sent it (at start-up) would otherwise wait for it until
/// the deadline, and hold the tick. Receivers keep one measurement per robot and tick.
fn resend_share_if_due(share_out: &mut Outbox<SharedMeasurement>, share: &SharedMeasurement, sent: &mut Option<(u128, Instant)>) {
    if let Some((mask, at)) = sent.as_mut().filter(|(_, at)| at.elapsed() >= STARTUP_REPEAT) {
        let _ = share_out.send_to(share, *mask);
        *at = Instant::now();
    }
}

/// Files the shared measurements of the followed robots in `from` by tick, dropping ones whose
/// rows do not match their sensors.
fn collect_shares(inbox: &SenderInboxes<SharedMeasurement>, ctx: &ipc_types::ValidationContext, from: u128, me: usize, core: &AgentCore, shared: &mut BTreeMap<u64, Vec<Rows>>) {
    inbox.drain_from(ctx, from, |m| {
        let robot = m.robot as usize;
        if robot == me || core.rows_for(m.sensors) != m.values().len() {
            return;
        }
        let list = shared.entry(m.tick).or_default();
        if !list.iter().any(|r| r.robot == robot) {
            list.push(Rows { robot, sensors: m.sensors, values: m.values().to_vec() });
        }
    });
}
