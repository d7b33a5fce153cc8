//! The control-loop benchmark.
//!
//! 1. The whole process set (`resmon run`: world, N agents, base station) on generated scenarios
//!    with the paper's process, in lockstep: ticks per second and the world's tick latency
//!    (publishing a tick → every command and the base station's graph of that tick), CPU per
//!    agent and tick, peak resident memory of each kind of process, and the shared memory of
//!    the run's files in /dev/shm (sampled while it runs).
//! 2. The same team in realtime mode at 1/time_step (30 Hz): the CPU share of an agent with
//!    nothing to do but its per-tick work.
//! 3. The pieces of one tick, in this process: the world's sense + `fill_tick` + step, the
//!    WorldTick fan-out (one 68 KiB publish, N receives, each taken by an agent's
//!    `AgentProtocol`), the measurement fan-out (each robot's publisher to the robots that follow
//!    it, its neighbours in the initial graph, validated), each agent's Kalman predict + update,
//!    its FCBF QP, and its whole `AgentCore::finish_tick`. They are timed right before and right
//!    after each lockstep run and summarised together, so that the ceiling they predict is the
//!    machine's around the run, not in one moment of it; the two computations are printed apart.
//!
//! An agent's CPU per tick is the CPU time of its loop, from its first tick to its exit
//! (getrusage, `loop_cpu_ms` in its stats file), divided by the ticks.

use super::stats::{human_bytes, text_table, Percentiles};
use super::{sys, BenchError, PrefixGuard};
use runner::RunArgs;
use runtime::records::{agent_process, data_path, ProcessStats, BASE_STATION_PROCESS, RECORDER_PROCESS, WORLD_PROCESS};
use runtime::shell::{validation_context, Mode};
use runtime::wait::WaitCounts;
use ipc_types::{iceoryx2_file_prefix, SharedMeasurement, WorldTick};
use runtime::{Doorbell, Inbox, Outbox, SenderInboxes};
use nalgebra::{DMatrix, DVector};
use robot_agent::agent::{all_robots, fcbf_controller, kalman_filter, measurement_std, AgentCore, Rows};
use robot_agent::protocol::{AgentConfig, AgentProtocol};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use team_model::linalg::stack_rows;
use team_model::scenario::RobotSpec;
use team_model::sensors::set_members;
use team_model::Scenario;
use super::plot::{log_bounds, plot_error};
use plotters::coord::combinators::IntoLogRange;
use plotters::prelude::*;
use reports::plotting::{register_fonts, FONT};

/// Team sizes of a full run.
pub const DEFAULT_ROBOTS: [usize; 4] = [9, 16, 32, 64];
/// Lockstep ticks per team size (full / quick). 2000: with 500, start-up transients and the
/// machine's occasional stalls moved the 9-robot rate by a quarter between runs.
pub const DEFAULT_TICKS: u64 = 2000;
pub const QUICK_TICKS: u64 = 60;
/// Realtime ticks (full: 10 s at 30 Hz / quick: 1 s).
pub const DEFAULT_REALTIME_TICKS: u64 = 300;
pub const QUICK_REALTIME_TICKS: u64 = 30;
/// Repetitions of each in-process piece (full / quick).
pub const DEFAULT_PIECE_ITERATIONS: usize = 200;
pub const QUICK_PIECE_ITERATIONS: usize = 20;
/// Smallest grid spacing of a generated team (m).
pub const MIN_SPACING: f64 = 0.25;
/// Largest grid spacing: keeps every pair's distance clear of Δ = 0.8 m (0.35·√5 ≈ 0.78).
const MAX_SPACING: f64 = 0.35;
/// Distance of the outermost robots from the arena walls (m).
const WALL_MARGIN: f64 = 0.2;
/// How often the sampler looks at /dev/shm at most. The services' files live as long as the
/// run, so a slow sampler sees their peak.
const SAMPLE_PERIOD: Duration = Duration::from_millis(50);
/// ... and at least this many times its last scan's duration apart: the benchmark must not take
/// the CPU it measures (a 64-robot run has thousands of files, a scan takes milliseconds, and
/// scans every 50 ms took 5 % of the machine's samples in a perf profile of the run).
const SAMPLE_DUTY_INVERSE: u32 = 100;

/// `resmon bench loop`.
#[derive(Debug, Clone, clap::Args)]
pub struct LoopBenchArgs {
    /// N = 9 only, short runs, few piece repetitions (CI: checks that every figure is produced).
    #[arg(long)]
    pub quick: bool,
    /// Output directory for loop.csv, loop_pieces.csv, loop_memory.csv, loop.png and the runs.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Team sizes, comma-separated (default 9,16,32,64; quick 9).
    #[arg(long, value_delimiter = ',')]
    pub robots: Vec<usize>,
    /// Lockstep ticks per team size (default 2000, quick 60).
    #[arg(long)]
    pub ticks: Option<u64>,
    /// Realtime ticks of the smallest team (default 300 = 10 s, quick 30).
    #[arg(long)]
    pub realtime_ticks: Option<u64>,
    /// Repetitions of each in-process piece timing (default 200, quick 20).
    #[arg(long)]
    pub piece_iterations: Option<usize>,
    /// Directory of process_sim, robot_agent and base_station (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    #[command(flatten)]
    pub cpu_latency: supervisor::cpu_latency::CpuLatencyArg,
    /// Also run the team a host layout spreads (as many robots as its hosts list) across its
    /// simulated hosts (`resmon run --hosts`), in lockstep and in realtime: the cost of crossing
    /// hosts through the zenoh link tunnel, beside the single-host figures of the same team.
    #[arg(long, value_name = "LAYOUT")]
    pub hosts: Option<PathBuf>,
    /// Pass `--spin-us` to every process of the single-host runs (default: the processes' own,
    /// 50 µs); 0 makes every wait block at once, the runtime's behaviour before spinning.
    #[arg(long, value_name = "MICROSECONDS", conflicts_with = "hosts", value_parser = clap::value_parser!(u64).range(0..=runtime::shell::MAX_SPIN_US))]
    pub spin_us: Option<u64>,
    /// Run the single-host runs with `resmon run --rt-priority P` (world, agents and base
    /// station at SCHED_FIFO P; root or RLIMIT_RTPRIO).
    #[arg(long, value_name = "PRIORITY", conflicts_with = "hosts", value_parser = clap::value_parser!(u8).range(1..=supervisor::scheduling::MAX_RT_PRIORITY as i64))]
    pub rt_priority: Option<u8>,
}

/// Peak memory of one run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Memory {
    pub world_rss_kib: u64,
    /// The largest of the agents.
    pub agent_rss_kib: u64,
    pub base_rss_kib: u64,
    /// Most /dev/shm files the run held at once (see [`sys::SharedMemory`]).
    pub shm_files: u64,
    /// Largest sum of the run's /dev/shm file sizes seen while it ran.
    pub shm_bytes: u64,
    /// Largest sum of their allocated (touched) bytes.
    pub shm_allocated_bytes: u64,
}

/// One run of the process set.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopRow {
    pub robots: usize,
    /// "lockstep" or "realtime", with "-hosts" across the simulated hosts of `--hosts`.
    pub mode: &'static str,
    pub ticks: u64,
    pub ticks_per_s: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// Mean over agents of CPU time per tick, from readiness to exit.
    pub cpu_us_per_agent_tick: f64,
    /// Mean over agents of CPU time / wall time of the tick loop.
    pub agent_cpu_share: f64,
    /// False when some agent reported no loop CPU time (it never got a tick): the CPU figures
    /// then include start-up.
    pub cpu_excludes_startup: bool,
    /// Mean over agents of what their waits did per tick, if every agent reported it.
    pub waits_per_agent_tick: Option<WaitsPerTick>,
    /// CPU time per tick of the other processes (whole processes, start-up included), if the
    /// recorder reported it.
    pub others_cpu_us_per_tick: Option<OthersCpu>,
    pub deadline_misses: u64,
    /// Realtime: ticks that ended before every command of the tick had arrived.
    pub late_ticks: u64,
    /// Lockstep: the computation-bound rate the pieces of the same run predict on this machine's
    /// cores ([`predicted_ticks_per_s`]), if they were all timed.
    pub ceiling_ticks_per_s: Option<f64>,
    /// Peak memory (not sampled across hosts: their shared memory is in their namespaces).
    pub memory: Memory,
}

