//! `resmon scene RUN.mcap [--tick T] [--robot R] [--out PNG]`: the top view of a recording's 3D
//! scene at one tick, drawn from its scene channels alone (`/scene/team`, robot R's
//! `/scene/sensors` and robot R's `/scene/robot_R/delta_disk`, placed by `/tf`): what Foxglove's 3D panel shows from above with
//! the layout, for a machine with no viewer. Every primitive is drawn as the scene gives it
//! (cylinders and spheres as discs, triangles filled, lines, texts); z is dropped.

use crate::plotting::{register_fonts, FONT};
use foxglove::messages::{line_primitive, Color as SceneColor, FrameTransforms, Point3, Pose, SceneEntity, SceneUpdate, Vector3};
use plotters::prelude::*;
use prost::Message;
use std::path::{Path, PathBuf};

/// Width of the picture, in pixels; its height keeps one metre as long along y as along x.
pub const SCENE_VIEW_WIDTH: u32 = 1200;
/// Pixels around the plot: caption and margins above, axis labels below and left.
const TOP: u32 = 16 + 40;
const BOTTOM: u32 = 16 + 36;
const LEFT: u32 = 16 + 48;
const RIGHT: u32 = 16;

#[derive(Debug, Clone, clap::Args)]
pub struct SceneArgs {
    /// The recording (a run directory's run.mcap).
    pub recording: PathBuf,
    /// The tick to draw (default: the last one).
    #[arg(long)]
    pub tick: Option<u64>,
    /// The robot whose Δ-disk is drawn (1-based), as the layout selects one.
    #[arg(long, default_value_t = 1)]
    pub robot: usize,
    /// Output PNG (default: scene-tick-T.png beside the recording).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
pub enum SceneViewError {
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Recording { path: PathBuf, message: String },
    #[error("{path} has no scene at tick {tick} (its scene covers ticks {first}..={last})")]
    NoTick { path: PathBuf, tick: u64, first: u64, last: u64 },
    #[error("cannot draw {path}: {message}")]
    Draw { path: PathBuf, message: String },
}

/// The scene messages of one tick.
struct TickScene {
    tick: u64,
    team: SceneUpdate,
    sensors: Option<SceneUpdate>,
    disk: Option<SceneUpdate>,
    transforms: Option<FrameTransforms>,
}

fn read_tick(path: &Path, bytes: &[u8], tick: Option<u64>, robot: usize) -> Result<TickScene, SceneViewError> {
    let bad = |message: String| SceneViewError::Recording { path: path.into(), message };
    let disk_topic = format!("/scene/robot_{robot}/delta_disk");
    // Ticks by log time, from the metrics; then the newest of each channel at or before it.
    let mut ticks: Vec<(u64, u64)> = Vec::new();
    let mut team = Vec::new();
    let (mut disks, mut tfs, mut sensors) = (Vec::new(), Vec::new(), Vec::new());
    for m in mcap::MessageStream::new(bytes).map_err(|e| bad(e.to_string()))? {
        let m = m.map_err(|e| bad(e.to_string()))?;
        match m.channel.topic.as_str() {
            "/scene/metrics" => {
                let v: serde_json::Value = serde_json::from_slice(&m.data).map_err(|e| bad(format!("/scene/metrics: {e}")))?;
                ticks.push((v["tick"].as_u64().ok_or_else(|| bad("/scene/metrics without a tick".into()))?, m.log_time));
            }
            "/scene/team" => team.push((m.log_time, m.data.into_owned())),
            "/tf" => tfs.push((m.log_time, m.data.into_owned())),
            "/scene/sensors" => sensors.push((m.log_time, m.data.into_owned())),
            t if t == disk_topic => disks.push((m.log_time, m.data.into_owned())),
            _ => {}
        }
    }
    let (Some(first), Some(last)) = (ticks.first().copied(), ticks.last().copied()) else {
        return Err(bad("the recording has no scene (no /scene/metrics): a recorder without one wrote it".into()));
    };
    let (tick, time) = match tick {
        None => last,
        Some(t) => *ticks.iter().find(|(k, _)| *k == t).ok_or(SceneViewError::NoTick { path: path.into(), tick: t, first: first.0, last: last.0 })?,
    };
    let newest = |v: &[(u64, Vec<u8>)]| v.iter().rev().find(|(t, _)| *t <= time).map(|(_, d)| d.clone());
    let decode = |d: &[u8]| SceneUpdate::decode(d).map_err(|e| bad(format!("/scene/team: {e}")));
    let mut team_now = decode(&newest(&team).ok_or_else(|| bad(format!("no /scene/team at tick {tick}")))?)?;
    // What changes rarely (the arena) was last sent some ticks before.
    for (_, d) in team.iter().rev().filter(|(t, _)| *t <= time) {
        let u = decode(d)?;
        let known: Vec<String> = team_now.entities.iter().map(|e| e.id.clone()).collect();
        let missing: Vec<SceneEntity> = u.entities.into_iter().filter(|e| !known.contains(&e.id)).collect();
        let done = missing.iter().any(|e| e.id == "arena");
        team_now.entities.extend(missing);
        if done {
            break;
        }
    }
    let team = team_now;
    let sensors = newest(&sensors).map(|d| SceneUpdate::decode(d.as_slice())).transpose().map_err(|e| bad(format!("/scene/sensors: {e}")))?;
    let disk = newest(&disks).map(|d| SceneUpdate::decode(d.as_slice())).transpose().map_err(|e| bad(format!("{disk_topic}: {e}")))?;
    let transforms = newest(&tfs).map(|d| FrameTransforms::decode(d.as_slice())).transpose().map_err(|e| bad(format!("/tf: {e}")))?;
    Ok(TickScene { tick, team, sensors, disk, transforms })
}

fn rgba(c: Option<&SceneColor>) -> RGBAColor {
    let c = c.cloned().unwrap_or(SceneColor { r: 0.5, g: 0.5, b: 0.5, a: 1.0 });
    let u = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    RGBAColor(u(c.r), u(c.g), u(c.b), c.a.clamp(0.0, 1.0))
}

/// A 2D rigid transform: the pose of a frame in the world (x, y, yaw).
#[derive(Clone, Copy)]
struct Frame2 {
    x: f64,
    y: f64,
    yaw: f64,
}

impl Frame2 {
    const WORLD: Frame2 = Frame2 { x: 0.0, y: 0.0, yaw: 0.0 };

