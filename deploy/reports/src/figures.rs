//! The PNG figures of a run, written into `DIR/figures/` (plotters' bitmap backend), in the
//! layout of the paper's Figs. 5–7:
//!
//! - `snapshot-start.png`, `snapshot-fault-K-tick-T.png` (the K-th fault, 1-based, drawn at the
//!   tick T of its decision, after it), `snapshot-assembled-epoch-E-tick-T.png` (a reconfiguration
//!   realised), `snapshot-team-change-K-tick-T.png` (robots lost or back) and `snapshot-end.png`:
//!   the arena, each robot at its pose as a pie of the sensors it started with (failed ones grey),
//!   its id, the desired communication graph of that moment (dashed where the two robots are not
//!   yet within Δ), the edges the latest reconfiguration added in red, and the Δ range around
//!   every robot (Fig. 5);
//! - `estimation-error.png`: per chosen robot and axis, the mean absolute estimation error over
//!   the drones with its min–max band, the fault-to-assembly intervals shaded (Fig. 6);
//! - `lambda-min.png`: λ_min of every robot's one-hop Gramian over time, robots that lost OHO
//!   drawn thick (Fig. 7).
//!
//! The desired graph and Γ of a snapshot are the base station's, replayed from its records onto
//! the scenario's initial ones (`outputs::DesiredTeam`). Every drawing function takes a
//! `DrawingArea`, so tests can draw into an in-memory buffer. A figure the records cannot support
//! (no world record, no agent record) is skipped with a reason, never a panic.

use crate::summary::{axis_errors, summarize, DesiredTeam, RunRecords};
use crate::plotting::{register_fonts, FONT};
use runtime::records::{AgentRecord, BaseRecord};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use team_model::graph::{distance, reference_point};
use team_model::sensors::set_members;
use team_model::Scenario;

/// Width × height of every snapshot, in pixels.
pub const SNAPSHOT_SIZE: (u32, u32) = (1400, 780);
/// Width × height of the λ_min figure, in pixels.
pub const LAMBDA_SIZE: (u32, u32) = (1400, 720);
/// Width of the estimation-error figure; its height is `estimation_error_size(rows)`.
pub const ERROR_WIDTH: u32 = 1500;
/// Height of the estimation-error figure's title and legend strip.
pub const ERROR_HEADER_HEIGHT: u32 = 96;
/// Height of one robot's row of panels in the estimation-error figure.
pub const ERROR_ROW_HEIGHT: u32 = 300;
/// At most this many robots in the estimation-error figure (the first ones chosen).
pub const MAX_ERROR_ROBOTS: usize = 6;
/// Width of the legend column on the right of the snapshots and of the λ_min figure.
pub const LEGEND_WIDTH: u32 = 350;

/// Width × height of the estimation-error figure with `rows` robots.
pub fn estimation_error_size(rows: usize) -> (u32, u32) {
    (ERROR_WIDTH, ERROR_HEADER_HEIGHT + ERROR_ROW_HEIGHT * rows.max(1) as u32)
}

/// An edge of the desired graph whose robots are within Δ.
pub const EDGE_COLOR: RGBColor = RGBColor(60, 60, 60);
/// Edges added by the latest reconfiguration.
pub const ADDED_EDGE_COLOR: RGBColor = rgb(recorder::scene::ADDED_EDGE_RGB);
/// Edges removed by the latest reconfiguration.
pub const REMOVED_EDGE_COLOR: RGBColor = RGBColor(165, 165, 165);
/// A failed sensor's slice.
pub const FAILED_SENSOR_COLOR: RGBColor = rgb(recorder::scene::FAILED_SENSOR_RGB);
/// The Δ range circles.
pub const RANGE_COLOR: RGBColor = RGBColor(120, 150, 205);
/// The fault-to-assembly intervals of the time plots.
pub const RECONFIGURATION_SHADE: RGBColor = RGBColor(250, 212, 212);
/// The vertical line at each fault of the time plots.
pub const FAULT_LINE_COLOR: RGBColor = RGBColor(150, 40, 40);
/// The mean error line and its min–max band.
pub const ERROR_LINE_COLOR: RGBColor = RGBColor(20, 60, 150);
pub const ERROR_BAND_COLOR: RGBColor = RGBColor(176, 200, 235);

/// Lines of robots that lost OHO, and of the others, in the λ_min figure.
pub const THICK_LINE: u32 = 5;
pub const THIN_LINE: u32 = 2;

const PIE_RADIUS: i32 = 20;
const LABEL_FONT: u32 = 17;
const AXIS_FONT: u32 = 20;
const TITLE_FONT: u32 = 24;
const LEGEND_FONT: u32 = 18;

const fn rgb([r, g, b]: [u8; 3]) -> RGBColor {
    RGBColor(r, g, b)
}

/// The colour of sensor `k` (0-based), as in the recording's 3D scene.
pub fn sensor_color(k: usize) -> RGBColor {
    rgb(recorder::scene::sensor_rgb(k))
}

/// The colour of robot `i` (0-based) in the time plots.
pub fn robot_color(i: usize) -> RGBColor {
    rgb(recorder::scene::robot_rgb(i))
}

fn de(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// What `render_run_figures` wrote and what it had to leave out, each with the reason.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FiguresReport {
    pub written: Vec<PathBuf>,
    pub skipped: Vec<String>,
}

/// Choices of the figures.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FigureOptions {
    /// Robots (1-based) of the estimation-error figure; default every robot that lost OHO at
    /// some point, or robot 1 if none did.
    pub error_robots: Option<Vec<usize>>,
}

