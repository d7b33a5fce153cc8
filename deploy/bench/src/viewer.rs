//! `resmon bench viewer`: what a live Foxglove viewer costs the run. The lockstep paper run
//! (`resmon run --foxglove`), with no server, with the server and no viewer, and with viewers of
//! several kinds connected before the loop starts, alternated round by round (the order rotated
//! each round: the machines are shared and noisy, so variants are compared within a round). The
//! viewer is Foxglove's own client library on Node (`tests/clients/live_client.mjs`, installed by
//! `scripts/setup-test-clients.sh`), decoding every message it gets, or stalled.
//!
//! Target (issue 16): the loop's time with a viewer connected within 10 % of its time without.
//! A viewer on the run's own machine takes CPU the loop needs. Two ways to keep it off the loop's
//! wake-ups are measured: the viewer at `SCHED_IDLE` (`layout-idle`: it only gets what the run
//! leaves, as a viewer on another machine would), and the loop at a real-time priority
//! (`resmon run --rt-priority`, the `rt-` variants, when this process may use one), compared
//! with the same run without a viewer.

use crate::control_loop::read_stats;
use crate::stats::text_table;
use crate::{BenchError, PrefixGuard};
use runner::RunArgs;
use runtime::shell::Mode;
use runtime::records::{RECORDER_PROCESS, WORLD_PROCESS};
use std::net::{Ipv4Addr, SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Rounds of a full run, and of `--quick`.
pub const ROUNDS: usize = 10;
pub const QUICK_ROUNDS: usize = 1;
/// The target: loop time with a viewer ÷ loop time without, at most.
pub const TARGET_TIME_RATIO: f64 = 1.10;
/// Where the viewer client is, from the repository's root.
pub const CLIENT_SCRIPT: &str = "tests/clients/live_client.mjs";
/// The `--rt-priority` of the `rt-` variants.
pub const RT_PRIORITY: u8 = 10;
/// The robot whose Δ-disk and estimate the layout shows (the committed layout's).
const LAYOUT_ROBOT: usize = 8;
/// How long the viewer gets to start before the run does: it connects while the processes start.
const CLIENT_HEAD_START: Duration = Duration::from_millis(500);
/// How long a viewer may take to write what it got once the server closed.
const CLIENT_EXIT_WAIT: Duration = Duration::from_secs(10);

#[derive(Debug, Clone, clap::Args)]
pub struct ViewerBenchArgs {
    /// One round of `none`, `stalled` and `layout` (CI: checks that every figure is produced).
    #[arg(long)]
    pub quick: bool,
    /// Rounds; each runs every variant once (default 10, quick 1).
    #[arg(long)]
    pub rounds: Option<usize>,
    /// The variants to run, comma-separated (default all; quick: none, stalled, layout, rt-none,
    /// rt-layout). A variant's baseline (none, or rt-none) is added when missing.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub variants: Vec<Viewer>,
    /// Output directory for viewer.csv, what each viewer reported, and the first round's run
    /// directories (later rounds' are removed once read: a run with its recording is ~14 MB).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The viewer client (default: tests/clients/live_client.mjs of the repository holding this
    /// executable, or of the current directory).
    #[arg(long)]
    pub client: Option<PathBuf>,
    /// Directory of process_sim, robot_agent, base_station and recorder (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

/// What is connected to the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Viewer {
    /// No `--foxglove`.
    None,
    /// `--foxglove`, nobody connected.
    Server,
    /// Subscribed to every channel, then never reads.
    Stalled,
    /// Decodes every message of the channels the layout shows.
    Layout,
    /// The same at `SCHED_IDLE`.
    #[value(name = "layout-idle")]
    LayoutIdle,
    /// Decodes every message of every channel.
    All,
    /// No server, the loop at [`RT_PRIORITY`].
    #[value(name = "rt-none")]
    RtNone,
    /// The `layout` viewer, the loop at [`RT_PRIORITY`].
    #[value(name = "rt-layout")]
    RtLayout,
}

impl Viewer {
    pub const FULL: [Viewer; 8] = [Viewer::None, Viewer::Server, Viewer::Stalled, Viewer::Layout, Viewer::LayoutIdle, Viewer::All, Viewer::RtNone, Viewer::RtLayout];
    pub const QUICK: [Viewer; 5] = [Viewer::None, Viewer::Stalled, Viewer::Layout, Viewer::RtNone, Viewer::RtLayout];

    /// The variants a run measures: `chosen` with their baselines, in the order of
    /// [`Self::FULL`] (when empty: all, or [`Self::QUICK`]), without the `rt-` ones when this
    /// process may not use a real-time priority (the reason is returned).
    pub fn chosen(chosen: &[Viewer], quick: bool) -> (Vec<Viewer>, Option<String>) {
        let all: Vec<Viewer> = if chosen.is_empty() {
            if quick { Self::QUICK.to_vec() } else { Self::FULL.to_vec() }
        } else {
            Self::FULL.iter().copied().filter(|v| chosen.iter().any(|c| c == v || c.baseline() == *v)).collect()
        };
        match supervisor::scheduling::check_rt_priority(RT_PRIORITY) {
            Ok(()) => (all, None),
            Err(e) => (all.iter().copied().filter(|v| !v.rt()).collect(), Some(e.to_string())),
        }
    }

    /// Whether the loop runs at [`RT_PRIORITY`].
    pub fn rt(self) -> bool {
        matches!(self, Viewer::RtNone | Viewer::RtLayout)
    }

    /// The run this one is compared with: the same without a viewer (and without a server).
    pub fn baseline(self) -> Viewer {
        if self == Viewer::RtLayout { Viewer::RtNone } else { Viewer::None }
    }

    pub fn label(self) -> &'static str {
        match self {
            Viewer::None => "none",
            Viewer::Server => "server",
            Viewer::Stalled => "stalled",
            Viewer::Layout => "layout",
            Viewer::LayoutIdle => "layout-idle",
            Viewer::All => "all",
            Viewer::RtNone => "rt-none",
            Viewer::RtLayout => "rt-layout",
        }
    }

    fn what(self) -> &'static str {
        match self {
            Viewer::None => "no server",
            Viewer::Server => "the server, no viewer",
            Viewer::Stalled => "a viewer subscribed to everything, never reading",
            Viewer::Layout => "a viewer decoding the layout's channels",
            Viewer::LayoutIdle => "the same viewer at SCHED_IDLE",
            Viewer::All => "a viewer decoding every channel",
            Viewer::RtNone => "no server, the loop at SCHED_FIFO",
            Viewer::RtLayout => "the layout viewer, the loop at SCHED_FIFO",
        }
    }

    /// Whether the run serves the scene (`--foxglove`).
    pub fn serves(self) -> bool {
        !matches!(self, Viewer::None | Viewer::RtNone)
    }

    /// The client's mode and whether it subscribes to every channel (else the layout's).
    fn client(self) -> Option<(&'static str, bool)> {
        match self {
            Viewer::None | Viewer::Server | Viewer::RtNone => None,
            Viewer::Stalled => Some(("stall", true)),
            Viewer::Layout | Viewer::LayoutIdle | Viewer::RtLayout => Some(("drain", false)),
            Viewer::All => Some(("drain", true)),
        }
    }
}

