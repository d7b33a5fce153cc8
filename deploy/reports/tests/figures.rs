//! The run figures (reports::figures): the files written, their sizes, what they show (checked on
//! pixels drawn into memory) and the data behind them.

use reports::figures::*;
use reports::outputs::write_outputs_from;
use reports::summary::{DesiredTeam, RunRecords};
use reports::plotting::{png_size, register_fonts};
use runtime::records::{AgentRecord, BaseRecord, WorldRecord};
use plotters::prelude::*;
use team_model::sensors::set_members;
use team_model::Scenario;

fn paper() -> Scenario {
    team_model::embedded::load_scenario(None).unwrap()
}

const TICKS: u64 = 300;
/// Robot 8 (index 7) drives from its initial pose towards robot 4 between these ticks.
const MOVE: (u64, u64) = (152, 200);

/// The drone offset of the synthetic estimates: drone d, axis a.
fn offset(d: usize, a: usize) -> f64 {
    [0.01, -0.02, 0.03][a] * (d + 1) as f64
}

/// A consistent small run of the paper scenario: fault 1 (robot 7, sensor 4) at tick 150 makes
/// robot 8 lose OHO and adds edge (4, 8), assembled at tick 200 once robot 8 has driven to
/// within Δ of robot 4; fault 2 (robot 9, sensor 1) at tick 250 is benign. Every estimate is the
/// truth plus `offset` (doubled for robot 8 while it lacks OHO).
fn synthetic_run(s: &Scenario) -> RunRecords {
    let start = s.initial_poses();
    let goal = {
        let (p4, p8) = (start[3], start[7]);
        let (dx, dy) = (p8[0] - p4[0], p8[1] - p4[1]);
        let d = (dx * dx + dy * dy).sqrt();
        [p4[0] + 0.5 * dx / d, p4[1] + 0.5 * dy / d, 0.0]
    };
    let poses = |t: u64| {
        let f = ((t.clamp(MOVE.0, MOVE.1) - MOVE.0) as f64) / (MOVE.1 - MOVE.0) as f64;
        let mut p = start.clone();
        for k in 0..2 {
            p[7][k] = start[7][k] + f * (goal[k] - start[7][k]);
        }
        p
    };
    let truth = |t: u64| -> Vec<f64> { s.initial_state.iter().enumerate().map(|(k, v)| v + 0.001 * t as f64 * (k % 3) as f64).collect() };
    let world = (0..TICKS).map(|t| WorldRecord { tick: t, time_s: t as f64 * s.file.team.time_step, state: truth(t), poses: poses(t) }).collect();
    let blind = |i: usize, t: u64| i == 7 && (150..200).contains(&t);
    let agents = (0..9)
        .map(|i| {
            (0..TICKS)
                .map(|t| {
                    let mut sensors = s.initial_resources[i];
                    if i == 6 && t >= 150 {
                        sensors &= !(1 << 3);
                    }
                    let scale = if blind(i, t) { 2.0 } else { 1.0 };
                    AgentRecord {
                        tick: t,
                        robot: i + 1,
                        epoch: 1,
                        healthy_sensors: set_members(sensors).map(|k| k + 1).collect(),
                        oho: !blind(i, t),
                        lambda_min: if blind(i, t) { 0.0 } else { 0.1 + 0.03 * i as f64 },
                        estimate: truth(t).iter().enumerate().map(|(k, v)| v + scale * offset(k / 3, k % 3)).collect(),
                        neighbours_heard: vec![],
                        qp_mode: runtime::records::QpMode::Nominal,
                    }
                })
                .collect()
        })
        .collect();
    let base = vec![
        BaseRecord::Fault { tick: 150, robot: 7, sensor: 4, verdict: ipc_types::Verdict::Reconfigured, lost_oho: vec![8], added: vec![[4, 8]], removed: vec![], decision_ms: 0.2, epoch: 2, decided_tick: 152, objective: Some(19.0) },
        BaseRecord::Assembled { epoch: 2, tick: 200 },
        BaseRecord::Fault { tick: 250, robot: 9, sensor: 1, verdict: ipc_types::Verdict::Benign, lost_oho: vec![], added: vec![], removed: vec![], decision_ms: 0.1, epoch: 3, decided_tick: 252, objective: Some(19.5) },
    ];
    RunRecords { world, agents, base, stats: vec![] }
}