/// Writes every figure of a run into `out_dir/figures/` and returns their paths; a figure the
/// records cannot support is reported on stderr and left out.
pub fn write_run_figures(out_dir: &Path, s: &Scenario, records: &RunRecords) -> Result<Vec<PathBuf>, String> {
    let report = render_run_figures(out_dir, s, records, &FigureOptions::default())?;
    for reason in &report.skipped {
        eprintln!("warning: {reason}");
    }
    Ok(report.written)
}

/// Writes every figure of a run into `out_dir/figures/`. Errors are I/O and drawing failures;
/// missing data only skips figures (`FiguresReport::skipped`).
pub fn render_run_figures(out_dir: &Path, s: &Scenario, records: &RunRecords, options: &FigureOptions) -> Result<FiguresReport, String> {
    register_fonts();
    let dir = out_dir.join("figures");
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    remove_stale_snapshots(&dir)?;
    let mut report = FiguresReport::default();
    let (snaps, skipped) = snapshots(s, records);
    report.skipped.extend(skipped);
    for snap in &snaps {
        let path = dir.join(&snap.file_name);
        write_png(&path, SNAPSHOT_SIZE, |area| draw_snapshot(area, s, snap))?;
        report.written.push(path);
    }
    match estimation_error_figure(s, records, options.error_robots.as_deref()) {
        Ok(fig) => {
            let path = dir.join("estimation-error.png");
            write_png(&path, estimation_error_size(fig.rows.len()), |area| draw_estimation_error(area, &fig))?;
            report.skipped.extend(fig.skipped.iter().cloned());
            report.written.push(path);
        }
        Err(reason) => report.skipped.push(format!("estimation-error.png not drawn: {reason}")),
    }
    match lambda_figure(s, records) {
        Ok(fig) => {
            let path = dir.join("lambda-min.png");
            write_png(&path, LAMBDA_SIZE, |area| draw_lambda_min(area, &fig))?;
            report.written.push(path);
        }
        Err(reason) => report.skipped.push(format!("lambda-min.png not drawn: {reason}")),
    }
    Ok(report)
}

/// Snapshots of an earlier rendering into the same directory (other faults, other ticks) would
/// read as part of this run.
fn remove_stale_snapshots(dir: &Path) -> Result<(), String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("cannot list {}: {e}", dir.display()))?;
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with("snapshot-") && name.ends_with(".png") {
            std::fs::remove_file(entry.path()).map_err(|e| format!("cannot remove {}: {e}", entry.path().display()))?;
        }
    }
    Ok(())
}

/// Draws with `draw` on a `size` bitmap and saves it as a PNG at `path`.
fn write_png<F>(path: &Path, size: (u32, u32), draw: F) -> Result<(), String>
where
    F: FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
{
    let fail = |m: String| format!("cannot draw {}: {m}", path.display());
    let root = BitMapBackend::new(path, size).into_drawing_area();
    draw(&root).map_err(fail)?;
    root.present().map_err(|e| fail(e.to_string()))
}

// ---------------------------------------------------------------------------------------------
// Snapshots (Fig. 5)

/// One snapshot: the poses of `tick` and the desired team after the records up to it.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub file_name: String,
    pub title: String,
    pub tick: u64,
    pub poses: Vec<[f64; 3]>,
    pub team: DesiredTeam,
    /// Edges (0-based, i < j) added and removed by the latest reconfiguration, and which one.
    pub added: Vec<(usize, usize)>,
    pub removed: Vec<(usize, usize)>,
    pub changed_by: Option<String>,
    /// Lines shown under the legend (what happened, the verdict).
    pub notes: Vec<String>,
}

/// The reconfiguration a snapshot shows in colour: its added and removed edges, and its name.
#[derive(Debug, Clone, Default)]
struct LatestChange {
    added: Vec<(usize, usize)>,
    removed: Vec<(usize, usize)>,
    by: Option<String>,
}

fn snapshot(file_name: String, title: String, (tick, poses): (u64, Vec<[f64; 3]>), team: &DesiredTeam, change: &LatestChange, notes: Vec<String>) -> Snapshot {
    Snapshot { file_name, title, tick, poses, team: team.clone(), added: change.added.clone(), removed: change.removed.clone(), changed_by: change.by.clone(), notes }
}

fn edges0(edges: &[[usize; 2]], n: usize) -> Vec<(usize, usize)> {
    edges.iter().filter(|[i, j]| (1..=n).contains(i) && (1..=n).contains(j) && i != j).map(|&[i, j]| (i.min(j) - 1, i.max(j) - 1)).collect()
}

fn ids(v: &[usize]) -> String {
    if v.is_empty() {
        return "none".into();
    }
    v.iter().map(|i| i.to_string()).collect::<Vec<_>>().join(", ")
}

fn edge_list(e: &[[usize; 2]]) -> String {
    if e.is_empty() {
        return "none".into();
    }
    e.iter().map(|[i, j]| format!("({i},{j})")).collect::<Vec<_>>().join(" ")
}