/// CPU time per tick of the processes beside the agents, µs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OthersCpu {
    pub world: f64,
    pub base: f64,
    pub recorder: f64,
}

/// What an agent's waits did per tick, from its first tick on: the messaging cost that the
/// CPU per tick beyond `finish_tick` is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaitsPerTick {
    /// Voluntary context switches: the agent fell asleep (a lockstep tick needs at least one).
    pub sleeps: f64,
    /// `sched_yield`s while spinning or while other processes ran.
    pub yields: f64,
    /// Looks at the inputs (each drains the wait's inboxes).
    pub looks: f64,
}

impl WaitsPerTick {
    /// The mean over `agents` per tick; `None` if one of them did not report its loop.
    fn of(agents: &[ProcessStats], ticks: u64) -> Option<Self> {
        let per = |total: u64| total as f64 / agents.len().max(1) as f64 / ticks.max(1) as f64;
        let (mut sleeps, mut waits) = (0, WaitCounts::default());
        for a in agents {
            sleeps += a.loop_sleeps?;
            waits = waits.plus(a.loop_waits?);
        }
        Some(Self { sleeps: per(sleeps), yields: per(waits.yields), looks: per(waits.looks) })
    }
}

/// One timed piece of a tick.
#[derive(Debug, Clone, PartialEq)]
pub struct PieceRow {
    pub robots: usize,
    pub piece: &'static str,
    /// "per agent" or "per tick" (whole team).
    pub scope: &'static str,
    pub p50_us: f64,
    pub p90_us: f64,
    pub mean_us: f64,
}

/// The timings of one piece of a tick, before they are summarised into a [`PieceRow`].
#[derive(Debug, Clone, PartialEq)]
pub struct PieceSamples {
    pub robots: usize,
    pub piece: &'static str,
    pub scope: &'static str,
    pub samples_us: Vec<f64>,
}

/// What `resmon bench loop` produced.
#[derive(Debug, Clone)]
pub struct LoopReport {
    pub table: String,
    pub rows: Vec<LoopRow>,
    pub pieces: Vec<PieceRow>,
    /// Per team size, the computation per tick (µs) the pieces timed before and after its
    /// lockstep run add up to.
    pub computation_before_after: Vec<(usize, f64, f64)>,
    pub out_dir: PathBuf,
    /// loop.csv, loop_pieces.csv, loop_memory.csv, loop.png.
    pub files: Vec<PathBuf>,
}

/// Runs the benchmark and writes its files.
pub fn run(args: &LoopBenchArgs) -> Result<LoopReport, BenchError> {
    let out_dir = super::output_dir(args.out.as_deref())?.canonicalize().map_err(BenchError::io("cannot resolve the output directory"))?;
    let robots: Vec<usize> = if !args.robots.is_empty() {
        args.robots.clone()
    } else if args.quick {
        vec![9]
    } else {
        DEFAULT_ROBOTS.to_vec()
    };
    let ticks = args.ticks.unwrap_or(if args.quick { QUICK_TICKS } else { DEFAULT_TICKS });
    let realtime_ticks = args.realtime_ticks.unwrap_or(if args.quick { QUICK_REALTIME_TICKS } else { DEFAULT_REALTIME_TICKS });
    let piece_iterations = args.piece_iterations.unwrap_or(if args.quick { QUICK_PIECE_ITERATIONS } else { DEFAULT_PIECE_ITERATIONS });
    if ticks == 0 || realtime_ticks == 0 || piece_iterations == 0 {
        return Err(BenchError::Argument("--ticks, --realtime-ticks and --piece-iterations must be at least 1".into()));
    }
    for &n in &robots {
        if !(2..=ipc_types::MAX_ROBOTS).contains(&n) {
            return Err(BenchError::Argument(format!("--robots {n}: a team has 2..={} robots", ipc_types::MAX_ROBOTS)));
        }
    }
    if args.spin_us.is_some() && args.hosts.is_some() {
        return Err(BenchError::Argument("--spin-us applies to single-host runs only; it cannot be combined with --hosts".into()));
    }
    if let Some(p) = args.rt_priority {
        if args.hosts.is_some() {
            return Err(BenchError::Argument("--rt-priority applies to single-host runs only; it cannot be combined with --hosts".into()));
        }
        supervisor::scheduling::check_rt_priority(p).map_err(|e| BenchError::Argument(format!("--rt-priority: {e}")))?;
    }
    let bin_dir = super::binary_dir(args.bin_dir.as_deref(), "robot_agent")?;
    for needed in ["process_sim", "base_station"] {
        if !bin_dir.join(needed).exists() {
            return Err(BenchError::Missing(format!("{} is missing; build the workspace binaries in this profile first", bin_dir.join(needed).display())));
        }
    }

    // Held for the whole benchmark (the runs' own RunArgs ask for nothing more).
    let latency = args.cpu_latency.hold()?;
    let mut rows = Vec::new();
    let mut pieces = Vec::new();
    let mut computation_before_after = Vec::new();
    let hosts_team = args.hosts.as_deref().map(layout_team_size).transpose()?;
    let mut robots = robots;
    if let Some(n) = hosts_team.filter(|n| !robots.contains(n)) {
        // The single-host figures of the team the layout spreads, to compare with.
        robots.push(n);
    }
    let single_host = match args.spin_us {
        Some(spin_us) => Placement::Launch(spin_launch_file(&out_dir, spin_us)?, args.rt_priority),
        None => Placement::Default(args.rt_priority),
    };
    for &n in &robots {
        let scenario = generated_scenario(n, ticks)?;
        let before = time_piece_samples(&scenario, piece_iterations)?;
        rows.push(run_team(&scenario, Mode::Lockstep, &out_dir, &bin_dir, &single_host)?);
        let after = time_piece_samples(&scenario, piece_iterations)?;
        let computation = |burst: &[PieceSamples]| summarise(&[burst]).map(|rows| computation_parts(&rows, n).1);
        computation_before_after.push((n, computation(&before)?, computation(&after)?));
        pieces.extend(summarise(&[&before, &after])?);
    }
    let smallest = robots.iter().copied().min().unwrap_or(9);
    rows.push(run_team(&generated_scenario(smallest, realtime_ticks)?, Mode::Realtime, &out_dir, &bin_dir, &single_host)?);
    if let (Some(layout), Some(n)) = (args.hosts.as_deref(), hosts_team) {
        if smallest != n {
            rows.push(run_team(&generated_scenario(n, realtime_ticks)?, Mode::Realtime, &out_dir, &bin_dir, &single_host)?);
        }
        let hosts = Placement::Hosts(layout.to_path_buf());
        rows.push(run_team(&generated_scenario(n, ticks)?, Mode::Lockstep, &out_dir, &bin_dir, &hosts)?);
        rows.push(run_team(&generated_scenario(n, realtime_ticks)?, Mode::Realtime, &out_dir, &bin_dir, &hosts)?);
    }

    let cores = sys::core_count();
    for r in rows.iter_mut().filter(|r| r.mode.starts_with("lockstep")) {
        r.ceiling_ticks_per_s = predicted_ticks_per_s(&pieces, r.robots, cores);
    }

    let files = vec![out_dir.join("loop.csv"), out_dir.join("loop_pieces.csv"), out_dir.join("loop_memory.csv"), out_dir.join("loop.png")];
    super::write_file(&files[0], &loop_csv(&rows))?;
    super::write_file(&files[1], &pieces_csv(&pieces))?;
    super::write_file(&files[2], &memory_csv(&rows))?;
    ticks_per_second(&files[3], &rows)?;
    let mut table = format!("resmon bench loop: generated teams with the paper's process, {ticks} lockstep ticks each, realtime {realtime_ticks} ticks\n");
    table.push_str(&super::machine_description());
    let spin = match args.spin_us {
        Some(us) => format!("{us} µs (--spin-us)"),
        None => format!("{} µs (the processes' default)", runtime::shell::DEFAULT_SPIN_US),
    };
    table.push_str(&format!(
        "\n{}\nOPENBLAS_NUM_THREADS={}\nwaits spin before blocking (single host): {spin}\nscheduling (single host): {}\n\n",
        supervisor::cpu_latency::describe(latency.as_ref()),
        std::env::var("OPENBLAS_NUM_THREADS").unwrap_or_else(|_| "unset".into()),
        args.rt_priority.map_or("normal (SCHED_OTHER)".to_string(), |p| format!("world, agents and base station at SCHED_FIFO {p} (--rt-priority)"))
    ));
    table.push_str(&render(&rows, &pieces, &computation_before_after));
    table.push_str(&format!("\nfiles: {}\n", files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>().join(", ")));
    Ok(LoopReport { table, rows, pieces, computation_before_after, out_dir, files })
}