/// One run.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewerRow {
    pub round: usize,
    pub viewer: Viewer,
    pub ticks_per_s: f64,
    /// The loop's time: ticks ÷ ticks/s.
    pub loop_s: f64,
    /// `loop_s` ÷ that of the same round's [`Viewer::baseline`].
    pub time_ratio: f64,
    pub recorder_cpu_ms: f64,
    /// The viewer's CPU time from its first message on (its start and connection excluded).
    pub viewer_loop_cpu_ms: Option<f64>,
    pub viewer_messages: Option<u64>,
    /// The tick of the first message the viewer got: 0 when it was connected before the loop.
    pub first_tick_seen: Option<u64>,
}

pub struct ViewerReport {
    pub rows: Vec<ViewerRow>,
    pub table: String,
}

/// The CSV header of viewer.csv.
pub const CSV_HEADER: &str = "round,viewer,ticks_per_s,loop_s,time_ratio,recorder_cpu_ms,viewer_loop_cpu_ms,viewer_messages,first_tick_seen";

pub fn run(args: &ViewerBenchArgs) -> Result<ViewerReport, BenchError> {
    let out_dir = super::output_dir(args.out.as_deref())?;
    let bin_dir = super::binary_dir(args.bin_dir.as_deref(), "process_sim")?;
    let client = client_script(args.client.as_deref())?;
    let scenario = team_model::embedded::load_scenario(None)?;
    let all_topics: Vec<String> = recorder::scene::SceneBuilder::new(&scenario).channels().iter().map(|c| c.topic.clone()).collect();
    let layout_topics = recorder::layout::subscribed_topics(scenario.robot_count(), LAYOUT_ROBOT - 1);
    let (variants, no_rt) = Viewer::chosen(&args.variants, args.quick);
    let variants = variants.as_slice();
    let rounds = args.rounds.unwrap_or(if args.quick { QUICK_ROUNDS } else { ROUNDS });
    if rounds == 0 {
        return Err(BenchError::Argument("--rounds must be at least 1".into()));
    }

    let mut rows = Vec::new();
    for round in 1..=rounds {
        let mut order = variants.to_vec();
        order.rotate_left((round - 1) % variants.len());
        let mut of_round = Vec::new();
        for viewer in order {
            let topics = match viewer.client() {
                Some((_, true)) => &all_topics,
                _ => &layout_topics,
            };
            let row = run_one(&out_dir, &bin_dir, &client, round, viewer, topics, scenario.file.team.time_step)?;
            if round > 1 {
                let _ = std::fs::remove_dir_all(run_dir(&out_dir, viewer, round));
            }
            of_round.push(row);
        }
        compare_with_baselines(&mut of_round);
        of_round.sort_by_key(|r| variants.iter().position(|v| *v == r.viewer));
        rows.extend(of_round);
    }
    super::write_file(&out_dir.join("viewer.csv"), &csv(&rows))?;
    let mut table = table(&rows, variants, rounds, scenario.file.team.ticks);
    if let Some(why) = no_rt {
        table += &format!("No rt- variants: {why}\n");
    }
    Ok(ViewerReport { rows, table })
}