/// The snapshots of a run in time order, and the ones that could not be placed (with why).
pub fn snapshots(s: &Scenario, r: &RunRecords) -> (Vec<Snapshot>, Vec<String>) {
    let n = s.robot_count();
    let dt = s.file.team.time_step;
    // A restarted world may have written a tick twice: the last record of a tick wins.
    let poses_at: BTreeMap<u64, &Vec<[f64; 3]>> = r.world.iter().map(|w| (w.tick, &w.poses)).collect();
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    let lookup = |tick: u64, name: &str, skipped: &mut Vec<String>| -> Option<(u64, Vec<[f64; 3]>)> {
        let Some((&t, poses)) = poses_at.range(..=tick).next_back() else {
            skipped.push(format!("{name} not drawn: no world record at or before tick {tick}"));
            return None;
        };
        if poses.len() != n {
            skipped.push(format!("{name} not drawn: the world record of tick {t} has {} poses for {n} robots", poses.len()));
            return None;
        }
        Some((t, poses.to_vec()))
    };
    let mut team = DesiredTeam::initial(s);
    let start = match poses_at.iter().next() {
        Some((&t, poses)) if poses.len() == n => Some((t, poses.to_vec())),
        Some((&t, poses)) => {
            skipped.push(format!("snapshot-start.png: the world record of tick {t} has {} poses for {n} robots; drawn at the scenario's initial poses", poses.len()));
            None
        }
        None => None,
    };
    let (t0, p0) = start.unwrap_or_else(|| (0, s.initial_poses()));
    let none = LatestChange::default();
    out.push(snapshot("snapshot-start.png".into(), format!("Start — tick {t0} (t = {:.2} s)", t0 as f64 * dt), (t0, p0), &team, &none, vec!["initial communication graph".into()]));
    // The latest reconfiguration: its added and removed edges, and its name.
    let mut latest = LatestChange::default();
    let (mut faults, mut changes) = (0usize, 0usize);
    for b in &r.base {
        team.apply(b);
        match b {
            BaseRecord::Fault { tick, robot, sensor, verdict, lost_oho, added: added_ids, removed: removed_ids, decided_tick, epoch, .. } => {
                faults += 1;
                let name = format!("snapshot-fault-{faults}-tick-{decided_tick}.png");
                // A benign or catastrophic fault changes no edge: nothing is red on its
                // snapshot, and the later ones still show the last reconfiguration's.
                let (a, rm) = (edges0(added_ids, n), edges0(removed_ids, n));
                let reconfigured = !a.is_empty() || !rm.is_empty();
                let this = LatestChange { added: a, removed: rm, by: reconfigured.then(|| format!("fault {faults}")) };
                if reconfigured {
                    latest = this.clone();
                }
                if let Some(at) = lookup(*decided_tick, &name, &mut skipped) {
                    let title = format!("Fault {faults} — sensor {sensor} of robot {robot} failed at tick {tick}; decided at tick {} (t = {:.2} s)", at.0, at.0 as f64 * dt);
                    let notes = vec![
                        format!("robot {robot} lost sensor {sensor}"),
                        format!("verdict: {verdict}, epoch {epoch}"),
                        format!("lost OHO: {}", ids(lost_oho)),
                        format!("added: {}", edge_list(added_ids)),
                        format!("removed: {}", edge_list(removed_ids)),
                    ];
                    out.push(snapshot(name, title, at, &team, &this, notes));
                }
            }
            BaseRecord::TeamChanged { tick, lost, rejoined, added: a, removed: rm, epoch, .. } => {
                changes += 1;
                let name = format!("snapshot-team-change-{changes}-tick-{tick}.png");
                latest = LatestChange { added: edges0(a, n), removed: edges0(rm, n), by: Some(format!("team change {changes}")) };
                if let Some(at) = lookup(*tick, &name, &mut skipped) {
                    let title = format!("Team change {changes} — tick {} (t = {:.2} s)", at.0, at.0 as f64 * dt);
                    let notes = vec![format!("lost: {}", ids(lost)), format!("rejoined: {}", ids(rejoined)), format!("epoch {epoch}"), format!("added: {}", edge_list(a)), format!("removed: {}", edge_list(rm))];
                    out.push(snapshot(name, title, at, &team, &latest, notes));
                }
            }
            BaseRecord::Assembled { epoch, tick } => {
                let name = format!("snapshot-assembled-epoch-{epoch}-tick-{tick}.png");
                if let Some(at) = lookup(*tick, &name, &mut skipped) {
                    let title = format!("Assembled — the graph of epoch {epoch} realised at tick {} (t = {:.2} s)", at.0, at.0 as f64 * dt);
                    out.push(snapshot(name, title, at, &team, &latest, vec![format!("every desired edge of epoch {epoch} within Δ")]));
                }
            }
        }
    }
    match poses_at.iter().next_back() {
        Some((&t, poses)) if poses.len() == n => {
            let title = format!("End — tick {t} (t = {:.2} s)", t as f64 * dt);
            out.push(snapshot("snapshot-end.png".into(), title, (t, poses.to_vec()), &team, &latest, vec![format!("{faults} faults, {changes} team changes")]));
        }
        Some((&t, poses)) => skipped.push(format!("snapshot-end.png not drawn: the world record of tick {t} has {} poses for {n} robots", poses.len())),
        None => skipped.push("snapshot-end.png not drawn: the run has no world record".into()),
    }
    (out, skipped)
}

/// Margins of a chart on `area` that make one metre as long along x as along y.
struct EqualAspect {
    top: u32,
    bottom: u32,
    left: u32,
    right: u32,
}

fn equal_aspect((w, h): (u32, u32), x_span: f64, y_span: f64, margin: u32, x_label: u32, y_label: u32) -> EqualAspect {
    let pw = w.saturating_sub(2 * margin + y_label) as f64;
    let ph = h.saturating_sub(2 * margin + x_label) as f64;
    let scale = (pw / x_span).min(ph / y_span).max(0.0);
    let extra_x = (pw - scale * x_span).max(0.0) as u32;
    let extra_y = (ph - scale * y_span).max(0.0) as u32;
    EqualAspect { top: margin + extra_y / 2, bottom: margin + extra_y - extra_y / 2, left: margin + extra_x / 2, right: margin + extra_x - extra_x / 2 }
}