    fn of_pose(p: Option<&Pose>) -> Self {
        let (pos, q) = (p.and_then(|p| p.position.as_ref()), p.and_then(|p| p.orientation.as_ref()));
        let yaw = q.map(|q| f64::atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))).unwrap_or(0.0);
        Frame2 { x: pos.map_or(0.0, |p| p.x), y: pos.map_or(0.0, |p| p.y), yaw }
    }

    fn then(self, inner: Frame2) -> Frame2 {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        Frame2 { x: self.x + c * inner.x - s * inner.y, y: self.y + s * inner.x + c * inner.y, yaw: self.yaw + inner.yaw }
    }

    fn apply(self, p: &Point3) -> (f64, f64) {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        (self.x + c * p.x - s * p.y, self.y + s * p.x + c * p.y)
    }
}

/// Which primitives of an entity to draw: the filled ones (cylinders, triangles), the marks on
/// top (lines, arrows, spheres, texts), or both.
#[derive(Clone, Copy, PartialEq)]
enum Parts {
    Fills,
    Marks,
    All,
}

fn draw_entity<DB: DrawingBackend>(chart: &mut ChartContext<'_, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>>, e: &SceneEntity, frame: Frame2, px_per_m: f64, parts: Parts) -> Result<(), String> {
    let de = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    // Cylinders and spheres are discs seen from above (a sphere at least 2 px, to stay visible).
    let disc = |chart: &mut ChartContext<'_, DB, _>, pose, size: Option<&Vector3>, color, min_px: f64| {
        let f = frame.then(Frame2::of_pose(pose));
        let r = size.map_or(0.0, |s| s.x / 2.0);
        chart.draw_series(std::iter::once(Circle::new((f.x, f.y), (r * px_per_m).round().max(min_px) as i32, rgba(color).filled()))).map(drop).map_err(de)
    };
    if parts != Parts::Marks {
        for c in &e.cylinders {
            disc(chart, c.pose.as_ref(), c.size.as_ref(), c.color.as_ref(), 1.0)?;
        }
        for t in &e.triangles {
            let f = frame.then(Frame2::of_pose(t.pose.as_ref()));
            // Indexed when it has indices (three per triangle), else three points per triangle.
            let corners: Vec<&Point3> = if t.indices.is_empty() { t.points.iter().collect() } else { t.indices.iter().filter_map(|&k| t.points.get(k as usize)).collect() };
            for tri in corners.chunks_exact(3) {
                chart.draw_series(std::iter::once(Polygon::new(tri.iter().map(|p| f.apply(p)).collect::<Vec<_>>(), rgba(t.color.as_ref()).filled()))).map_err(de)?;
            }
        }
    }
    if parts == Parts::Fills {
        return Ok(());
    }
    for l in &e.lines {
        let f = frame.then(Frame2::of_pose(l.pose.as_ref()));
        let pts: Vec<(f64, f64)> = l.points.iter().map(|p| f.apply(p)).collect();
        let style = rgba(l.color.as_ref()).stroke_width(((l.thickness * px_per_m).round() as u32).max(1));
        let segments: Vec<Vec<(f64, f64)>> = match line_primitive::Type::try_from(l.r#type) {
            Ok(line_primitive::Type::LineList) => pts.chunks_exact(2).map(|s| s.to_vec()).collect(),
            Ok(line_primitive::Type::LineLoop) => vec![pts.iter().chain(pts.first()).copied().collect()],
            _ => vec![pts],
        };
        for s in segments {
            chart.draw_series(std::iter::once(PathElement::new(s, style))).map_err(de)?;
        }
    }
    for a in &e.arrows {
        let f = frame.then(Frame2::of_pose(a.pose.as_ref()));
        let len = a.shaft_length + a.head_length;
        chart.draw_series(std::iter::once(PathElement::new(vec![(f.x, f.y), (f.x + len * f.yaw.cos(), f.y + len * f.yaw.sin())], rgba(a.color.as_ref()).stroke_width(2)))).map_err(de)?;
    }
    for s in &e.spheres {
        disc(chart, s.pose.as_ref(), s.size.as_ref(), s.color.as_ref(), 2.0)?;
    }
    for t in &e.texts {
        let f = frame.then(Frame2::of_pose(t.pose.as_ref()));
        chart.draw_series(std::iter::once(Text::new(t.text.clone(), (f.x, f.y), (FONT, 20.0).into_font().color(&rgba(t.color.as_ref()))))).map_err(de)?;
    }
    Ok(())
}