/// Draws into an RGB buffer of `size`; returns the buffer.
fn render(size: (u32, u32), draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<(), String>) -> Vec<u8> {
    register_fonts();
    let mut buf = vec![0u8; (size.0 * size.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        draw(&root).unwrap();
        root.present().unwrap();
    }
    buf
}

/// Pixels of exactly `color` in the rectangle [x0, x1) × [y0, y1).
fn count(buf: &[u8], width: u32, (x0, x1): (u32, u32), (y0, y1): (u32, u32), color: RGBColor) -> usize {
    let mut n = 0;
    for y in y0..y1 {
        for x in x0..x1 {
            let k = ((y * width + x) * 3) as usize;
            n += (buf[k] == color.0 && buf[k + 1] == color.1 && buf[k + 2] == color.2) as usize;
        }
    }
    n
}

/// Pixels that are not white in the rectangle.
fn non_white(buf: &[u8], width: u32, (x0, x1): (u32, u32), (y0, y1): (u32, u32)) -> usize {
    let total = ((x1 - x0) * (y1 - y0)) as usize;
    total - count(buf, width, (x0, x1), (y0, y1), WHITE)
}

#[test]
fn the_graph_of_a_fault_snapshot_is_the_initial_graph_plus_the_faults_added_edges() {
    let s = paper();
    let (snaps, skipped) = snapshots(&s, &synthetic_run(&s));
    assert!(skipped.is_empty(), "{skipped:?}");
    let names: Vec<&str> = snaps.iter().map(|x| x.file_name.as_str()).collect();
    assert_eq!(names, ["snapshot-start.png", "snapshot-fault-1-tick-152.png", "snapshot-assembled-epoch-2-tick-200.png", "snapshot-fault-2-tick-252.png", "snapshot-end.png"]);
    let mut expected = s.initial_graph.clone();
    assert_eq!(snaps[0].team.graph, expected);
    assert!(snaps[0].added.is_empty());
    expected.add_edge(3, 7);
    let fault = &snaps[1];
    assert_eq!(fault.team.graph, expected);
    assert_eq!(fault.team.graph.edge_count(), s.initial_graph.edge_count() + 1);
    assert_eq!(fault.added, vec![(3, 7)]);
    assert_eq!(fault.tick, 152);
    assert_eq!(fault.poses, synthetic_run(&s).world[152].poses);
    // Robot 7 lost sensor 4 and nothing else changed.
    let mut gamma = s.initial_resources.clone();
    gamma[6] &= !(1 << 3);
    assert_eq!(fault.team.resources, gamma);
    // The benign fault adds nothing red; the end still names fault 1's edge as the last one added.
    assert!(snaps[3].added.is_empty() && snaps[3].changed_by.is_none());
    assert_eq!(snaps[3].team.graph, expected);
    assert_eq!((snaps[4].added.clone(), snaps[4].changed_by.as_deref()), (vec![(3, 7)], Some("fault 1")));
    assert_eq!(snaps[4].tick, TICKS - 1);
}

#[test]
fn replaying_a_team_change_removes_then_adds_and_sets_the_alive_robots() {
    let s = paper();
    let mut team = DesiredTeam::initial(&s);
    assert_eq!(team.alive, (1 << 9) - 1);
    team.apply(&BaseRecord::TeamChanged { tick: 10, lost: vec![3], rejoined: vec![], added: vec![[1, 2]], removed: vec![[1, 2], [1, 3]], epoch: 2, alive: vec![1, 2, 4, 5, 6, 7, 8, 9] });
    assert!(team.graph.has_edge(0, 1), "removed first, then added back");
    assert!(!team.graph.has_edge(0, 2));
    assert_eq!(team.alive, ((1 << 9) - 1) & !(1 << 2));
    // A corrupt record naming robots outside the team changes nothing instead of panicking.
    let before = team.clone();
    team.apply(&BaseRecord::Fault { tick: 1, robot: 40, sensor: 0, verdict: ipc_types::Verdict::Benign, lost_oho: vec![], added: vec![[0, 3], [2, 99]], removed: vec![], decision_ms: 0.0, epoch: 3, decided_tick: 1, objective: None });
    assert_eq!(team, before);
}

#[test]
fn run_outputs_include_every_figure_as_a_png_of_its_stated_size() {
    let s = paper();
    let dir = tempfile::tempdir().unwrap();
    // A snapshot left by an earlier rendering into the same directory goes.
    std::fs::create_dir_all(dir.path().join("figures")).unwrap();
    std::fs::write(dir.path().join("figures/snapshot-fault-9-tick-1.png"), b"old").unwrap();
    write_outputs_from(dir.path(), &s, &synthetic_run(&s)).unwrap();
    let mut names: Vec<String> = std::fs::read_dir(dir.path().join("figures")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(
        names,
        [
            "estimation-error.png",
            "lambda-min.png",
            "snapshot-assembled-epoch-2-tick-200.png",
            "snapshot-end.png",
            "snapshot-fault-1-tick-152.png",
            "snapshot-fault-2-tick-252.png",
            "snapshot-start.png"
        ]
    );
    for name in &names {
        let bytes = std::fs::read(dir.path().join("figures").join(name)).unwrap();
        let expected = match name.as_str() {
            "estimation-error.png" => estimation_error_size(1),
            "lambda-min.png" => LAMBDA_SIZE,
            _ => SNAPSHOT_SIZE,
        };
        assert_eq!(png_size(&bytes), Some(expected), "{name}");
    }
    assert!(dir.path().join("summary.json").exists());
}

#[test]
fn snapshots_draw_added_edges_in_red_and_failed_sensors_grey_in_the_arena() {
    let s = paper();
    let (snaps, _) = snapshots(&s, &synthetic_run(&s));
    let (w, h) = SNAPSHOT_SIZE;
    let arena = (0, w - LEGEND_WIDTH);
    let start = render(SNAPSHOT_SIZE, |a| draw_snapshot(a, &s, &snaps[0]));
    let fault = render(SNAPSHOT_SIZE, |a| draw_snapshot(a, &s, &snaps[1]));
    assert_eq!(count(&start, w, arena, (0, h), ADDED_EDGE_COLOR), 0);
    assert_eq!(count(&start, w, arena, (0, h), FAILED_SENSOR_COLOR), 0);
    // The red edge (4, 8) is ~1.5 m long at a few hundred pixels per metre.
    assert!(count(&fault, w, arena, (0, h), ADDED_EDGE_COLOR) > 500);
    assert!(count(&fault, w, arena, (0, h), FAILED_SENSOR_COLOR) > 100, "robot 7's only slice is grey");
    // The legend lists the red edge only when there is one.
    let legend = (w - LEGEND_WIDTH, w);
    assert_eq!(count(&start, w, legend, (0, h), ADDED_EDGE_COLOR), 0);
    assert!(count(&fault, w, legend, (0, h), ADDED_EDGE_COLOR) > 0);
    // Each of the five sensors is on some robot at the start, so each colour is in the arena.
    for k in 0..5 {
        assert!(count(&start, w, arena, (0, h), sensor_color(k)) > 100, "sensor {}", k + 1);
    }
    // Robot 7 held only sensor 4: after the fault its colour is only on robot 4's pie (robot 4
    // holds sensors 3 and 4, half a pie).
    let purple_before = count(&start, w, arena, (0, h), sensor_color(3));
    let purple_after = count(&fault, w, arena, (0, h), sensor_color(3));
    assert!(purple_after < purple_before * 2 / 3, "{purple_after} vs {purple_before}");
}

#[test]
fn snapshots_handle_short_and_empty_records() {
    let s = paper();
    let empty = RunRecords { world: vec![], agents: vec![vec![]; 9], base: vec![], stats: vec![] };
    let (snaps, skipped) = snapshots(&s, &empty);
    assert_eq!(snaps.len(), 1, "the start can always be drawn, at the scenario's poses");
    assert_eq!(snaps[0].poses, s.initial_poses());
    assert!(skipped.iter().any(|r| r.contains("snapshot-end.png") && r.contains("no world record")), "{skipped:?}");
    let dir = tempfile::tempdir().unwrap();
    let report = render_run_figures(dir.path(), &s, &empty, &FigureOptions::default()).unwrap();
    assert_eq!(report.written, vec![dir.path().join("figures/snapshot-start.png")]);
    assert!(report.skipped.iter().any(|r| r.starts_with("estimation-error.png not drawn")), "{:?}", report.skipped);
    assert!(report.skipped.iter().any(|r| r.starts_with("lambda-min.png not drawn")), "{:?}", report.skipped);
    // A fault decided before the first world record, and a world record missing robots.
    let mut short = synthetic_run(&s);
    short.world.retain(|w| w.tick >= 160);
    short.world.last_mut().unwrap().poses.pop();
    let (snaps, skipped) = snapshots(&s, &short);
    let names: Vec<&str> = snaps.iter().map(|x| x.file_name.as_str()).collect();
    assert_eq!(names, ["snapshot-start.png", "snapshot-assembled-epoch-2-tick-200.png", "snapshot-fault-2-tick-252.png"]);
    assert!(skipped.iter().any(|r| r.contains("snapshot-fault-1-tick-152.png") && r.contains("no world record at or before tick 152")), "{skipped:?}");
    assert!(skipped.iter().any(|r| r.contains("snapshot-end.png") && r.contains("8 poses for 9 robots")), "{skipped:?}");
}

#[test]
fn error_samples_are_the_mean_min_and_max_over_the_drones() {
    let s = paper();
    let r = synthetic_run(&s);
    let samples = error_samples(&s, &r, 1);
    assert_eq!(samples.len(), TICKS as usize);
    // Offsets per drone d = 1..5: 0.01 d on x, −0.02 d on y, 0.03 d on z.
    for e in &samples {
        for (a, unit) in [0.01, 0.02, 0.03].into_iter().enumerate() {
            assert!((e.mean[a] - 3.0 * unit).abs() < 1e-9, "{e:?}");
            assert!((e.min[a] - unit).abs() < 1e-9 && (e.max[a] - 5.0 * unit).abs() < 1e-9, "{e:?}");
        }
    }
    // Robot 8's errors double while it lacks OHO.
    let blind = &error_samples(&s, &r, 8)[170];
    assert_eq!(blind.tick, 170);
    assert!((blind.mean[2] - 0.18).abs() < 1e-9);
    assert!(error_samples(&s, &r, 0).is_empty() && error_samples(&s, &r, 10).is_empty());
}

#[test]
fn the_error_figure_defaults_to_the_robots_that_lost_oho_or_robot_1() {
    let s = paper();
    let mut r = synthetic_run(&s);
    assert_eq!(robots_that_lost_oho(&r), vec![8]);
    let fig = estimation_error_figure(&s, &r, None).unwrap();
    assert_eq!(fig.rows.iter().map(|x| x.0).collect::<Vec<_>>(), vec![8]);
    assert_eq!(fig.axes, 3);
    assert_eq!(fig.timeline.reconfigurations, vec![(150, 200)]);
    assert_eq!(fig.timeline.faults, vec![150, 250]);
    // An agent's own report of lost OHO counts too.
    r.agents[2][10].oho = false;
    assert_eq!(robots_that_lost_oho(&r), vec![3, 8]);
    let fig = estimation_error_figure(&s, &r, Some(&[2, 12])).unwrap();
    assert_eq!(fig.rows.iter().map(|x| x.0).collect::<Vec<_>>(), vec![2]);
    assert!(fig.skipped.iter().any(|m| m.contains("robot 12")), "{:?}", fig.skipped);
    // Nobody lost OHO: robot 1.
    r.base.clear();
    r.agents.iter_mut().flatten().for_each(|a| a.oho = true);
    let fig = estimation_error_figure(&s, &r, None).unwrap();
    assert_eq!(fig.rows.iter().map(|x| x.0).collect::<Vec<_>>(), vec![1]);
}

#[test]
fn the_error_figure_shows_the_band_the_mean_and_the_reconfiguration() {
    let s = paper();
    let fig = estimation_error_figure(&s, &synthetic_run(&s), None).unwrap();
    let size = estimation_error_size(fig.rows.len());
    let buf = render(size, |a| draw_estimation_error(a, &fig));
    let plots = (0, size.0);
    let body = (ERROR_HEADER_HEIGHT, size.1);
    assert!(count(&buf, size.0, plots, body, ERROR_BAND_COLOR) > 1000);
    assert!(count(&buf, size.0, plots, body, ERROR_LINE_COLOR) > 300);
    assert!(count(&buf, size.0, plots, body, RECONFIGURATION_SHADE) > 1000);
    assert!(non_white(&buf, size.0, plots, (0, ERROR_HEADER_HEIGHT)) > 500, "title and legend");
}

#[test]
fn the_lambda_figure_draws_the_robots_that_lost_oho_thick() {
    register_fonts();
    let timeline = Timeline { dt: 0.033, end_tick: 100, faults: vec![], reconfigurations: vec![] };
    let flat = |v: f64| (0..=100).map(|t| (t, v)).collect::<Vec<_>>();
    let fig = LambdaFigure {
        series: vec![LambdaSeries { robot: 1, lost_oho: true, points: flat(0.2) }, LambdaSeries { robot: 2, lost_oho: false, points: flat(0.4) }],
        timeline,
        y_label: "λ_min(O_i) (s)".into(),
    };
    let (w, h) = LAMBDA_SIZE;
    let buf = render(LAMBDA_SIZE, |a| draw_lambda_min(a, &fig));
    // One pixel column through the middle of the plot crosses each line once.
    let column = ((w - LEGEND_WIDTH) / 2, (w - LEGEND_WIDTH) / 2 + 1);
    let thick = count(&buf, w, column, (0, h), robot_color(0));
    let thin = count(&buf, w, column, (0, h), robot_color(1));
    assert!(thick as u32 >= THICK_LINE - 1, "thick {thick}");
    assert!(thin >= 1 && thin as u32 <= THIN_LINE + 1, "thin {thin}");
    // Both robots are in the legend.
    let legend = (w - LEGEND_WIDTH, w);
    assert!(count(&buf, w, legend, (0, h), robot_color(0)) > 0 && count(&buf, w, legend, (0, h), robot_color(1)) > 0);
}

#[test]
fn the_lambda_figure_of_a_run_has_every_robot() {
    let s = paper();
    let fig = lambda_figure(&s, &synthetic_run(&s)).unwrap();
    assert_eq!(fig.series.len(), 9);
    assert_eq!(fig.series.iter().filter(|l| l.lost_oho).map(|l| l.robot).collect::<Vec<_>>(), vec![8]);
    assert_eq!(fig.series[7].points[170], (170, 0.0));
    let (w, h) = LAMBDA_SIZE;
    let buf = render(LAMBDA_SIZE, |a| draw_lambda_min(a, &fig));
    for i in 0..9 {
        assert!(count(&buf, w, (0, w - LEGEND_WIDTH), (0, h), robot_color(i)) > 50, "robot {}", i + 1);
    }
}