/// The circle of `radius` around `c` as polylines in data coordinates, cut where it leaves
/// `[x0, x1] × [y0, y1]` (plotters would otherwise flatten the outside part onto the border).
fn circle_arcs(c: [f64; 2], radius: f64, [x0, x1, y0, y1]: [f64; 4]) -> Vec<Vec<(f64, f64)>> {
    const STEPS: usize = 144;
    let point = |k: usize| {
        let a = k as f64 * std::f64::consts::TAU / STEPS as f64;
        (c[0] + radius * a.cos(), c[1] + radius * a.sin())
    };
    let inside = |(x, y): (f64, f64)| x >= x0 && x <= x1 && y >= y0 && y <= y1;
    // Start at an outside point if there is one, so no arc is split across the seam.
    let first = (0..STEPS).find(|&k| !inside(point(k))).unwrap_or(0);
    let mut arcs: Vec<Vec<(f64, f64)>> = vec![];
    let mut current = vec![];
    for k in first..=first + STEPS {
        let p = point(k % STEPS);
        if inside(p) {
            current.push(p);
        } else if !current.is_empty() {
            arcs.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        arcs.push(current);
    }
    arcs.retain(|a| a.len() > 1);
    arcs
}

/// The slice of a pie between two angles (radians clockwise from 12 o'clock), in pixel offsets.
fn sector(from: f64, to: f64, r: i32) -> Vec<(i32, i32)> {
    let steps = (((to - from) / std::f64::consts::TAU) * 48.0).ceil().max(2.0) as usize;
    let point = |a: f64| ((r as f64 * a.sin()).round() as i32, (-(r as f64) * a.cos()).round() as i32);
    let arc = (0..=steps).map(|k| point(from + (to - from) * k as f64 / steps as f64));
    if to - from >= std::f64::consts::TAU - 1e-9 {
        arc.collect()
    } else {
        std::iter::once((0, 0)).chain(arc).collect()
    }
}

/// How a legend entry is drawn.
#[derive(Debug, Clone, Copy)]
enum Glyph {
    Line { color: RGBColor, width: u32, dashed: bool },
    Swatch(RGBColor),
    Ring(RGBColor),
}

const GLYPH_WIDTH: i32 = 34;

fn draw_glyph<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, (x, y): (i32, i32), glyph: Glyph) -> Result<(), String> {
    match glyph {
        Glyph::Line { color, width, dashed: false } => area.draw(&PathElement::new(vec![(x, y), (x + GLYPH_WIDTH, y)], color.stroke_width(width))).map_err(de),
        Glyph::Line { color, width, dashed: true } => area.draw(&DashedPathElement::new(vec![(x, y), (x + GLYPH_WIDTH, y)], 7, 5, color.stroke_width(width))).map_err(de),
        Glyph::Swatch(color) => {
            area.draw(&Rectangle::new([(x + 6, y - 9), (x + 28, y + 9)], color.filled())).map_err(de)?;
            area.draw(&Rectangle::new([(x + 6, y - 9), (x + 28, y + 9)], BLACK.stroke_width(1))).map_err(de)
        }
        Glyph::Ring(color) => area.draw(&Circle::new((x + GLYPH_WIDTH / 2, y), 11, color.stroke_width(2))).map_err(de),
    }
}

/// A column of legend entries from `top`; returns the y below the last one.
fn draw_legend_column<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, top: i32, entries: &[(Glyph, String)]) -> Result<i32, String> {
    let font = (FONT, LEGEND_FONT).into_font().color(&BLACK);
    let mut y = top;
    for (glyph, label) in entries {
        draw_glyph(area, (12, y + 11), *glyph)?;
        area.draw_text(label, &font, (12 + GLYPH_WIDTH + 10, y)).map_err(de)?;
        y += 30;
    }
    Ok(y)
}

fn draw_legend_frame<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, bottom: i32) -> Result<(), String> {
    let (w, _) = area.dim_in_pixel();
    area.draw(&Rectangle::new([(2, 4), (w as i32 - 14, bottom)], BLACK.stroke_width(1))).map_err(de)
}