/// Sets each run's [`ViewerRow::time_ratio`] from its round's baseline run (`NaN` without one).
fn compare_with_baselines(of_round: &mut [ViewerRow]) {
    let loop_s: Vec<(Viewer, f64)> = of_round.iter().map(|r| (r.viewer, r.loop_s)).collect();
    for r in of_round {
        let base = loop_s.iter().find(|(v, _)| *v == r.viewer.baseline()).map_or(f64::NAN, |(_, s)| *s);
        r.time_ratio = r.loop_s / base;
    }
}

/// The client: `--client`, else [`CLIENT_SCRIPT`] under an ancestor of this executable or of the
/// current directory, with its Node modules installed.
fn client_script(given: Option<&Path>) -> Result<PathBuf, BenchError> {
    let installed = |p: &Path| p.is_file() && p.parent().is_some_and(|d| d.join("node_modules/@foxglove/ws-protocol").is_dir());
    if let Some(p) = given {
        return if installed(p) { Ok(p.to_path_buf()) } else { Err(BenchError::Missing(format!("{}: no such viewer client, or its Node modules are not installed beside it (scripts/setup-test-clients.sh)", p.display()))) };
    }
    let exe = std::env::current_exe().map_err(BenchError::io("cannot find this executable"))?;
    let cwd = std::env::current_dir().map_err(BenchError::io("cannot read the current directory"))?;
    exe.ancestors().chain(cwd.ancestors()).map(|d| d.join(CLIENT_SCRIPT)).find(|p| installed(p)).ok_or_else(|| {
        BenchError::Missing(format!("the viewer client {CLIENT_SCRIPT} with its Node modules was not found above {} or {}: run scripts/setup-test-clients.sh (it needs Node), or pass --client", exe.display(), cwd.display()))
    })
}

/// A port nobody listens on now.
fn free_port() -> Result<u16, BenchError> {
    let l = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).map_err(BenchError::io("cannot find a free port"))?;
    l.local_addr().map(|a| a.port()).map_err(BenchError::io("cannot find a free port"))
}

/// The viewer process; killed if still there when dropped.
struct ClientProcess(Child);

impl ClientProcess {
    fn start(client: &Path, url: &str, out: &Path, mode: &str, topics: &[String], idle: bool) -> Result<Self, BenchError> {
        let mut cmd = Command::new("node");
        cmd.arg(client).arg(url).arg(out).arg(mode).arg(topics.join(",")).stdin(Stdio::null()).stdout(Stdio::null()).stderr(Stdio::null());
        if idle {
            use std::os::unix::process::CommandExt;
            // SAFETY: one async-signal-safe syscall in the child between fork and exec.
            unsafe {
                cmd.pre_exec(|| {
                    let param = libc::sched_param { sched_priority: 0 };
                    if libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    Ok(())
                });
            }
        }
        cmd.spawn().map(ClientProcess).map_err(BenchError::io("cannot start the viewer (node)"))
    }

