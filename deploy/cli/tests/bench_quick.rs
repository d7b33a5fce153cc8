//! The `--quick` benchmarks, as CI runs them: nothing about speed is asserted, only that every
//! figure is produced and finite, the files have their documented headers, and nothing is left
//! behind in shared memory. Needs process_sim, robot_agent and base_station built in the same
//! profile as this test (`cargo build --workspace --bins`).

use bench::{control_loop, ipc, viewer, IpcBenchArgs, LoopBenchArgs, ViewerBenchArgs};

// The `cargo bench` targets, compiled here so that `cargo test` notices when they stop building
// (CI does not build benches: that is a second, optimised build of every dependency).
#[allow(dead_code)]
#[path = "../benches/control_loop.rs"]
mod control_loop_bench_target;
#[allow(dead_code)]
#[path = "../benches/ipc.rs"]
mod ipc_bench_target;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The benchmarks pin threads and load both cores: never run two at once.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn bin_dir_of(exe: &str) -> PathBuf {
    Path::new(exe).parent().expect("binary directory").to_path_buf()
}

/// Files under /dev/shm and /tmp/iceoryx2 of this process's benchmark prefixes
/// (`b<tag>r<pid>x…`, see `PrefixGuard`).
fn leftover_files() -> Vec<PathBuf> {
    let pid = std::process::id();
    let ours: Vec<String> = ["ipc", "loop", "pieces", "viewer"].iter().map(|t| format!("rsm.b{t}r{pid}x")).collect();
    let mut found = Vec::new();
    let mut stack = vec![PathBuf::from("/dev/shm"), PathBuf::from("/tmp/iceoryx2")];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if ours.iter().any(|o| e.file_name().to_string_lossy().starts_with(o.as_str())) {
                found.push(p);
            }
        }
    }
    found
}

fn png_ok(path: &Path) -> bool {
    std::fs::read(path).ok().and_then(|b| reports::plotting::png_size(&b)).is_some_and(|(w, h)| w > 0 && h > 0)
}

#[test]
fn quick_ipc_benchmark_produces_every_figure() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = tempfile::tempdir().unwrap();
    let args = IpcBenchArgs { quick: true, out: Some(out.path().to_path_buf()), iterations: None, no_pin: false, same_cpu: false, bin_dir: Some(bin_dir_of(env!("CARGO_BIN_EXE_resmon_bench_peer"))), cpu_latency: Default::default() };
    let report = ipc::run(&args).unwrap_or_else(|e| panic!("bench ipc --quick failed: {e}"));
    println!("{}", report.table);

    // Every payload × ({iceoryx2, uds} × {poll, block} + shm_floor poll + wake_floor block), each
    // with every percentile finite and ordered.
    assert_eq!(report.rows.len(), ipc::PayloadKind::ALL.len() * 6);
    for r in &report.rows {
        for p in [&r.round_trip, &r.one_way] {
            assert_eq!(p.count, ipc::QUICK_ITERATIONS, "{r:?}");
            assert!(p.is_finite() && p.p50 > 0.0, "{r:?}");
            assert!(p.p50 <= p.p90 && p.p90 <= p.p99 && p.p99 <= p.p999 && p.p999 <= p.max, "{r:?}");
        }
        // The peer's receive stamp lies inside the round trip.
        assert!(r.one_way.p50 <= r.round_trip.max, "{r:?}");
    }
    let csv = std::fs::read_to_string(out.path().join("ipc.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("transport,wait,payload_bytes,p50_ns,p90_ns,p99_ns,p999_ns,max_ns,p50_over_floor"));
    assert_eq!(lines.clone().count(), report.rows.len());
    let mut floors = Vec::new();
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), 9, "{line}");
        assert!(["iceoryx2", "uds", "shm_floor", "wake_floor"].contains(&cells[0]) && ["poll", "block"].contains(&cells[1]), "{line}");
        // Every row, the floors' own included (1.000), has its ratio to the floor.
        assert!(cells[2..].iter().all(|c| c.parse::<f64>().is_ok_and(f64::is_finite)), "{line}");
        if cells[0].ends_with("_floor") {
            floors.push((cells[0], cells[1]));
            assert_eq!(cells[8], "1.000", "{line}");
        }
    }
    floors.dedup();
    assert_eq!(floors.len(), 2 * ipc::PayloadKind::ALL.len(), "{floors:?}");
    assert!(floors.iter().all(|f| *f == ("shm_floor", "poll") || *f == ("wake_floor", "block")), "{floors:?}");
    assert!(out.path().join("ipc_one_way.csv").exists());
    assert!(png_ok(&out.path().join("ipc.png")));
    // The table names the machine, the placement and a ratio for every payload.
    assert!(report.table.contains("machine:") && report.table.contains("placement:") && report.table.contains("SCHED_"), "{}", report.table);
    assert!(report.table.contains("default idle policy"), "the table names the CPU idle policy: {}", report.table);
    for k in ipc::PayloadKind::ALL {
        assert!(ipc::floor_ratio(&report.rows, ipc::Transport::Iceoryx2, ipc::Wait::Poll, k).is_some_and(f64::is_finite));
        assert!(ipc::floor_ratio(&report.rows, ipc::Transport::Iceoryx2, ipc::Wait::Block, k).is_some_and(f64::is_finite));
    }
    assert!(report.table.contains("shm floor") && report.table.contains("wake floor") && report.table.contains("targets: iceoryx2 poll"), "{}", report.table);
    assert_eq!(leftover_files(), Vec::<PathBuf>::new());
}