/// Draws one snapshot (Fig. 5): the arena on the left, the legend and notes on the right.
pub fn draw_snapshot<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, s: &Scenario, snap: &Snapshot) -> Result<(), String> {
    area.fill(&WHITE).map_err(de)?;
    let (w, _) = area.dim_in_pixel();
    let (arena_area, legend_area) = area.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
    let arena_area = arena_area.margin(10, 0, 0, 0).titled(&snap.title, (FONT, TITLE_FONT)).map_err(de)?;
    let [x0, x1, y0, y1] = s.file.team.arena;
    let delta = s.file.team.communication_range;
    let (x_label, y_label) = (52, 72);
    let m = equal_aspect(arena_area.dim_in_pixel(), x1 - x0, y1 - y0, 12, x_label, y_label);
    let mut chart = ChartBuilder::on(&arena_area)
        .margin_top(m.top)
        .margin_bottom(m.bottom)
        .margin_left(m.left)
        .margin_right(m.right)
        .x_label_area_size(x_label)
        .y_label_area_size(y_label)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(de)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .x_label_formatter(&|v| format!("{v:.1}"))
        .y_label_formatter(&|v| format!("{v:.1}"))
        .label_style((FONT, LABEL_FONT))
        .axis_desc_style((FONT, AXIS_FONT))
        .bold_line_style(RGBColor(228, 228, 228))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(de)?;
    let n = snap.poses.len();
    let centre = |i: usize| (snap.poses[i][0], snap.poses[i][1]);
    let in_range = |i: usize, j: usize| distance(reference_point(snap.poses[i]), reference_point(snap.poses[j])) <= delta;
    let alive = |i: usize| i >= 128 || snap.team.alive & (1u128 << i) != 0;
    // The Δ range of every robot, under everything else; stronger around the robots of the
    // added edges, which have to come within it.
    let is_added = |e: &(usize, usize)| snap.added.contains(e);
    let moving = |i: usize| snap.added.iter().any(|&(a, b)| a == i || b == i);
    for i in (0..n).filter(|&i| alive(i)) {
        let style = if moving(i) { RANGE_COLOR.stroke_width(2) } else { RANGE_COLOR.mix(0.35).stroke_width(1) };
        chart.draw_series(circle_arcs(reference_point(snap.poses[i]), delta, s.file.team.arena).into_iter().map(|arc| PathElement::new(arc, style))).map_err(de)?;
    }
    let (mut any_pending, mut any_added_pending, mut any_added_in_range) = (false, false, false);
    for &(i, j) in snap.removed.iter().filter(|&&(i, j)| i < n && j < n && !snap.team.graph.has_edge(i, j)) {
        chart.draw_series(std::iter::once(DashedPathElement::new(vec![centre(i), centre(j)], 4, 6, REMOVED_EDGE_COLOR.stroke_width(2)))).map_err(de)?;
    }
    // Added edges last, so they stay visible where edges cross.
    let mut edges: Vec<(usize, usize)> = snap.team.graph.edges().into_iter().filter(|&(i, j)| i < n && j < n).collect();
    edges.sort_by_key(is_added);
    for (i, j) in edges {
        let added = is_added(&(i, j));
        let style = if added { ADDED_EDGE_COLOR.stroke_width(4) } else { EDGE_COLOR.stroke_width(2) };
        if in_range(i, j) {
            any_added_in_range |= added;
            chart.draw_series(std::iter::once(PathElement::new(vec![centre(i), centre(j)], style))).map_err(de)?;
        } else {
            any_pending |= !added;
            any_added_pending |= added;
            chart.draw_series(std::iter::once(DashedPathElement::new(vec![centre(i), centre(j)], 10, 7, style))).map_err(de)?;
        }
    }
    let initial = &s.initial_resources;
    let mut any_failed = false;
    let id_font = (FONT, 20, FontStyle::Bold).into_font().color(&BLACK);
    for i in 0..n {
        let had: Vec<usize> = set_members(initial.get(i).copied().unwrap_or(0)).collect();
        let has = snap.team.resources.get(i).copied().unwrap_or(0);
        let opacity = if alive(i) { 1.0 } else { 0.35 };
        let slice = std::f64::consts::TAU / had.len().max(1) as f64;
        let heading = snap.poses[i][2];
        let nose = ((PIE_RADIUS as f64 + 10.0) * heading.cos()).round() as i32;
        let nose_y = (-(PIE_RADIUS as f64 + 10.0) * heading.sin()).round() as i32;
        let base = EmptyElement::at(centre(i))
            + PathElement::new(vec![(0, 0), (nose, nose_y)], BLACK.mix(opacity).stroke_width(4))
            + Circle::new((0, 0), PIE_RADIUS, WHITE.filled());
        chart.draw_series(std::iter::once(base)).map_err(de)?;
        for (k, &sensor) in had.iter().enumerate() {
            let failed = has & (1 << sensor) == 0;
            any_failed |= failed;
            let color = if failed { FAILED_SENSOR_COLOR } else { sensor_color(sensor) };
            let piece = EmptyElement::at(centre(i)) + Polygon::new(sector(k as f64 * slice, (k + 1) as f64 * slice, PIE_RADIUS), color.mix(opacity).filled());
            chart.draw_series(std::iter::once(piece)).map_err(de)?;
        }
        let label = if alive(i) { format!("{}", i + 1) } else { format!("{} (lost)", i + 1) };
        let outline = EmptyElement::at(centre(i))
            + Circle::new((0, 0), PIE_RADIUS, BLACK.mix(opacity).stroke_width(2))
            + Text::new(label, (PIE_RADIUS - 2, -PIE_RADIUS - 22), id_font.clone());
        chart.draw_series(std::iter::once(outline)).map_err(de)?;
    }
    // The legend: only what this snapshot shows.
    let mut entries: Vec<(Glyph, String)> = (0..s.team.sensor_count()).map(|k| (Glyph::Swatch(sensor_color(k)), format!("sensor {}", k + 1))).collect();
    if any_failed {
        entries.push((Glyph::Swatch(FAILED_SENSOR_COLOR), "failed sensor".into()));
    }
    entries.push((Glyph::Line { color: EDGE_COLOR, width: 2, dashed: false }, "desired edge, within Δ".into()));
    if any_pending {
        entries.push((Glyph::Line { color: EDGE_COLOR, width: 2, dashed: true }, "desired edge, not yet within Δ".into()));
    }
    let by = snap.changed_by.as_deref().unwrap_or("the last reconfiguration");
    if any_added_in_range {
        entries.push((Glyph::Line { color: ADDED_EDGE_COLOR, width: 4, dashed: false }, format!("added by {by}")));
    }
    if any_added_pending {
        entries.push((Glyph::Line { color: ADDED_EDGE_COLOR, width: 4, dashed: true }, format!("added by {by}, not yet within Δ")));
    }
    if !snap.removed.is_empty() {
        entries.push((Glyph::Line { color: REMOVED_EDGE_COLOR, width: 2, dashed: true }, format!("removed by {by}")));
    }
    entries.push((Glyph::Ring(RANGE_COLOR), format!("communication range Δ = {delta:.2} m")));
    let bottom = draw_legend_column(&legend_area, 16, &entries)?;
    draw_legend_frame(&legend_area, bottom + 4)?;
    let font = (FONT, LEGEND_FONT).into_font().color(&BLACK);
    for (k, note) in snap.notes.iter().enumerate() {
        legend_area.draw_text(note, &font, (12, bottom + 22 + 28 * k as i32)).map_err(de)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Time plots (Figs. 6 and 7)

/// The ticks the time plots mark: faults and the reconfiguration intervals.
#[derive(Debug, Clone, PartialEq)]
pub struct Timeline {
    /// Seconds per tick.
    pub dt: f64,
    /// The last tick of the run.
    pub end_tick: u64,
    /// Every fault's tick.
    pub faults: Vec<u64>,
    /// From a reconfiguring fault's tick to the tick its graph was assembled (the run's end if
    /// it never was).
    pub reconfigurations: Vec<(u64, u64)>,
}

impl Timeline {
    pub fn of(s: &Scenario, r: &RunRecords) -> Self {
        let end_tick = r.world.iter().map(|w| w.tick).chain(r.agents.iter().flatten().map(|a| a.tick)).max().unwrap_or(0);
        let summary = summarize(s, r);
        Self {
            dt: s.file.team.time_step,
            end_tick,
            faults: summary.faults.iter().map(|f| f.tick).collect(),
            reconfigurations: summary.faults.iter().filter(|f| f.verdict == ipc_types::Verdict::Reconfigured).map(|f| (f.tick, f.assembled_tick.unwrap_or(end_tick).max(f.tick))).collect(),
        }
    }

    fn seconds(&self, tick: u64) -> f64 {
        tick as f64 * self.dt
    }

    /// The x range of a time plot, never empty.
    fn x_range(&self) -> std::ops::Range<f64> {
        0.0..self.seconds(self.end_tick).max(self.dt).max(1e-9)
    }
}

/// The last record of each tick (a restarted agent may have recorded a tick twice).
fn agent_records_by_tick(records: &[AgentRecord]) -> BTreeMap<u64, &AgentRecord> {
    records.iter().map(|a| (a.tick, a)).collect()
}

/// Robots (1-based) that lost OHO at some point: named in a fault's `lost_oho`, or an agent
/// that reported `oho == false`.
pub fn robots_that_lost_oho(r: &RunRecords) -> Vec<usize> {
    let mut lost: BTreeSet<usize> = BTreeSet::new();
    for b in &r.base {
        if let BaseRecord::Fault { lost_oho, .. } = b {
            lost.extend(lost_oho.iter().copied());
        }
    }
    for (i, records) in r.agents.iter().enumerate() {
        if records.iter().any(|a| !a.oho) {
            lost.insert(i + 1);
        }
    }
    lost.into_iter().filter(|&i| i >= 1 && i <= r.agents.len()).collect()
}

/// The estimation error of one robot at one tick, per axis (x, y, z): the mean absolute error
/// over the drones (`outputs::axis_errors`) and its min and max over the drones. For an
/// explicit process the three are over the whole state (all axes the same).
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorSample {
    pub tick: u64,
    pub mean: [f64; 3],
    pub min: [f64; 3],
    pub max: [f64; 3],
}

/// The error samples of robot `robot` (1-based): every agent record with the truth of its tick
/// and a finite estimate.
pub fn error_samples(s: &Scenario, r: &RunRecords, robot: usize) -> Vec<ErrorSample> {
    let truth: BTreeMap<u64, &Vec<f64>> = r.world.iter().map(|w| (w.tick, &w.state)).collect();
    let Some(records) = robot.checked_sub(1).and_then(|i| r.agents.get(i)) else { return vec![] };
    let mut out = Vec::new();
    for (tick, a) in agent_records_by_tick(records) {
        let Some(t) = truth.get(&tick) else { continue };
        let n = a.estimate.len().min(t.len());
        if n == 0 {
            continue;
        }
        let abs: Vec<f64> = (0..n).map(|k| (a.estimate[k] - t[k]).abs()).collect();
        if abs.iter().any(|e| !e.is_finite()) {
            continue;
        }
        let per_axis = matches!(s.drones, Some(d) if d > 0 && n == 3 * d);
        let axis_of = |k: usize, axis: usize| if per_axis { k % 3 == axis } else { true };
        let mut min = [f64::INFINITY; 3];
        let mut max = [0.0f64; 3];
        for (k, e) in abs.iter().enumerate() {
            for axis in 0..3 {
                if axis_of(k, axis) {
                    min[axis] = min[axis].min(*e);
                    max[axis] = max[axis].max(*e);
                }
            }
        }
        out.push(ErrorSample { tick, mean: axis_errors(&a.estimate, t, s.drones), min, max });
    }
    out
}

/// The data of the estimation-error figure.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorFigure {
    /// One row per robot (1-based id) with its samples.
    pub rows: Vec<(usize, Vec<ErrorSample>)>,
    /// 3 (x, y, z of the swarm) or 1 (an explicit process: the whole state).
    pub axes: usize,
    pub timeline: Timeline,
    /// The robots that lost OHO (said in each row's title).
    pub lost_oho: Vec<usize>,
    /// Robots asked for but left out, with why.
    pub skipped: Vec<String>,
}

/// The estimation-error figure of `robots` (1-based; default every robot that lost OHO, or
/// robot 1 if none did); `Err` says why nothing can be drawn.
pub fn estimation_error_figure(s: &Scenario, r: &RunRecords, robots: Option<&[usize]>) -> Result<ErrorFigure, String> {
    let lost_oho = robots_that_lost_oho(r);
    let mut chosen: Vec<usize> = match robots {
        Some(list) => list.to_vec(),
        None if lost_oho.is_empty() => vec![1],
        None => lost_oho.clone(),
    };
    let mut skipped = Vec::new();
    if chosen.len() > MAX_ERROR_ROBOTS {
        skipped.push(format!("estimation-error.png shows the first {MAX_ERROR_ROBOTS} of robots {}", ids(&chosen)));
        chosen.truncate(MAX_ERROR_ROBOTS);
    }
    let mut rows = Vec::new();
    for robot in chosen {
        if robot == 0 || robot > s.robot_count() {
            skipped.push(format!("estimation-error.png: robot {robot} is not in the team 1..={}", s.robot_count()));
            continue;
        }
        let samples = error_samples(s, r, robot);
        if samples.is_empty() {
            skipped.push(format!("estimation-error.png: robot {robot} has no estimate at a tick with a world record"));
            continue;
        }
        rows.push((robot, samples));
    }
    if rows.is_empty() {
        return Err(match skipped.last() {
            Some(why) => format!("no robot to show ({why})"),
            None => "no robot to show".into(),
        });
    }
    let axes = match (s.drones, rows[0].1.first()) {
        (Some(d), Some(_)) if d > 0 && s.initial_state.len() == 3 * d => 3,
        _ => 1,
    };
    Ok(ErrorFigure { rows, axes, timeline: Timeline::of(s, r), lost_oho, skipped })
}

/// The shaded reconfiguration intervals and the fault lines, under a time plot's data.
fn draw_timeline<DB: DrawingBackend>(chart: &mut ChartContext<'_, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>, t: &Timeline, y: (f64, f64)) -> Result<(), String> {
    let x_end = t.x_range().end;
    chart
        .draw_series(t.reconfigurations.iter().map(|&(a, b)| Rectangle::new([(t.seconds(a).min(x_end), y.0), (t.seconds(b).min(x_end), y.1)], RECONFIGURATION_SHADE.filled())))
        .map_err(de)?;
    for &f in &t.faults {
        let x = t.seconds(f);
        if x <= x_end {
            chart.draw_series(std::iter::once(DashedPathElement::new(vec![(x, y.0), (x, y.1)], 6, 5, FAULT_LINE_COLOR.stroke_width(1)))).map_err(de)?;
        }
    }
    Ok(())
}

const AXIS_NAMES: [&str; 3] = ["x", "y", "z"];

/// Draws the estimation-error figure (Fig. 6): one row per robot, one panel per axis.
pub fn draw_estimation_error<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, fig: &ErrorFigure) -> Result<(), String> {
    area.fill(&WHITE).map_err(de)?;
    let (header, body) = area.split_vertically(ERROR_HEADER_HEIGHT);
    let title = if fig.axes == 3 { "Mean absolute estimation error over the drones, per axis" } else { "Mean absolute estimation error over the state" };
    let header = header.titled(title, (FONT, TITLE_FONT)).map_err(de)?;
    // The legend, one row under the title.
    let entries = [
        (Glyph::Line { color: ERROR_LINE_COLOR, width: 2, dashed: false }, if fig.axes == 3 { "mean over the drones" } else { "mean over the state" }),
        (Glyph::Swatch(ERROR_BAND_COLOR), if fig.axes == 3 { "min–max over the drones" } else { "min–max over the state" }),
        (Glyph::Swatch(RECONFIGURATION_SHADE), "fault → graph assembled"),
        (Glyph::Line { color: FAULT_LINE_COLOR, width: 1, dashed: true }, "fault"),
    ];
    let font = (FONT, LEGEND_FONT).into_font().color(&BLACK);
    let mut x = 80;
    for (glyph, label) in entries {
        draw_glyph(&header, (x, 22), glyph)?;
        let (text_width, _) = header.estimate_text_size(label, &font).map_err(de)?;
        header.draw_text(label, &font, (x + GLYPH_WIDTH + 8, 11)).map_err(de)?;
        x += GLYPH_WIDTH + 8 + text_width as i32 + 40;
    }
    let t = &fig.timeline;
    let panels = body.split_evenly((fig.rows.len(), fig.axes));
    for (row, (robot, samples)) in fig.rows.iter().enumerate() {
        // One y scale per robot, so its axes compare at a glance.
        let top = samples.iter().flat_map(|s| s.max[..fig.axes].iter().copied()).fold(0.0f64, f64::max);
        let top = if top > 0.0 { top * 1.08 } else { 1.0 };
        let lost = if fig.lost_oho.contains(robot) { " (lost OHO)" } else { "" };
        for axis in 0..fig.axes {
            let panel = &panels[row * fig.axes + axis];
            let last_row = row + 1 == fig.rows.len();
            let caption = if fig.axes == 3 { format!("robot {robot}{lost} — {}", AXIS_NAMES[axis]) } else { format!("robot {robot}{lost}") };
            let mut chart = ChartBuilder::on(panel)
                .caption(caption, (FONT, 20))
                .margin(8)
                .margin_right(18)
                .x_label_area_size(if last_row { 50 } else { 30 })
                .y_label_area_size(if axis == 0 { 86 } else { 64 })
                .build_cartesian_2d(t.x_range(), 0.0..top)
                .map_err(de)?;
            let mut mesh = chart.configure_mesh();
            mesh.label_style((FONT, LABEL_FONT))
                .axis_desc_style((FONT, AXIS_FONT))
                .light_line_style(WHITE.mix(0.0))
                .bold_line_style(RGBColor(235, 235, 235))
                .x_labels(8)
                .x_label_formatter(&|v| format_tick(*v))
                .y_labels(5)
                .y_label_formatter(&|v| format_tick(*v));
            if last_row {
                mesh.x_desc("time (s)");
            }
            if axis == 0 {
                mesh.y_desc(if fig.axes == 3 { "|error| (m)" } else { "|error|" });
            }
            mesh.draw().map_err(de)?;
            draw_timeline(&mut chart, t, (0.0, top))?;
            // The band as one quadrilateral per step: a single polygon of thousands of
            // vertices is beyond the rasteriser's even-odd fill.
            let band = samples.windows(2).map(|p| {
                let (a, b) = (t.seconds(p[0].tick), t.seconds(p[1].tick));
                Polygon::new(vec![(a, p[0].max[axis]), (b, p[1].max[axis]), (b, p[1].min[axis]), (a, p[0].min[axis])], ERROR_BAND_COLOR.filled())
            });
            chart.draw_series(band).map_err(de)?;
            // Segment by segment: plotters mitres the joins of a thick polyline, and a noisy
            // series' sharp turns would grow long spikes.
            let mean = samples.windows(2).map(|p| PathElement::new(vec![(t.seconds(p[0].tick), p[0].mean[axis]), (t.seconds(p[1].tick), p[1].mean[axis])], ERROR_LINE_COLOR.stroke_width(2)));
            chart.draw_series(mean).map_err(de)?;
        }
    }
    Ok(())
}