    /// Waits for the viewer to finish once the server closed; kills it after [`CLIENT_EXIT_WAIT`].
    fn finish(mut self) {
        let deadline = Instant::now() + CLIENT_EXIT_WAIT;
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for ClientProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

fn run_dir(out_dir: &Path, viewer: Viewer, round: usize) -> PathBuf {
    out_dir.join(format!("run-{}-{round}", viewer.label()))
}

fn run_one(out_dir: &Path, bin_dir: &Path, client: &Path, round: usize, viewer: Viewer, topics: &[String], time_step_s: f64) -> Result<ViewerRow, BenchError> {
    let run_dir = run_dir(out_dir, viewer, round);
    let _ = std::fs::remove_dir_all(&run_dir);
    let client_out = out_dir.join(format!("viewer-{}-{round}.json", viewer.label()));
    let _ = std::fs::remove_file(&client_out);
    let addr = viewer.serves().then(free_port).transpose()?.map(|port| SocketAddr::from((Ipv4Addr::LOCALHOST, port)));
    let process = match (viewer.client(), addr) {
        (Some((mode, _)), Some(addr)) => {
            let p = ClientProcess::start(client, &format!("ws://{addr}"), &client_out, mode, topics, viewer == Viewer::LayoutIdle)?;
            std::thread::sleep(CLIENT_HEAD_START);
            Some(p)
        }
        _ => None,
    };
    let guard = PrefixGuard::new("viewer");
    let args = RunArgs {
        scenario: None,
        mode: Mode::Lockstep,
        policy: planner::Policy::Exact,
        out: Some(run_dir.clone()),
        quiet: true,
        launch: None,
        bin_dir: Some(bin_dir.to_path_buf()),
        prefix: Some(guard.prefix.clone()),
        cpu_latency: Default::default(),
        hosts: None,
        faults: None,
        foxglove: addr,
        rt_priority: viewer.rt().then_some(RT_PRIORITY),
    };
    hosts::run(&args).map_err(|source| BenchError::Run { robots: 9, mode: format!("lockstep, viewer {}", viewer.label()), source })?;
    if let Some(p) = process {
        p.finish();
    }
    let world = read_stats(&run_dir, WORLD_PROCESS)?;
    let recorder = read_stats(&run_dir, RECORDER_PROCESS)?;
    let latency = world.tick_latency_us.ok_or_else(|| BenchError::Missing("the world's stats have no tick latency".into()))?;
    let got = std::fs::read_to_string(&client_out).ok().and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    let timing = got.as_ref().map(|g| &g["timing"]);
    let viewer_loop_cpu_ms = got.as_ref().zip(timing).and_then(|(g, t)| Some((g["cpu_us"].as_f64()? - t["first_message_cpu_us"].as_f64()?) / 1e3));
    let viewer_messages = got.as_ref().and_then(|g| g["counts"].as_object()).map(|c| c.values().filter_map(|v| v.as_u64()).sum());
    let first_tick_seen = timing.and_then(|t| t["first_log_time_ns"].as_f64()).map(|ns| (ns / 1e9 / time_step_s).round() as u64);
    Ok(ViewerRow {
        round,
        viewer,
        ticks_per_s: latency.per_second,
        loop_s: latency.count as f64 / latency.per_second,
        time_ratio: f64::NAN,
        recorder_cpu_ms: recorder.cpu_ms,
        viewer_loop_cpu_ms,
        viewer_messages,
        first_tick_seen,
    })
}

fn opt<T: ToString>(v: Option<T>) -> String {
    v.map(|v| v.to_string()).unwrap_or_default()
}

fn csv(rows: &[ViewerRow]) -> String {
    let mut s = format!("{CSV_HEADER}\n");
    for r in rows {
        s += &format!(
            "{},{},{:.1},{:.4},{:.4},{:.1},{},{},{}\n",
            r.round,
            r.viewer.label(),
            r.ticks_per_s,
            r.loop_s,
            r.time_ratio,
            r.recorder_cpu_ms,
            opt(r.viewer_loop_cpu_ms.map(|v| format!("{v:.1}"))),
            opt(r.viewer_messages),
            opt(r.first_tick_seen)
        );
    }
    s
}

/// The median of a non-empty sample (the mean of the middle two for an even count).
fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 { s[n / 2] } else { (s[n / 2 - 1] + s[n / 2]) / 2.0 }
}

fn range(v: &[f64]) -> String {
    let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    format!("{lo:.2}–{hi:.2}")
}

fn table(rows: &[ViewerRow], variants: &[Viewer], rounds: usize, ticks: u64) -> String {
    let mut out = format!(
        "resmon bench viewer: the lockstep paper run ({ticks} ticks) with a live Foxglove viewer, {rounds} round(s), each running every variant once in an order rotated per round\n{}\n\n",
        super::machine_description()
    );
    let body: Vec<Vec<String>> = variants
        .iter()
        .map(|&v| {
            let of: Vec<&ViewerRow> = rows.iter().filter(|r| r.viewer == v).collect();
            let tps: Vec<f64> = of.iter().map(|r| r.ticks_per_s).collect();
            let ratios: Vec<f64> = of.iter().map(|r| r.time_ratio).collect();
            let cpu: Vec<f64> = of.iter().filter_map(|r| r.viewer_loop_cpu_ms).collect();
            let msgs: Vec<f64> = of.iter().filter_map(|r| r.viewer_messages.map(|m| m as f64)).collect();
            let first: Vec<u64> = of.iter().filter_map(|r| r.first_tick_seen).collect();
            let (target, met) = if v.baseline() == v || v == Viewer::RtNone {
                ("—".to_string(), "—".to_string())
            } else {
                let m = median(&ratios);
                (format!("≤ {TARGET_TIME_RATIO:.2}"), if m <= TARGET_TIME_RATIO { "yes".into() } else { "**no**".into() })
            };
            vec![
                v.label().into(),
                v.what().into(),
                format!("{:.0} ({:.0}–{:.0})", median(&tps), tps.iter().copied().fold(f64::INFINITY, f64::min), tps.iter().copied().fold(0.0, f64::max)),
                if v == Viewer::None { "1".into() } else { format!("{:.2} ({}) of {}'s", median(&ratios), range(&ratios), v.baseline().label()) },
                target,
                met,
                if cpu.is_empty() { "—".into() } else { format!("{:.0}", median(&cpu)) },
                if msgs.is_empty() { "—".into() } else { format!("{:.0}", median(&msgs)) },
                if first.is_empty() { "—".into() } else { format!("{}", first.iter().max().unwrap()) },
            ]
        })
        .collect();
    out += &text_table(&["variant", "what is connected", "ticks/s, median (range)", "loop time ÷ baseline's, median (range)", "target", "met", "viewer CPU in the loop, ms", "messages to the viewer", "first tick it got, latest"], &body);
    out += &format!("\nThe viewer is Foxglove's client library on Node on this machine: its CPU is taken from the cores the loop runs on (layout-idle: at SCHED_IDLE, it gets only what the run leaves; rt-: the run at --rt-priority {RT_PRIORITY}, the viewer at normal priority).\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians_and_the_table_compare_each_variant_with_its_rounds_baseline() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&[]).is_nan());
        let row = |round, viewer, ticks_per_s: f64, time_ratio| ViewerRow { round, viewer, ticks_per_s, loop_s: 1050.0 / ticks_per_s, time_ratio, recorder_cpu_ms: 1.0, viewer_loop_cpu_ms: None, viewer_messages: None, first_tick_seen: None };
        let rows = [row(1, Viewer::None, 1000.0, 1.0), row(1, Viewer::Layout, 800.0, 1.25), row(2, Viewer::None, 900.0, 1.0), row(2, Viewer::Layout, 850.0, 1.06)];
        let t = table(&rows, &[Viewer::None, Viewer::Layout], 2, 1050);
        let layout = t.lines().find(|l| l.starts_with("layout")).unwrap();
        assert!(layout.contains("1.16 (1.06–1.25)") && layout.contains("**no**"), "{layout}");
        assert!(layout.contains("825 (800–850)"), "{layout}");
        let mut round = [row(1, Viewer::None, 1000.0, 0.0), row(1, Viewer::RtNone, 1250.0, 0.0), row(1, Viewer::RtLayout, 1000.0, 0.0), row(1, Viewer::Layout, 500.0, 0.0)];
        compare_with_baselines(&mut round);
        // A chosen variant brings its baseline; rt- variants need the permission.
        let (chosen, no_rt) = Viewer::chosen(&[Viewer::RtLayout, Viewer::Stalled], false);
        let expected_variants: &[Viewer] = if no_rt.is_none() { &[Viewer::None, Viewer::Stalled, Viewer::RtNone, Viewer::RtLayout] } else { &[Viewer::None, Viewer::Stalled] };
        assert_eq!(chosen, expected_variants);
        assert!(!Viewer::None.serves() && !Viewer::RtNone.serves(), "a baseline runs without the server");
        assert!(Viewer::FULL.iter().filter(|v| v.serves()).all(|v| v.baseline() != *v));
        let expected = [1.0, 0.8, 1.25, 2.0];
        // Quotients of loop times (1050 / ticks/s): equal to the ratio within rounding.
        assert!(round.iter().zip(expected).all(|(r, e)| (r.time_ratio - e).abs() < 1e-12), "rt-layout against rt-none, the others against none: {round:?}");
        let csv = csv(&rows);
        assert_eq!(csv.lines().next(), Some(CSV_HEADER));
        assert_eq!(csv.lines().nth(2), Some("1,layout,800.0,1.3125,1.2500,1.0,,,"));
    }
}