// ---------------------------------------------------------------------------------------------
// Generated scenarios.

/// Grid positions of `n` robots centred in `arena`, row by row; fails if the spacing would be
/// below [`MIN_SPACING`].
pub fn grid_positions(n: usize, arena: [f64; 4]) -> Result<Vec<[f64; 2]>, BenchError> {
    let [x0, x1, y0, y1] = arena;
    let (w, h) = (x1 - x0 - 2.0 * WALL_MARGIN, y1 - y0 - 2.0 * WALL_MARGIN);
    let cols = ((n as f64 * w / h).sqrt().ceil() as usize).clamp(1, n.max(1));
    let rows = n.div_ceil(cols);
    let fit = |span: f64, count: usize| if count > 1 { span / (count - 1) as f64 } else { f64::INFINITY };
    let spacing = MAX_SPACING.min(fit(w, cols)).min(fit(h, rows));
    if spacing < MIN_SPACING {
        return Err(BenchError::Argument(format!("{n} robots do not fit the arena {arena:?} with {MIN_SPACING} m spacing")));
    }
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let left = cx - spacing * (cols - 1) as f64 / 2.0;
    let bottom = cy - spacing * (rows - 1) as f64 / 2.0;
    Ok((0..n).map(|i| [left + spacing * (i % cols) as f64, bottom + spacing * (i / cols) as f64]).collect())
}

/// 1-based sensors of robot `i` (0-based): sensor i mod 5 + 1, and every other robot a second
/// one, so every five consecutive robots carry all five sensor types.
fn sensors_of(i: usize, sensor_types: usize) -> Vec<usize> {
    let mut s = vec![i % sensor_types + 1];
    if i % 2 == 0 {
        let second = (i + 2) % sensor_types + 1;
        if second != s[0] {
            s.push(second);
        }
    }
    s
}

/// The paper's scenario (process, sensors, noise, Δ, arena) with `n` robots on a grid, no
/// failures, `ticks` ticks and the Δ-disk graph of the initial poses.
pub fn generated_scenario(n: usize, ticks: u64) -> Result<Scenario, BenchError> {
    let paper = team_model::embedded::load_scenario(None)?;
    let mut file = paper.file.clone();
    let sensor_types = paper.team.sensor_count();
    file.team.ticks = ticks;
    file.team.initial_edges = None;
    file.failures = Vec::new();
    file.robots = grid_positions(n, file.team.arena)?
        .into_iter()
        .enumerate()
        .map(|(i, [x, y])| RobotSpec { id: i + 1, pose: [x, y, 0.0], sensors: sensors_of(i, sensor_types) })
        .collect();
    Ok(Scenario::from_file(file, &format!("generated {n}-robot scenario"))?)
}

// ---------------------------------------------------------------------------------------------
// Whole-process-set runs.

/// What the sampler thread saw during a run.
#[derive(Debug, Clone, Copy, Default)]
struct Sampled {
    shm_files: u64,
    shm_bytes: u64,
    shm_allocated_bytes: u64,
}

/// Samples the run's /dev/shm files while it runs.
struct Sampler {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<Sampled>,
}

impl Sampler {
    fn start(prefix: &str) -> Result<Self, BenchError> {
        let file_prefix = iceoryx2_file_prefix(prefix)?;
        let stop = Arc::new(AtomicBool::new(false));
        let stop_flag = stop.clone();
        let handle = std::thread::spawn(move || {
            let mut s = Sampled::default();
            while !stop_flag.load(Ordering::Relaxed) {
                let scan = Instant::now();
                let m = sys::shared_memory_of(Path::new("/dev/shm"), &file_prefix);
                s.shm_files = s.shm_files.max(m.files);
                s.shm_bytes = s.shm_bytes.max(m.bytes);
                s.shm_allocated_bytes = s.shm_allocated_bytes.max(m.allocated_bytes);
                sleep_unless_stopped(&stop_flag, SAMPLE_PERIOD.max(scan.elapsed() * SAMPLE_DUTY_INVERSE));
            }
            s
        });
        Ok(Self { stop, handle })
    }

    fn finish(self) -> Sampled {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_default()
    }
}

/// Sleeps for `d`, in steps of [`SAMPLE_PERIOD`], until `stop` is set: a run's end does not wait
/// for a long pause between scans.
fn sleep_unless_stopped(stop: &AtomicBool, d: Duration) {
    let until = Instant::now() + d;
    while !stop.load(Ordering::Relaxed) {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return;
        }
        std::thread::sleep(left.min(SAMPLE_PERIOD));
    }
}