/// Short tick labels: 0.05, 0.1, 1.5e-3.
fn format_tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 0.01 && v.abs() < 1000.0 {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.1e}")
    }
}

/// One robot's λ_min(O_i) over time.
#[derive(Debug, Clone, PartialEq)]
pub struct LambdaSeries {
    /// 1-based.
    pub robot: usize,
    pub lost_oho: bool,
    pub points: Vec<(u64, f64)>,
}

/// The data of the λ_min figure.
#[derive(Debug, Clone, PartialEq)]
pub struct LambdaFigure {
    pub series: Vec<LambdaSeries>,
    pub timeline: Timeline,
    /// The y axis: O_i is in seconds (the Gramian integrates over time) when the sensor
    /// matrices are dimensionless, as the swarm's position sensors are.
    pub y_label: String,
}

/// λ_min of every robot that recorded any; `Err` says why nothing can be drawn.
pub fn lambda_figure(s: &Scenario, r: &RunRecords) -> Result<LambdaFigure, String> {
    let lost = robots_that_lost_oho(r);
    let series: Vec<LambdaSeries> = r
        .agents
        .iter()
        .enumerate()
        .map(|(i, records)| LambdaSeries {
            robot: i + 1,
            lost_oho: lost.contains(&(i + 1)),
            points: agent_records_by_tick(records).into_iter().filter(|(_, a)| a.lambda_min.is_finite()).map(|(t, a)| (t, a.lambda_min)).collect(),
        })
        .filter(|l| !l.points.is_empty())
        .collect();
    if series.is_empty() {
        return Err("no agent recorded λ_min".into());
    }
    let y_label = if s.drones.is_some() { "λ_min(O_i) (s)" } else { "λ_min(O_i)" };
    Ok(LambdaFigure { series, timeline: Timeline::of(s, r), y_label: y_label.into() })
}