/// The view: the lines' extent (the arena, the edges, the Δ-disk) with a margin, in metres.
fn view(scene: &TickScene) -> ((f64, f64), (f64, f64)) {
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for e in &scene.team.entities {
        for l in &e.lines {
            xs.extend(l.points.iter().map(|p| p.x));
            ys.extend(l.points.iter().map(|p| p.y));
        }
    }
    let span = |v: &[f64]| (v.iter().copied().fold(f64::INFINITY, f64::min) - 0.15, v.iter().copied().fold(f64::NEG_INFINITY, f64::max) + 0.15);
    if xs.is_empty() { ((-2.0, 2.0), (-1.2, 1.2)) } else { (span(&xs), span(&ys)) }
}

/// The picture's size for `view`: equal scales on both axes.
fn size(((x0, x1), (y0, y1)): ((f64, f64), (f64, f64))) -> (u32, u32) {
    let plot_w = (SCENE_VIEW_WIDTH - LEFT - RIGHT) as f64;
    (SCENE_VIEW_WIDTH, (plot_w * (y1 - y0) / (x1 - x0)).round() as u32 + TOP + BOTTOM)
}

/// Draws the top view of `scene` into `area`, sized by [`size`].
fn draw<DB: DrawingBackend>(area: &DrawingArea<DB, plotters::coord::Shift>, scene: &TickScene, robot: usize, title: &str) -> Result<(), String> {
    area.fill(&WHITE).map_err(|e| e.to_string())?;
    let ((x0, x1), (y0, y1)) = view(scene);
    let mut chart = ChartBuilder::on(area).caption(title, (FONT, 26)).margin(16).x_label_area_size(BOTTOM - 16).y_label_area_size(LEFT - 16).build_cartesian_2d(x0..x1, y0..y1).map_err(|e| e.to_string())?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").label_style((FONT, 16)).light_line_style(RGBAColor(0, 0, 0, 0.05)).draw().map_err(|e| e.to_string())?;
    let px_per_m = (SCENE_VIEW_WIDTH - LEFT - RIGHT) as f64 / (x1 - x0);
    // The Δ-disk and the pies lie in their robot's frame; `/tf` places them.
    let frame_of = |child: &str| scene.transforms.as_ref().and_then(|t| t.transforms.iter().find(|f| f.child_frame_id == child)).map(|f| Frame2::of_pose(Some(&Pose { position: f.translation, orientation: f.rotation }))).unwrap_or(Frame2::WORLD);
    if let Some(disk) = &scene.disk {
        let frame = frame_of(&format!("robot_{robot}"));
        for e in &disk.entities {
            draw_entity(&mut chart, e, frame, px_per_m, Parts::All)?;
        }
    }
    // Edges and the arena under the robots, the pies on their bodies under their heading and
    // id, drones on top.
    let of_kind = |prefix: &'static str| scene.team.entities.iter().filter(move |e| e.id.starts_with(prefix));
    for e in scene.team.entities.iter().filter(|e| !e.id.starts_with("drone/") && !e.id.starts_with("robot/")) {
        draw_entity(&mut chart, e, Frame2::WORLD, px_per_m, Parts::All)?;
    }
    for e in of_kind("robot/") {
        draw_entity(&mut chart, e, Frame2::WORLD, px_per_m, Parts::Fills)?;
    }
    for e in scene.sensors.iter().flat_map(|u| &u.entities) {
        draw_entity(&mut chart, e, frame_of(&e.frame_id), px_per_m, Parts::All)?;
    }
    for e in of_kind("robot/") {
        draw_entity(&mut chart, e, Frame2::WORLD, px_per_m, Parts::Marks)?;
    }
    for e in of_kind("drone/") {
        draw_entity(&mut chart, e, Frame2::WORLD, px_per_m, Parts::All)?;
    }
    Ok(())
}