pub(crate) fn read_stats(run_dir: &Path, process: &str) -> Result<ProcessStats, BenchError> {
    let path = data_path(run_dir, &format!("{process}.stats.json"));
    let text = std::fs::read_to_string(&path).map_err(BenchError::io(format!("cannot read {}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| BenchError::Missing(format!("{}: {e}", path.display())))
}

/// The team size a host layout spreads: the robots its hosts list (the generated team's ids
/// are 1..=N, so they must be exactly those).
fn layout_team_size(layout: &Path) -> Result<usize, BenchError> {
    let layout = hosts::layout::HostLayout::load(layout).map_err(|e| BenchError::Argument(format!("--hosts: {e}")))?;
    let ids: std::collections::BTreeSet<u32> = layout.hosts.iter().flat_map(|h| h.robots.iter().copied()).collect();
    let n = ids.len();
    if n < 2 || ids != (1..=n as u32).collect() {
        return Err(BenchError::Argument(format!("--hosts: the layout's hosts must list robots 1..=N with N >= 2, found {ids:?}")));
    }
    Ok(n)
}

/// Where and how a run's processes are launched.
enum Placement {
    /// The embedded launch file, on this host (at this real-time priority, if any).
    Default(Option<u8>),
    /// This launch file, on this host (at this real-time priority, if any).
    Launch(PathBuf, Option<u8>),
    /// Across the simulated hosts of this layout.
    Hosts(PathBuf),
}

/// The embedded launch file with `--spin-us spin_us` for every process, written into `out_dir`.
fn spin_launch_file(out_dir: &Path, spin_us: u64) -> Result<PathBuf, BenchError> {
    let text = supervisor::launch::with_appended_args(runner::DEFAULT_LAUNCH_TOML, |_| true, &["--spin-us".into(), spin_us.to_string()])
        .map_err(|e| BenchError::Argument(format!("--spin-us: {e}")))?;
    let path = out_dir.join(format!("launch-spin-{spin_us}us.toml"));
    super::write_file(&path, &text)?;
    Ok(path)
}

/// Runs the process set once on `scenario`, placed as `placement` says, and collects its figures.
fn run_team(scenario: &Scenario, mode: Mode, out_dir: &Path, bin_dir: &Path, placement: &Placement) -> Result<LoopRow, BenchError> {
    let n = scenario.robot_count();
    let hosts = match placement {
        Placement::Hosts(layout) => Some(layout.as_path()),
        _ => None,
    };
    let launch = match placement {
        Placement::Launch(file, _) => Some(file.clone()),
        _ => None,
    };
    let rt_priority = match placement {
        Placement::Default(p) | Placement::Launch(_, p) => *p,
        Placement::Hosts(_) => None,
    };
    let label = match (mode, hosts.is_some()) {
        (Mode::Lockstep, false) => "lockstep",
        (Mode::Realtime, false) => "realtime",
        (Mode::Lockstep, true) => "lockstep-hosts",
        (Mode::Realtime, true) => "realtime-hosts",
    };
    let run_dir = out_dir.join(format!("run-{label}-{n}"));
    let _ = std::fs::remove_dir_all(&run_dir);
    std::fs::create_dir_all(&run_dir).map_err(BenchError::io(format!("cannot create {}", run_dir.display())))?;
    let scenario_path = out_dir.join(format!("scenario-{n}-robots-{}-ticks.toml", scenario.file.team.ticks));
    super::write_file(&scenario_path, &scenario.to_toml())?;
    let guard = PrefixGuard::new("loop");
    let sampler = Sampler::start(&guard.prefix)?;
    let args = RunArgs {
        scenario: Some(scenario_path),
        mode,
        policy: planner::Policy::Exact,
        out: Some(run_dir.clone()),
        quiet: true,
        launch,
        bin_dir: Some(bin_dir.to_path_buf()),
        prefix: Some(guard.prefix.clone()),
        cpu_latency: Default::default(),
        hosts: hosts.map(Path::to_path_buf),
        faults: None,
        foxglove: None,
        rt_priority,
    };
    let result = hosts::run(&args);
    let sampled = sampler.finish();
    result.map_err(|source| BenchError::Run { robots: n, mode: mode.to_string(), source })?;

    let world = read_stats(&run_dir, WORLD_PROCESS)?;
    let base = read_stats(&run_dir, BASE_STATION_PROCESS)?;
    let agents: Vec<ProcessStats> = (1..=n).map(|i| read_stats(&run_dir, &agent_process(i))).collect::<Result<_, _>>()?;
    let recorder = read_stats(&run_dir, RECORDER_PROCESS).ok();
    let latency = world.tick_latency_us.clone().ok_or_else(|| BenchError::Missing("the world's stats have no tick latency".into()))?;
    // Each agent reports the CPU time of its loop (from its first tick); an agent that never
    // got a tick has none, and then the whole process's time stands in.
    let cpu_excludes_startup = agents.iter().all(|a| a.loop_cpu_ms.is_some());
    let loop_cpu_ns: f64 = agents.iter().map(|a| a.loop_cpu_ms.unwrap_or(a.cpu_ms) * 1e6).sum();
    let ticks = latency.count.max(1);
    let loop_s = if latency.per_second > 0.0 { latency.count as f64 / latency.per_second } else { f64::NAN };
    Ok(LoopRow {
        robots: n,
        mode: label,
        ticks: latency.count,
        ticks_per_s: latency.per_second,
        p50_us: latency.p50_us,
        p90_us: latency.p90_us,
        p99_us: latency.p99_us,
        max_us: latency.max_us,
        cpu_us_per_agent_tick: loop_cpu_ns / 1e3 / n as f64 / ticks as f64,
        agent_cpu_share: loop_cpu_ns / 1e9 / n as f64 / loop_s,
        cpu_excludes_startup,
        waits_per_agent_tick: WaitsPerTick::of(&agents, ticks),
        others_cpu_us_per_tick: recorder.map(|rec| {
            let per_tick = |p: &ProcessStats| p.cpu_ms * 1e3 / ticks as f64;
            OthersCpu { world: per_tick(&world), base: per_tick(&base), recorder: per_tick(&rec) }
        }),
        deadline_misses: world.deadline_misses + base.deadline_misses + agents.iter().map(|a| a.deadline_misses).sum::<u64>(),
        late_ticks: world.late_ticks,
        ceiling_ticks_per_s: None,
        memory: Memory {
            world_rss_kib: world.max_rss_kib,
            agent_rss_kib: agents.iter().map(|a| a.max_rss_kib).max().unwrap_or(0),
            base_rss_kib: base.max_rss_kib,
            shm_files: sampled.shm_files,
            shm_bytes: sampled.shm_bytes,
            shm_allocated_bytes: sampled.shm_allocated_bytes,
        },
    })
}

// ---------------------------------------------------------------------------------------------
// The pieces of one tick, in this process.

fn micros(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

/// Untimed repetitions before the timed ones: first sends connect ports, first solves allocate.
fn warmup_of(iterations: usize) -> usize {
    iterations / 10 + 2
}

fn piece(robots: usize, piece: &'static str, scope: &'static str, samples_us: &[f64]) -> PieceSamples {
    PieceSamples { robots, piece, scope, samples_us: samples_us.to_vec() }
}

/// One row per piece of the first burst, over the samples of that piece in every burst.
pub fn summarise(bursts: &[&[PieceSamples]]) -> Result<Vec<PieceRow>, BenchError> {
    let Some(first) = bursts.first() else { return Ok(Vec::new()) };
    first
        .iter()
        .map(|p| {
            let samples: Vec<f64> = bursts.iter().flat_map(|b| b.iter().filter(|q| q.robots == p.robots && q.piece == p.piece)).flat_map(|q| q.samples_us.iter().copied()).collect();
            let stats = Percentiles::of(&samples).ok_or_else(|| BenchError::Missing(format!("no finite timings of {}", p.piece)))?;
            Ok(PieceRow { robots: p.robots, piece: p.piece, scope: p.scope, p50_us: stats.p50, p90_us: stats.p90, mean_us: stats.mean })
        })
        .collect()
}

/// Times every piece of a tick for `s`'s team, `iterations` times, and summarises them.
pub fn time_pieces(s: &Scenario, iterations: usize) -> Result<Vec<PieceRow>, BenchError> {
    summarise(&[&time_piece_samples(s, iterations)?])
}

/// Times every piece of a tick for `s`'s team, `iterations` times.
pub fn time_piece_samples(s: &Scenario, iterations: usize) -> Result<Vec<PieceSamples>, BenchError> {
    let n = s.robot_count();
    let poses = s.initial_poses();
    let mut out = Vec::new();

    // The world: sense, fill the 68 KiB WorldTick, step.
    let mut world = process_sim::world::World::from_scenario(s).map_err(|e| BenchError::Missing(format!("world: {e}")))?;
    let mut tick = Box::new(WorldTick::zeroed());
    let samples: Vec<f64> = (0..warmup_of(iterations) + iterations)
        .map(|_| {
            let t = Instant::now();
            let readings = world.sense();
            let filled = process_sim::protocol::fill_tick(&mut tick, &world, &readings, s.drones.unwrap_or(0), all_robots(n), 0);
            world.step();
            filled.map(|_| micros(t.elapsed()))
        })
        .collect::<Result<Vec<f64>, _>>()?;
    out.push(piece(n, "world sense + step", "per tick", &samples[warmup_of(iterations)..]));

    // One process holding every connection of the team (a run spreads them over N processes)
    // can hit iceoryx2's per-process limits at large N: then only this piece is missing.
    match time_fanouts(s, &mut tick, iterations) {
        Ok((tick_fanout, share_fanout)) => {
            out.push(piece(n, "WorldTick fan-out (1 → N, copied)", "per tick", &tick_fanout));
            out.push(piece(n, "measurement fan-out (to graph neighbours)", "per tick", &share_fanout));
        }
        Err(e) => eprintln!("warning: N = {n}: the in-process fan-out pieces were not measured: {e}"),
    }

    // Kalman predict + update with the rows of the robot and its neighbours, as in finish_tick.
    let dim = s.team.state_dim();
    let meas_std = measurement_std(s);
    let mut kf_samples = Vec::with_capacity(iterations * n);
    let mut qp_samples = Vec::with_capacity(iterations * n);
    let mut tick_samples = Vec::with_capacity(iterations * n);
    let mut rows_seen = Vec::with_capacity(n);
    for me in 0..n {
        let neighbours: Vec<usize> = s.initial_graph.neighbours(me).collect();
        let blocks: Vec<&DMatrix<f64>> = std::iter::once(me).chain(neighbours.iter().copied()).flat_map(|j| set_members(s.initial_resources[j]).map(|k| s.team.sensor_matrix(k))).collect();
        let h = stack_rows(&blocks, dim);
        rows_seen.push(h.nrows() as f64);
        let z = &h * DVector::from_vec(s.initial_state.clone());
        let mut kf = kalman_filter(s, me)?;
        let u = DVector::from_element(kf.input_dim(), 0.1);
        let mut controller = fcbf_controller(s)?;
        let mut core = AgentCore::new(s, me)?;
        let own_sensors = s.initial_resources[me];
        let own_values = vec![0.0; core.rows_for(own_sensors)];
        let fused: Vec<Rows> = core.fused_neighbours(&poses).into_iter().map(|j| Rows { robot: j, sensors: s.initial_resources[j], values: vec![0.0; core.rows_for(s.initial_resources[j])] }).collect();
        for it in 0..warmup_of(iterations) + iterations {
            let timed = it >= warmup_of(iterations);
            let t = Instant::now();
            kf.predict(&u)?;
            kf.update(&h, &z, meas_std)?;
            let kf_us = micros(t.elapsed());

            let t = Instant::now();
            let outcome = controller.compute(me, &poses, &neighbours)?;
            let qp_us = micros(t.elapsed());
            std::hint::black_box(outcome);

            let t = Instant::now();
            let own = core.observe_own(it as u64, own_sensors, &own_values);
            let done = core.finish_tick(it as u64, &poses, &own, &fused);
            let tick_us = micros(t.elapsed());
            std::hint::black_box(done);
            if timed {
                kf_samples.push(kf_us);
                qp_samples.push(qp_us);
                tick_samples.push(tick_us);
            }
        }
    }
    out.push(piece(n, "Kalman predict + update", "per agent", &kf_samples));
    out.push(piece(n, "FCBF controller (QP)", "per agent", &qp_samples));
    out.push(piece(n, "agent finish_tick (KF + QP + Gramians/OHO)", "per agent", &tick_samples));
    out.push(piece(n, "measurement rows fused per agent (count)", "per agent", &rows_seen));
    Ok(out)
}

/// (WorldTick fan-out, measurement fan-out) timings in µs per tick: one process holds the
/// world's publisher, every agent's publisher and every agent's subscribers (an agent follows
/// its neighbours in the initial graph).
fn time_fanouts(s: &Scenario, tick: &mut WorldTick, iterations: usize) -> Result<(Vec<f64>, Vec<f64>), BenchError> {
    let n = s.robot_count();
    let guard = PrefixGuard::new("pieces");
    let config = ipc_types::iceoryx2_config(&guard.prefix, n as u32)?;
    let names = ipc_types::ServiceNames::new(&guard.prefix)?;
    let ctx = validation_context(s)?;
    let node = runtime::create_node(&config, "bench-pieces")?;
    let mut tick_out = Outbox::<WorldTick>::create(&node, &names, &ctx)?;
    let ticks_in: Vec<Inbox<WorldTick>> = (0..n).map(|_| Inbox::create(&node, &names, &ctx)).collect::<Result<_, _>>()?;
    // Only their WorldTick intake runs here (the deadline is never reached).
    let agent_config = AgentConfig { mode: Mode::Lockstep, deadline: Duration::from_secs(2), bridged: false };
    let mut agents: Vec<AgentProtocol> = (0..n).map(|i| Ok(AgentProtocol::new(AgentCore::new(s, i)?, n, agent_config, Instant::now()))).collect::<Result<_, BenchError>>()?;
    let mut shares_out: Vec<Outbox<SharedMeasurement>> = (0..n).map(|i| Outbox::create_for_robot(&node, &names, &ctx, i)).collect::<Result<_, _>>()?;
    let shares_in: Vec<SenderInboxes<SharedMeasurement>> = (0..n).map(|_| SenderInboxes::create(&names, &ctx)).collect();
    // Each agent's doorbell, rung by the neighbours it follows (never consumed here: a rung
    // doorbell stays rung and the next ring is free, as for an agent that is busy).
    let _doorbells: Vec<Doorbell> = (0..n).map(|i| Doorbell::create::<SharedMeasurement>(&node, &names, &ctx, i)).collect::<Result<_, _>>()?;
    let neighbours: Vec<u128> = (0..n).map(|i| s.initial_graph.neighbours(i).fold(0u128, |m, j| m | 1u128 << j)).collect();
    let edges_twice: usize = neighbours.iter().map(|m| m.count_ones() as usize).sum();
    for ((inbox, out), &mask) in shares_in.iter().zip(shares_out.iter_mut()).zip(&neighbours) {
        inbox.follow(&node, mask)?;
        out.set_doorbells(&node, mask)?;
    }
    let mut shares: Vec<Box<SharedMeasurement>> = Vec::with_capacity(n);
    for (i, r) in tick.readings[..n].iter().enumerate() {
        let mut m = Box::new(SharedMeasurement::zeroed());
        m.robot = i as u32;
        m.set_rows(r.sensors_with_data, r.values())?;
        shares.push(m);
    }

    let mut tick_us = Vec::with_capacity(iterations);
    let mut share_us = Vec::with_capacity(iterations);
    let mut received = 0usize;
    let warmup = warmup_of(iterations);
    for it in 0..warmup + iterations {
        // A newer tick each time: an agent copies out only a tick newer than the one it holds.
        tick.tick = it as u64;
        let t = Instant::now();
        tick_out.send(tick)?;
        for (inbox, agent) in ticks_in.iter().zip(agents.iter_mut()) {
            received += inbox.drain(&ctx, |w| agent.handle_world_tick(w));
        }
        let tick_elapsed = micros(t.elapsed());

        let t = Instant::now();
        for ((out, m), &mask) in shares_out.iter_mut().zip(shares.iter_mut()).zip(&neighbours) {
            m.tick = it as u64;
            // An agent wakes the neighbours it expects (robot_agent: send_to).
            out.send_to(m, mask)?;
        }
        // Each agent takes one measurement per neighbour, as robot_agent does.
        for inbox in &shares_in {
            let mut heard = 0u128;
            received += inbox.drain_wanted(&ctx, u128::MAX, |m| {
                std::hint::black_box(m.values().len());
                heard |= 1u128 << m.robot;
                !heard
            });
        }
        if it >= warmup {
            tick_us.push(tick_elapsed);
            share_us.push(micros(t.elapsed()));
        }
    }
    // Every agent got every tick and the measurement of each neighbour.
    let expected = (warmup + iterations) * (n + edges_twice);
    if received != expected {
        return Err(BenchError::Missing(format!("fan-out delivered {received} of {expected} messages")));
    }
    Ok((tick_us, share_us))
}

// ---------------------------------------------------------------------------------------------
// Output.

/// `ceiling_ticks_per_s` is empty where there is none (realtime rows, untimed pieces), and the
/// wait counts where some agent did not report them.
pub fn loop_csv(rows: &[LoopRow]) -> String {
    let mut s = String::from("robots,mode,ticks_per_s,p50_us,p99_us,cpu_us_per_agent_tick,ceiling_ticks_per_s,sleeps_per_agent_tick,yields_per_agent_tick,looks_per_agent_tick\n");
    for r in rows {
        let ceiling = r.ceiling_ticks_per_s.map(|c| format!("{c:.1}")).unwrap_or_default();
        let waits = r.waits_per_agent_tick.map(|w| format!("{:.2},{:.2},{:.2}", w.sleeps, w.yields, w.looks)).unwrap_or_else(|| ",,".into());
        s.push_str(&format!("{},{},{:.1},{:.1},{:.1},{:.1},{ceiling},{waits}\n", r.robots, r.mode, r.ticks_per_s, r.p50_us, r.p99_us, r.cpu_us_per_agent_tick));
    }
    s
}

/// Targets of a lockstep run: at least this share of its ceiling ...
pub const CEILING_TARGET_SHARE: f64 = 0.6;
/// ... with the 99th percentile tick within this multiple of the median.
pub const TAIL_TARGET_RATIO: f64 = 2.5;
/// Team sizes the targets are set for.
pub const TARGET_ROBOTS: [usize; 2] = [9, 64];

fn pieces_csv(pieces: &[PieceRow]) -> String {
    let mut s = String::from("robots,piece,scope,p50_us,p90_us,mean_us\n");
    for p in pieces {
        s.push_str(&format!("{},\"{}\",{},{:.2},{:.2},{:.2}\n", p.robots, p.piece, p.scope, p.p50_us, p.p90_us, p.mean_us));
    }
    s
}

fn memory_csv(rows: &[LoopRow]) -> String {
    let mut s = String::from("robots,mode,world_rss_kib,agent_rss_kib_max,base_rss_kib,shm_files,shm_bytes,shm_allocated_bytes\n");
    // Across hosts the shared memory is in the hosts' namespaces, not sampled.
    for r in rows.iter().filter(|r| !r.mode.ends_with("-hosts")) {
        let m = &r.memory;
        s.push_str(&format!("{},{},{},{},{},{},{},{}\n", r.robots, r.mode, m.world_rss_kib, m.agent_rss_kib, m.base_rss_kib, m.shm_files, m.shm_bytes, m.shm_allocated_bytes));
    }
    s
}

/// The mean of the piece of team size `n` whose name starts with `name`, if it was timed.
fn piece_mean(pieces: &[PieceRow], n: usize, name: &str) -> Option<f64> {
    pieces.iter().find(|p| p.robots == n && p.piece.starts_with(name)).map(|p| p.mean_us).filter(|v| v.is_finite())
}

/// The computation-bound ceiling: the ticks per second the pieces allow on `cores` CPUs, the
/// tick's serial parts (world, fan-outs) plus N agents' `finish_tick` spread over the cores.
pub fn predicted_ticks_per_s(pieces: &[PieceRow], n: usize, cores: usize) -> Option<f64> {
    let get = |name: &str| piece_mean(pieces, n, name);
    let serial = get("world sense")? + get("WorldTick fan-out")? + get("measurement fan-out")?;
    let agents = get("agent finish_tick")? * n as f64;
    Some(1e6 / (serial + agents / cores.min(n).max(1) as f64))
}

fn render(rows: &[LoopRow], pieces: &[PieceRow], computation_before_after: &[(usize, f64, f64)]) -> String {
    let mut out = String::from("Process set (world + N agents + base station + recorder):\n");
    let share = |r: &LoopRow| r.ceiling_ticks_per_s.map(|c| r.ticks_per_s / c);
    let target = |r: &LoopRow| match (r.mode, share(r)) {
        ("lockstep", Some(x)) if TARGET_ROBOTS.contains(&r.robots) => {
            let met = x >= CEILING_TARGET_SHARE && r.p99_us <= TAIL_TARGET_RATIO * r.p50_us;
            format!("≥ {:.0} % of ceiling, p99 ≤ {TAIL_TARGET_RATIO}× p50: {}", 100.0 * CEILING_TARGET_SHARE, if met { "met" } else { "NOT met" })
        }
        _ => String::new(),
    };
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.robots.to_string(),
                r.mode.into(),
                r.ticks.to_string(),
                format!("{:.1}", r.ticks_per_s),
                r.ceiling_ticks_per_s.map(|c| format!("{c:.0}")).unwrap_or_else(|| "-".into()),
                share(r).map(|x| format!("{:.0} %", 100.0 * x)).unwrap_or_else(|| "-".into()),
                format!("{:.0}", r.p50_us),
                format!("{:.0}", r.p90_us),
                format!("{:.0}", r.p99_us),
                format!("{:.0}", r.max_us),
                format!("{:.1}{}", r.cpu_us_per_agent_tick, if r.cpu_excludes_startup { "" } else { " (incl. start-up)" }),
                format!("{:.2} %", 100.0 * r.agent_cpu_share),
                r.waits_per_agent_tick.map(|w| format!("{:.1} / {:.1} / {:.1}", w.sleeps, w.yields, w.looks)).unwrap_or_else(|| "-".into()),
                r.deadline_misses.to_string(),
                if r.mode.starts_with("realtime") { r.late_ticks.to_string() } else { "-".into() },
                target(r),
            ]
        })
        .collect();
    out.push_str(&text_table(&["N", "mode", "ticks", "ticks/s", "ceiling", "of ceiling", "p50 µs", "p90 µs", "p99 µs", "max µs", "CPU µs/agent/tick", "agent CPU share", "sleeps / yields / looks per agent tick", "deadline misses", "late ticks", "target"], &body));

    out.push_str("\nPeak memory (resident: getrusage max RSS; shared: the run's /dev/shm files, sampled every 50 ms):\n");
    let kib = |k: u64| human_bytes(k as f64 * 1024.0);
    let body: Vec<Vec<String>> = rows
        .iter()
        .filter(|r| !r.mode.ends_with("-hosts"))
        .map(|r| {
            let m = &r.memory;
            let agent_ok = if m.agent_rss_kib < 30 * 1024 { "met" } else { "NOT met" };
            let shm_target = if r.robots == 64 { format!(", shm < 64 MiB: {}", if m.shm_bytes < 64 << 20 { "met" } else { "NOT met" }) } else { String::new() };
            vec![
                r.robots.to_string(),
                r.mode.into(),
                kib(m.world_rss_kib),
                kib(m.agent_rss_kib),
                kib(m.base_rss_kib),
                m.shm_files.to_string(),
                human_bytes(m.shm_bytes as f64),
                human_bytes(m.shm_allocated_bytes as f64),
                format!("agent < 30 MiB: {agent_ok}{shm_target}"),
            ]
        })
        .collect();
    out.push_str(&text_table(&["N", "mode", "world RSS", "agent RSS (max)", "base RSS", "shm files", "shm size", "shm touched", "target"], &body));

    out.push_str("\nPieces of one tick, timed in this process (µs; the last line counts rows):\n");
    let body: Vec<Vec<String>> = pieces.iter().map(|p| vec![p.robots.to_string(), p.piece.into(), p.scope.into(), format!("{:.1}", p.p50_us), format!("{:.1}", p.p90_us), format!("{:.1}", p.mean_us)]).collect();
    out.push_str(&text_table(&["N", "piece", "scope", "p50", "p90", "mean"], &body));

    out.push_str("\nWhere a lockstep tick goes (means; agents' work spread over the cores):\n");
    let cores = sys::core_count();
    let mut ns: Vec<usize> = pieces.iter().map(|p| p.robots).collect();
    ns.dedup();
    for n in ns {
        let mut line = tick_breakdown(rows, pieces, n, cores);
        if let Some((_, before, after)) = computation_before_after.iter().find(|c| c.0 == n) {
            line.push_str(&format!("; the pieces timed right before and after the run add up to {before:.0} and {after:.0} µs of computation per tick"));
        }
        out.push_str(&format!("  N = {n}: {line}\n"));
    }
    out
}

/// The timed computation of one tick for team size `n`: its parts (largest first, in µs CPU per
/// tick), their sum, and the parts that could not be timed (never summed as NaN).
fn computation_parts(pieces: &[PieceRow], n: usize) -> (Vec<(&'static str, f64)>, f64, Vec<&'static str>) {
    let get = |name: &str| piece_mean(pieces, n, name);
    let (kf, qp, whole) = (get("Kalman").unwrap_or(0.0), get("FCBF").unwrap_or(0.0), get("agent finish_tick").unwrap_or(0.0));
    let nf = n as f64;
    let candidates = [
        ("KF", Some(kf * nf)),
        ("QP", Some(qp * nf)),
        ("Gramians/OHO/rest of finish_tick", Some((whole - kf - qp).max(0.0) * nf)),
        ("world", get("world sense")),
        ("WorldTick fan-out", get("WorldTick fan-out")),
        ("measurement fan-out", get("measurement fan-out")),
    ];
    let mut parts: Vec<(&str, f64)> = candidates.iter().filter_map(|&(k, v)| v.map(|v| (k, v))).collect();
    let untimed: Vec<&str> = candidates.iter().filter(|(_, v)| v.is_none()).map(|(k, _)| *k).collect();
    parts.sort_by(|a, b| b.1.total_cmp(&a.1));
    let computation = parts.iter().map(|(_, v)| v).sum();
    (parts, computation, untimed)
}

/// One line of "where a lockstep tick goes" for team size `n`: the timed computation, the
/// agents' measured CPU beside it, and what the computation alone would allow. Pieces that
/// could not be timed are named, never summed as NaN.
fn tick_breakdown(rows: &[LoopRow], pieces: &[PieceRow], n: usize, cores: usize) -> String {
    let (parts, computation, untimed) = computation_parts(pieces, n);
    let whole = piece_mean(pieces, n, "agent finish_tick").unwrap_or(0.0);
    let nf = n as f64;
    let mut line = format!(
        "computation {computation:.0} µs CPU per tick ({}{})",
        parts.iter().map(|(k, v)| format!("{k} {:.0}%", 100.0 * v / computation)).collect::<Vec<_>>().join(", "),
        if untimed.is_empty() { String::new() } else { format!("; not timed: {}", untimed.join(", ")) }
    );
    if let Some(bound) = predicted_ticks_per_s(pieces, n, cores) {
        line.push_str(&format!(", so at most {bound:.0} ticks/s on {cores} cores"));
    }
    if let Some(r) = rows.iter().find(|r| r.robots == n && r.mode == "lockstep") {
        let agents_cpu = r.cpu_us_per_agent_tick * nf;
        line.push_str(&format!(
            "; measured {:.0} ticks/s, with the agents using {agents_cpu:.0} µs CPU per tick: {:.0}% of their CPU goes beyond finish_tick as timed alone (messaging: publish, notify, wake-ups, receive, validation; and computing on caches the other processes evicted)",
            r.ticks_per_s,
            100.0 * (1.0 - whole / r.cpu_us_per_agent_tick).max(0.0),
        ));
        match r.others_cpu_us_per_tick {
            Some(o) => {
                let all = agents_cpu + o.world + o.base + o.recorder;
                let cpu_bound = 1e6 * cores as f64 / all;
                line.push_str(&format!(
                    "; all processes used {all:.0} µs CPU per tick (agents {agents_cpu:.0}, recorder {:.0}, world {:.0}, base station {:.0}; the last three whole processes), which on {cores} cores allows at most {cpu_bound:.0} ticks/s: the loop ran at {:.0}% of what its own CPU allows",
                    o.recorder,
                    o.world,
                    o.base,
                    100.0 * r.ticks_per_s / cpu_bound
                ));
            }
            // world, agents, base station and recorder (the paper launch file's set)
            None => line.push_str(&format!(", and the rest of a tick is {} processes taking turns on {cores} cores across 4 wake-up hops (tick → agents → neighbours → world/base → world)", n + 3)),
        }
    }
    line
}

/// Lockstep ticks per second versus team size, with the targets as dashed marks.
fn ticks_per_second(path: &Path, rows: &[LoopRow]) -> Result<(), BenchError> {
    register_fonts();
    let err = plot_error(path);
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(format!("{e:?}")))?;
    let lockstep: Vec<&LoopRow> = rows.iter().filter(|r| r.mode == "lockstep").collect();
    let n_max = lockstep.iter().map(|r| r.robots).max().unwrap_or(64).max(9) as f64;
    let (y0, y1) = log_bounds(lockstep.iter().flat_map(|r| [Some(r.ticks_per_s), r.ceiling_ticks_per_s]).flatten());
    let mut chart = ChartBuilder::on(&root)
        .caption("lockstep control loop: ticks per second", (FONT, 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..n_max * 1.1, (y0..y1).log_scale())
        .map_err(|e| err(format!("{e:?}")))?;
    chart
        .configure_mesh()
        .x_desc("robots N")
        .y_desc("ticks per second")
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()
        .map_err(|e| err(format!("{e:?}")))?;
    let blue = RGBColor(0, 114, 178);
    let points: Vec<(f64, f64)> = lockstep.iter().map(|r| (r.robots as f64, r.ticks_per_s)).collect();
    chart
        .draw_series(LineSeries::new(points.clone(), blue.stroke_width(2)))
        .map_err(|e| err(format!("{e:?}")))?
        .label("measured")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
    chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, blue.filled()))).map_err(|e| err(format!("{e:?}")))?;
    let red = RGBColor(213, 94, 0);
    let ceiling: Vec<(f64, f64)> = lockstep.iter().filter_map(|r| r.ceiling_ticks_per_s.map(|c| (r.robots as f64, c))).collect();
    chart
        .draw_series(LineSeries::new(ceiling.clone(), red.stroke_width(1)))
        .map_err(|e| err(format!("{e:?}")))?
        .label("computation-bound ceiling (pieces of the same run)")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red.stroke_width(1)));
    let target: Vec<(f64, f64)> = ceiling.iter().filter(|(n, _)| TARGET_ROBOTS.contains(&(*n as usize))).map(|&(n, c)| (n, c * CEILING_TARGET_SHARE)).collect();
    chart
        .draw_series(target.into_iter().map(|p| Cross::new(p, 7, red.stroke_width(2))))
        .map_err(|e| err(format!("{e:?}")))?
        .label(format!("target ({:.0} % of the ceiling)", 100.0 * CEILING_TARGET_SHARE))
        .legend(move |(x, y)| Cross::new((x + 10, y), 5, red.stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(format!("{e:?}")))?;
    root.present().map_err(|e| err(format!("{e:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use team_model::graph::distance;

    #[test]
    fn generated_teams_fit_the_arena_with_the_minimum_spacing_and_are_valid() {
        for n in [9, 16, 32, 64] {
            let s = generated_scenario(n, 10).unwrap();
            assert_eq!(s.robot_count(), n);
            let [x0, x1, y0, y1] = s.file.team.arena;
            let poses = s.initial_poses();
            for p in &poses {
                assert!(p[0] > x0 && p[0] < x1 && p[1] > y0 && p[1] < y1, "{p:?}");
            }
            for i in 0..n {
                for j in i + 1..n {
                    let d = distance([poses[i][0], poses[i][1]], [poses[j][0], poses[j][1]]);
                    assert!(d >= MIN_SPACING - 1e-12, "robots {i} and {j} are {d} m apart");
                    // No pair sits on the Δ-disk boundary, where rounding would decide the edge.
                    assert!((d - s.file.team.communication_range).abs() > 1e-3, "pair at {d}");
                }
            }
            assert!(s.file.failures.is_empty());
            assert_eq!(s.file.team.ticks, 10);
        }
    }

    #[test]
    fn too_many_robots_for_the_arena_is_an_error() {
        let err = grid_positions(128, [-1.6, 1.6, -1.0, 1.0]).unwrap_err().to_string();
        assert!(err.contains("do not fit"), "{err}");
    }

    #[test]
    fn pieces_are_timed_and_finite_for_a_small_team() {
        let s = generated_scenario(9, 10).unwrap();
        let pieces = time_pieces(&s, 3).unwrap();
        assert_eq!(pieces.len(), 7);
        assert!(pieces.iter().all(|p| p.p50_us.is_finite() && p.p50_us >= 0.0 && p.mean_us.is_finite()));
        // The row count is independent of timing: own + neighbours' sensors, 5 rows each (5 drones).
        let rows = pieces.iter().find(|p| p.piece.starts_with("measurement rows")).unwrap();
        let expected: Vec<f64> = (0..9)
            .map(|i| {
                let sensors: u32 = std::iter::once(i).chain(s.initial_graph.neighbours(i)).map(|j| s.initial_resources[j].count_ones()).sum();
                5.0 * sensors as f64
            })
            .collect();
        assert!((rows.mean_us - expected.iter().sum::<f64>() / 9.0).abs() < 1e-9);
        assert!(predicted_ticks_per_s(&pieces, 9, 2).is_some_and(|t| t.is_finite() && t > 0.0));
    }

    #[test]
    fn bursts_are_summarised_over_all_their_samples_per_piece() {
        let samples = |robots, piece, v: &[f64]| PieceSamples { robots, piece, scope: "per agent", samples_us: v.to_vec() };
        let before = vec![samples(9, "agent finish_tick", &[10.0, 20.0]), samples(64, "agent finish_tick", &[50.0])];
        let after = vec![samples(64, "agent finish_tick", &[70.0]), samples(9, "agent finish_tick", &[30.0, 40.0])];
        let rows = summarise(&[&before, &after]).unwrap();
        // One row per piece of the first burst, in its order; the other burst matched by team and name.
        assert_eq!(rows.iter().map(|r| (r.robots, r.mean_us)).collect::<Vec<_>>(), vec![(9, 25.0), (64, 60.0)]);
        assert_eq!(summarise(&[&before]).unwrap().iter().map(|r| r.mean_us).collect::<Vec<_>>(), vec![15.0, 50.0]);
        assert_eq!(summarise(&[]).unwrap(), Vec::new());
        let untimed = summarise(&[&[samples(9, "world sense + step", &[])]]).unwrap_err().to_string();
        assert!(untimed.contains("no finite timings of world sense + step"), "{untimed}");
    }

    #[test]
    fn tick_breakdown_names_untimed_pieces_and_never_prints_nan() {
        let piece = |name: &'static str, mean_us: f64| PieceRow { robots: 64, piece: name, scope: "per agent", p50_us: mean_us, p90_us: mean_us, mean_us };
        let pieces = vec![
            piece("world sense + step", 12.0),
            piece("WorldTick fan-out (1 → N, copied)", f64::NAN),
            piece("measurement fan-out (to graph neighbours)", f64::NAN),
            piece("Kalman predict + update", 20.0),
            piece("FCBF controller (QP)", 60.0),
            piece("agent finish_tick (KF + QP + Gramians/OHO)", 100.0),
        ];
        let line = tick_breakdown(&[], &pieces, 64, 2);
        assert!(!line.contains("NaN"), "{line}");
        assert!(line.contains("not timed: WorldTick fan-out, measurement fan-out"), "{line}");
        // 64 × 100 µs of finish_tick plus 12 µs of world.
        assert!(line.starts_with("computation 6412 µs CPU per tick"), "{line}");
    }

    #[test]
    fn tick_breakdown_says_what_the_processes_own_cpu_allows() {
        let row = |others| LoopRow {
            robots: 2,
            mode: "lockstep",
            ticks: 10,
            ticks_per_s: 2500.0,
            p50_us: 1.0,
            p90_us: 2.0,
            p99_us: 3.0,
            max_us: 4.0,
            cpu_us_per_agent_tick: 100.0,
            agent_cpu_share: 0.1,
            cpu_excludes_startup: true,
            waits_per_agent_tick: None,
            others_cpu_us_per_tick: others,
            deadline_misses: 0,
            late_ticks: 0,
            ceiling_ticks_per_s: None,
            memory: Memory::default(),
        };
        let piece = PieceRow { robots: 2, piece: "agent finish_tick (KF + QP + Gramians/OHO)", scope: "per agent", p50_us: 20.0, p90_us: 20.0, mean_us: 20.0 };
        let line = tick_breakdown(&[row(Some(OthersCpu { world: 50.0, base: 25.0, recorder: 125.0 }))], std::slice::from_ref(&piece), 2, 2);
        // 2 agents × 100 µs + 200 µs of the others = 400 µs per tick: 5,000 ticks/s on 2 cores.
        assert!(line.contains("all processes used 400 µs CPU per tick (agents 200, recorder 125, world 50, base station 25;"), "{line}");
        assert!(line.contains("at most 5000 ticks/s: the loop ran at 50% of what its own CPU allows"), "{line}");
        assert!(line.contains("80% of their CPU goes beyond finish_tick"), "{line}");
        let without = tick_breakdown(&[row(None)], &[piece], 2, 2);
        assert!(!without.contains("all processes") && without.contains("5 processes taking turns"), "{without}");
    }

    #[test]
    fn loop_csv_has_the_documented_header() {
        let row = LoopRow {
            robots: 9,
            mode: "lockstep",
            ticks: 10,
            ticks_per_s: 123.45,
            p50_us: 1.0,
            p90_us: 2.0,
            p99_us: 3.0,
            max_us: 4.0,
            cpu_us_per_agent_tick: 5.0,
            agent_cpu_share: 0.1,
            cpu_excludes_startup: true,
            waits_per_agent_tick: Some(WaitsPerTick { sleeps: 1.25, yields: 20.0, looks: 31.5 }),
            others_cpu_us_per_tick: None,
            deadline_misses: 0,
            late_ticks: 0,
            ceiling_ticks_per_s: Some(400.0),
            memory: Memory::default(),
        };
        let across = LoopRow { mode: "lockstep-hosts", ticks_per_s: 20.0, ..row.clone() };
        assert_eq!(memory_csv(&[row.clone(), across]).lines().count(), 2, "rows across hosts have no memory figures");
        let realtime = LoopRow { mode: "realtime", ceiling_ticks_per_s: None, waits_per_agent_tick: None, ..row.clone() };
        assert_eq!(
            loop_csv(&[row, realtime]),
            "robots,mode,ticks_per_s,p50_us,p99_us,cpu_us_per_agent_tick,ceiling_ticks_per_s,sleeps_per_agent_tick,yields_per_agent_tick,looks_per_agent_tick\n\
             9,lockstep,123.5,1.0,3.0,5.0,400.0,1.25,20.00,31.50\n9,realtime,123.5,1.0,3.0,5.0,,,,\n"
        );
    }

    #[test]
    fn waits_per_tick_are_the_mean_over_agents_and_need_every_agent() {
        let agent = |sleeps, looks| ProcessStats { loop_sleeps: Some(sleeps), loop_waits: Some(WaitCounts { looks, yields: 2 * looks, blocks: sleeps }), ..Default::default() };
        let w = WaitsPerTick::of(&[agent(10, 40), agent(30, 60)], 10).unwrap();
        assert_eq!((w.sleeps, w.yields, w.looks), (2.0, 10.0, 5.0));
        let silent = ProcessStats::default();
        assert_eq!(WaitsPerTick::of(&[agent(10, 40), silent], 10), None, "an agent without a loop leaves the mean undefined");
    }
}