/// Draws the λ_min figure (Fig. 7): every robot's λ_min(O_i) over time, the robots that lost
/// OHO thick, the legend in the right column.
pub fn draw_lambda_min<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, fig: &LambdaFigure) -> Result<(), String> {
    area.fill(&WHITE).map_err(de)?;
    let (w, _) = area.dim_in_pixel();
    let (plot_area, legend_area) = area.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
    let t = &fig.timeline;
    let values = fig.series.iter().flat_map(|l| l.points.iter().map(|p| p.1));
    let (lo, hi) = values.fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let hi = if hi > lo { hi + 0.08 * (hi - lo) } else { lo + 1.0 };
    let mut chart = ChartBuilder::on(&plot_area)
        .caption("Minimum eigenvalue of each robot's one-hop Gramian", (FONT, TITLE_FONT))
        .margin(16)
        .x_label_area_size(56)
        .y_label_area_size(86)
        .build_cartesian_2d(t.x_range(), lo..hi)
        .map_err(de)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(fig.y_label.as_str())
        .x_label_formatter(&|v| format_tick(*v))
        .label_style((FONT, LABEL_FONT))
        .axis_desc_style((FONT, AXIS_FONT))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(RGBColor(235, 235, 235))
        .y_label_formatter(&|v| format_tick(*v))
        .draw()
        .map_err(de)?;
    draw_timeline(&mut chart, t, (lo, hi))?;
    // Thin lines first: the thick ones are what the figure is about.
    let mut order: Vec<&LambdaSeries> = fig.series.iter().collect();
    order.sort_by_key(|l| l.lost_oho);
    for l in order {
        let width = if l.lost_oho { THICK_LINE } else { THIN_LINE };
        chart.draw_series(LineSeries::new(l.points.iter().map(|&(tick, v)| (t.seconds(tick), v)), robot_color(l.robot - 1).stroke_width(width))).map_err(de)?;
    }
    let mut entries: Vec<(Glyph, String)> = fig
        .series
        .iter()
        .map(|l| {
            let width = if l.lost_oho { THICK_LINE } else { THIN_LINE };
            (Glyph::Line { color: robot_color(l.robot - 1), width, dashed: false }, if l.lost_oho { format!("robot {} (lost OHO)", l.robot) } else { format!("robot {}", l.robot) })
        })
        .collect();
    entries.push((Glyph::Swatch(RECONFIGURATION_SHADE), "fault → graph assembled".into()));
    entries.push((Glyph::Line { color: FAULT_LINE_COLOR, width: 1, dashed: true }, "fault".into()));
    let bottom = draw_legend_column(&legend_area, 60, &entries)?;
    legend_area.draw(&Rectangle::new([(2, 48), (LEGEND_WIDTH as i32 - 14, bottom + 4)], BLACK.stroke_width(1))).map_err(de)?;
    Ok(())
}