#[test]
fn quick_loop_benchmark_produces_every_figure() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = tempfile::tempdir().unwrap();
    // The paper's three-host layout (its tunnel, resmon_tunnel, is in the binary directory).
    let layout = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../runner/launch/hosts-paper.toml");
    let args = LoopBenchArgs {
        quick: true,
        out: Some(out.path().to_path_buf()),
        robots: Vec::new(),
        ticks: None,
        realtime_ticks: None,
        piece_iterations: None,
        bin_dir: Some(bin_dir_of(env!("CARGO_BIN_EXE_resmon"))),
        cpu_latency: Default::default(),
        hosts: Some(layout),
        spin_us: None,
        rt_priority: None,
    };
    let report = control_loop::run(&args).unwrap_or_else(|e| panic!("bench loop --quick failed: {e}"));
    println!("{}", report.table);

    assert!(report.table.contains("default idle policy"), "the table names the CPU idle policy: {}", report.table);
    assert!(report.table.contains("waits spin before blocking (single host): 50 µs (the processes' default)"), "{}", report.table);
    let modes: Vec<(usize, &str)> = report.rows.iter().map(|r| (r.robots, r.mode)).collect();
    assert_eq!(modes, vec![(9, "lockstep"), (9, "realtime"), (9, "lockstep-hosts"), (9, "realtime-hosts")]);
    for r in &report.rows {
        let expected_ticks = if r.mode.starts_with("lockstep") { control_loop::QUICK_TICKS } else { control_loop::QUICK_REALTIME_TICKS };
        assert_eq!(r.ticks, expected_ticks, "{r:?}");
        for v in [r.ticks_per_s, r.p50_us, r.p90_us, r.p99_us, r.max_us, r.cpu_us_per_agent_tick, r.agent_cpu_share] {
            assert!(v.is_finite() && v > 0.0, "{r:?}");
        }
        assert!(r.p50_us <= r.p90_us && r.p90_us <= r.p99_us && r.p99_us <= r.max_us, "{r:?}");
        assert!(r.cpu_excludes_startup, "the agents' CPU at readiness was not sampled: {r:?}");
        if r.mode.ends_with("-hosts") {
            continue; // their shared memory is in the hosts' namespaces
        }
        let m = &r.memory;
        assert!(m.world_rss_kib > 0 && m.agent_rss_kib > 0 && m.base_rss_kib > 0 && m.shm_bytes > 0 && m.shm_files > 0, "{r:?}");
        assert!(m.shm_allocated_bytes > 0, "{r:?}");
    }
    // Seven figures per team size: world, two fan-outs, KF, QP, finish_tick, row count.
    assert_eq!(report.pieces.len(), 7);
    assert!(report.pieces.iter().all(|p| p.robots == 9 && p.p50_us.is_finite() && p.p90_us.is_finite() && p.mean_us.is_finite()));
    let csv = std::fs::read_to_string(out.path().join("loop.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("robots,mode,ticks_per_s,p50_us,p99_us,cpu_us_per_agent_tick,ceiling_ticks_per_s,sleeps_per_agent_tick,yields_per_agent_tick,looks_per_agent_tick"));
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), 10, "{line}");
        // Every agent looks at its inputs at least once a tick; sleeps and yields are counts.
        let waits: Vec<f64> = cells[7..].iter().map(|c| c.parse::<f64>().unwrap_or(f64::NAN)).collect();
        assert!(waits.iter().all(|w| w.is_finite() && *w >= 0.0) && waits[2] >= 1.0, "{line}");
        assert!(cells[2..6].iter().all(|c| c.parse::<f64>().is_ok_and(f64::is_finite)), "{line}");
        // Lockstep rows have the computation-bound ceiling of the same run; realtime rows none.
        if cells[1].starts_with("lockstep") {
            assert!(cells[6].parse::<f64>().is_ok_and(|c| c.is_finite() && c > 0.0), "{line}");
        } else {
            assert_eq!(cells[6], "", "{line}");
        }
    }
    for r in report.rows.iter().filter(|r| r.mode.starts_with("lockstep")) {
        assert!(r.ceiling_ticks_per_s.is_some_and(|c| c.is_finite() && c > 0.0), "{r:?}");
    }
    assert!(report.table.contains("of ceiling"), "{}", report.table);
    assert!(out.path().join("loop_pieces.csv").exists() && out.path().join("loop_memory.csv").exists());
    assert!(png_ok(&out.path().join("loop.png")));
    assert!(report.table.contains("Where a lockstep tick goes"), "{}", report.table);
    assert!(report.table.contains("of what its own CPU allows"), "the recorder's stats were read: {}", report.table);
    // The pieces were timed on both sides of the one lockstep run, and both bursts are printed.
    assert_eq!(report.computation_before_after.len(), 1, "{:?}", report.computation_before_after);
    let (n, before, after) = report.computation_before_after[0];
    assert!(n == 9 && before.is_finite() && before > 0.0 && after.is_finite() && after > 0.0, "{:?}", report.computation_before_after);
    assert!(report.table.contains(&format!("add up to {before:.0} and {after:.0} µs of computation per tick")), "{}", report.table);
    assert!(report.table.contains("late ticks") && report.table.contains("realtime-hosts"), "{}", report.table);
    assert_eq!(csv.lines().count(), 5, "header and four runs: {csv}");
    assert_eq!(leftover_files(), Vec::<PathBuf>::new());
}