/// Writes the picture; returns a line naming it.
pub fn run(args: &SceneArgs) -> Result<String, SceneViewError> {
    let path = &args.recording;
    let bytes = std::fs::read(path).map_err(|source| SceneViewError::Read { path: path.clone(), source })?;
    let scene = read_tick(path, &bytes, args.tick, args.robot)?;
    let out = args.out.clone().unwrap_or_else(|| path.with_file_name(format!("scene-tick-{}.png", scene.tick)));
    register_fonts();
    let title = format!("{} — tick {}, Δ-disk of robot {}", path.display(), scene.tick, args.robot);
    let root = BitMapBackend::new(&out, size(view(&scene))).into_drawing_area();
    let fail = |message: String| SceneViewError::Draw { path: out.clone(), message };
    draw(&root, &scene, args.robot, &title).map_err(fail)?;
    root.present().map_err(|e| fail(e.to_string()))?;
    Ok(format!("{}: the scene of tick {}", out.display(), scene.tick))
}

#[cfg(test)]
mod tests {
    use super::*;
    use foxglove::messages::{FrameTransform, LinePrimitive, Quaternion, TriangleListPrimitive};

    const PIE: [u8; 3] = [10, 200, 30];

    /// A scene of one robot frame at `robot_x` with a pie (an indexed fan of two triangles) in it,
    /// and an arena line that fixes the view.
    fn scene(robot_x: f64) -> TickScene {
        let p = |x: f64, y: f64| Point3 { x, y, z: 0.0 };
        let arena = LinePrimitive { r#type: line_primitive::Type::LineLoop as i32, thickness: 0.01, points: vec![p(-1.0, -1.0), p(1.0, -1.0), p(1.0, 1.0), p(-1.0, 1.0)], ..Default::default() };
        let team = SceneUpdate { deletions: vec![], entities: vec![SceneEntity { id: "arena".into(), lines: vec![arena], ..Default::default() }] };
        let c = |v: u8| v as f64 / 255.0;
        let fan = TriangleListPrimitive { points: vec![p(0.0, 0.0), p(0.1, 0.0), p(0.0, 0.1), p(-0.1, 0.0)], indices: vec![0, 1, 2, 0, 2, 3], color: Some(SceneColor { r: c(PIE[0]), g: c(PIE[1]), b: c(PIE[2]), a: 1.0 }), ..Default::default() };
        let sensors = SceneUpdate { deletions: vec![], entities: vec![SceneEntity { id: "sensors/1".into(), frame_id: "robot_1".into(), frame_locked: true, triangles: vec![fan], ..Default::default() }] };
        let tf = FrameTransform { child_frame_id: "robot_1".into(), translation: Some(Vector3 { x: robot_x, y: 0.0, z: 0.0 }), rotation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }), ..Default::default() };
        TickScene { tick: 0, team, sensors: Some(sensors), disk: None, transforms: Some(FrameTransforms { transforms: vec![tf] }) }
    }

    /// The pie's pixels: how many, and their mean column.
    fn pie_pixels(scene: &TickScene) -> (usize, f64) {
        let (w, h) = size(view(scene));
        let mut buf = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            register_fonts();
            draw(&root, scene, 1, "test").unwrap();
            root.present().unwrap();
        }
        let cols: Vec<usize> = buf.chunks_exact(3).enumerate().filter(|(_, px)| *px == PIE).map(|(k, _)| k % w as usize).collect();
        (cols.len(), cols.iter().sum::<usize>() as f64 / cols.len().max(1) as f64)
    }

    #[test]
    fn an_indexed_pie_is_filled_where_its_robots_frame_puts_it() {
        let (at_0, x_0) = pie_pixels(&scene(0.0));
        let (at_half, x_half) = pie_pixels(&scene(0.5));
        // The fan's two triangles cover 2 × 0.1²/2 m², at px_per_m² pixels a square metre (within
        // 10 %: the rasterised edges).
        let ((x0, x1), _) = view(&scene(0.0));
        let px_per_m = (SCENE_VIEW_WIDTH - LEFT - RIGHT) as f64 / (x1 - x0);
        let area = 0.5 * 0.1 * 0.1 * 2.0 * px_per_m * px_per_m;
        assert!((at_0 as f64 - area).abs() < 0.1 * area, "{at_0} pixels, a triangle fan of {area:.0}");
        // Rasterised at another sub-pixel offset: a few edge pixels differ.
        assert!((at_0 as f64 - at_half as f64).abs() < 0.05 * area, "{at_0} and {at_half} pixels");
        assert!((x_half - x_0 - 0.5 * px_per_m).abs() < 1.0, "moved by {} px, /tf by {} px", x_half - x_0, 0.5 * px_per_m);
    }
}