#[test]
fn a_loop_benchmark_with_a_spin_launches_every_process_with_it() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = tempfile::tempdir().unwrap();
    let args = LoopBenchArgs {
        quick: true,
        out: Some(out.path().to_path_buf()),
        robots: vec![3],
        ticks: Some(20),
        realtime_ticks: Some(3),
        piece_iterations: Some(1),
        bin_dir: Some(bin_dir_of(env!("CARGO_BIN_EXE_resmon"))),
        cpu_latency: Default::default(),
        hosts: None,
        spin_us: Some(0),
        rt_priority: None,
    };
    let report = control_loop::run(&args).unwrap_or_else(|e| panic!("bench loop --spin-us 0 failed: {e}"));
    assert!(report.table.contains("waits spin before blocking (single host): 0 µs (--spin-us)"), "{}", report.table);
    assert_eq!(report.rows.iter().map(|r| (r.robots, r.mode, r.ticks)).collect::<Vec<_>>(), [(3, "lockstep", 20), (3, "realtime", 3)]);
    let launch = supervisor::launch::LaunchFile::load(out.path().join("launch-spin-0us.toml")).unwrap();
    let names: Vec<&str> = launch.processes.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["world", "recorder", "agent-{robot}", "base_station"]);
    for p in &launch.processes {
        assert_eq!(p.args[p.args.len() - 2..], ["--spin-us", "0"], "{}", p.name);
    }
    // Every process took the argument: each ran its ticks and wrote its stats.
    for process in ["world", "base_station", "agent-1", "agent-2", "agent-3"] {
        assert!(out.path().join(format!("run-lockstep-3/data/{process}.stats.json")).is_file(), "{process}");
    }

    // At a real-time priority (where this machine allows one: root in CI) the loop's processes
    // run at it and the recorder does not.
    if supervisor::scheduling::check_rt_priority(7).is_ok() {
        let rt_out = tempfile::tempdir().unwrap();
        let rt = LoopBenchArgs { out: Some(rt_out.path().to_path_buf()), spin_us: None, rt_priority: Some(7), ..args.clone() };
        let report = control_loop::run(&rt).unwrap_or_else(|e| panic!("bench loop --rt-priority 7 failed: {e}"));
        assert!(report.table.contains("at SCHED_FIFO 7 (--rt-priority)"), "{}", report.table);
        let log = |p: &str| std::fs::read_to_string(rt_out.path().join(format!("run-lockstep-3/logs/{p}.log"))).unwrap();
        for p in ["world", "base_station", "agent-1", "agent-3"] {
            assert!(log(p).contains("(SCHED_FIFO 7)"), "{p}: {}", log(p));
        }
        assert!(!log("recorder").contains("SCHED_FIFO"));
    }

    let with_hosts = LoopBenchArgs { hosts: Some(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../runner/launch/hosts-paper.toml")), ..args };
    let e = control_loop::run(&with_hosts).unwrap_err().to_string();
    assert!(e.contains("--spin-us") && e.contains("--hosts"), "{e}");
    assert_eq!(leftover_files(), Vec::<PathBuf>::new());
}

#[test]
fn quick_viewer_benchmark_produces_every_figure() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let out = tempfile::tempdir().unwrap();
    // The viewer client of the repository, installed by scripts/setup-test-clients.sh.
    let client = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(viewer::CLIENT_SCRIPT);
    let args = ViewerBenchArgs { quick: true, rounds: None, variants: Vec::new(), out: Some(out.path().to_path_buf()), client: Some(client), bin_dir: Some(bin_dir_of(env!("CARGO_BIN_EXE_resmon"))) };
    let report = viewer::run(&args).unwrap_or_else(|e| panic!("bench viewer --quick failed: {e}"));
    println!("{}", report.table);

    assert_eq!(report.rows.iter().map(|r| r.viewer).collect::<Vec<_>>(), viewer::Viewer::chosen(&[], true).0);
    for r in &report.rows {
        assert!(r.ticks_per_s.is_finite() && r.ticks_per_s > 0.0 && r.time_ratio.is_finite() && r.recorder_cpu_ms > 0.0, "{r:?}");
    }
    let of = |v| report.rows.iter().find(|r| r.viewer == v).unwrap();
    assert_eq!(of(viewer::Viewer::None).time_ratio, 1.0);
    // The decoding viewer got messages, from its first tick on, and its CPU was measured; the
    // stalled one read nothing.
    let layout = of(viewer::Viewer::Layout);
    assert!(layout.viewer_messages.is_some_and(|m| m > 0) && layout.first_tick_seen.is_some() && layout.viewer_loop_cpu_ms.is_some_and(f64::is_finite), "{layout:?}");
    assert!(of(viewer::Viewer::Stalled).viewer_messages.is_none_or(|m| m == 0));
    let stalled: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.path().join("viewer-stalled-1.json")).unwrap()).unwrap();
    assert!(stalled["subscribed"].as_array().is_some_and(|t| !t.is_empty()), "the stalled viewer never subscribed: {stalled}");
    // Only the runs with a viewer serve the scene: their recorder got --foxglove.
    for r in &report.rows {
        let log = std::fs::read_to_string(out.path().join(format!("run-{}-1/logs/recorder.log", r.viewer.label()))).unwrap();
        assert_eq!(log.contains("--foxglove"), r.viewer.serves(), "{}: {log}", r.viewer.label());
    }
    let csv = std::fs::read_to_string(out.path().join("viewer.csv")).unwrap();
    assert_eq!(csv.lines().next(), Some(viewer::CSV_HEADER));
    assert_eq!(csv.lines().count(), 1 + viewer::Viewer::chosen(&[], true).0.len(), "{csv}");
    assert!(report.table.contains("machine:") && report.table.contains("≤ 1.10"), "{}", report.table);
    assert_eq!(leftover_files(), Vec::<PathBuf>::new());
}
