//! `resmon study`: the fault-tolerance studies of the paper's Figs. 8 and 9 (the logic and its
//! semantics: `planner::study`).
//!
//! - `resmon study tolerance [--sequences 20] [--seed S] [--out DIR]`: random fault sequences from
//!   the scenario's initial Γ and graph; writes `DIR/tolerance.csv` and `DIR/tolerance.png`.
//! - `resmon study density [--per-density 10] [--seed S] [--out DIR]`: random initial Γ at mean
//!   resources per robot 1.2, 1.6, …, 4.0 on the scenario's initial graph, one fault sequence
//!   each; writes `DIR/density.csv` and `DIR/density.png`.
//!
//! Both print progress on stderr (one line per sequence) and return a summary table. CSV rows:
//! one per sequence and policy, ids 1-based; the collective bound repeats on each policy's row.

use reports::plotting::{register_fonts, FONT};
use planner::study::{
    bound_stats, density_points, density_study, paper_densities, summarize, tolerance_study, CountStats, DensityConfig, DensityRecord, PolicySummary, Progress,
    StudyPolicy, ToleranceConfig, ToleranceRecord,
};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Width × height of both figures, in pixels.
pub const PLOT_SIZE: (u32, u32) = (1000, 600);

const DEFAULT_OUT: &str = "study";
const DEFAULT_POLICIES: &str = "exact,paper,greedy,random";

#[derive(Debug, clap::Subcommand)]
pub enum StudyCommand {
    /// Fig. 8: faults tolerated by each policy along random fault sequences from the scenario's initial Γ.
    Tolerance(ToleranceArgs),
    /// Fig. 9: faults tolerated against the mean number of resources per robot (random initial Γ).
    Density(DensityArgs),
}

/// Options both studies share.
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Study seed: every random draw (fault orders, Γ, the random policy) derives from it.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory (created if missing).
    #[arg(long, default_value = DEFAULT_OUT)]
    pub out: PathBuf,
    /// Scenario file (TOML); the embedded paper scenario when omitted.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Policies to compare, comma-separated: exact, paper, greedy, random (the baselines act upon
    /// every fault, as in the paper), greedy:oho-lost, random:oho-lost (only upon a fault that
    /// breaks team OHO).
    #[arg(long, value_delimiter = ',', default_value = DEFAULT_POLICIES)]
    pub policies: Vec<StudyPolicy>,
    /// No progress lines on stderr.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Clone, clap::Args)]
pub struct ToleranceArgs {
    /// Number of random fault sequences.
    #[arg(long, default_value_t = 20)]
    pub sequences: usize,
    #[command(flatten)]
    pub common: CommonArgs,
}

#[derive(Debug, Clone, clap::Args)]
pub struct DensityArgs {
    /// Random initial resource distributions (each with one fault sequence) per density.
    #[arg(long, default_value_t = 10)]
    pub per_density: usize,
    /// Mean resources per robot to study, comma-separated (default 1.2,1.6,…,4.0 as in the paper).
    #[arg(long, value_delimiter = ',')]
    pub densities: Option<Vec<f64>>,
    #[command(flatten)]
    pub common: CommonArgs,
}

#[derive(Debug, Error)]
pub enum StudyError {
    #[error("{0}")]
    Scenario(#[from] team_model::ScenarioError),
    #[error("{0}")]
    Study(#[from] planner::study::StudyError),
    #[error("cannot {action} {path}: {source}")]
    Io { action: &'static str, path: PathBuf, source: std::io::Error },
    #[error("cannot draw {path}: {message}")]
    Plot { path: PathBuf, message: String },
}

/// Runs a study: writes its CSV and PNG and returns the summary to print.
pub fn run(cmd: &StudyCommand) -> Result<String, StudyError> {
    match cmd {
        StudyCommand::Tolerance(args) => run_tolerance(args),
        StudyCommand::Density(args) => run_density(args),
    }
}

fn progress_printer(quiet: bool) -> impl FnMut(Progress) {
    let started = std::time::Instant::now();
    move |p: Progress| {
        if quiet {
            return;
        }
        let elapsed = started.elapsed().as_secs_f64();
        match p.density {
            Some(d) => eprintln!("density {} ({}/{} overall): sequence {}/{}  [{elapsed:.1} s]", format_density(d), p.completed, p.total, p.sequence, p.sequences),
            None => eprintln!("sequence {}/{}  [{elapsed:.1} s]", p.sequence, p.sequences),
        }
    }
}

fn create_out_dir(dir: &Path) -> Result<(), StudyError> {
    std::fs::create_dir_all(dir).map_err(|source| StudyError::Io { action: "create", path: dir.to_path_buf(), source })
}

fn write_file(path: &Path, text: &str) -> Result<(), StudyError> {
    std::fs::write(path, text).map_err(|source| StudyError::Io { action: "write", path: path.to_path_buf(), source })
}

fn run_tolerance(args: &ToleranceArgs) -> Result<String, StudyError> {
    let c = &args.common;
    let scenario = team_model::embedded::load_scenario(c.scenario.as_deref())?;
    create_out_dir(&c.out)?;
    let config = ToleranceConfig { sequences: args.sequences, seed: c.seed, policies: c.policies.clone() };
    let records = tolerance_study(&scenario.team, &scenario.initial_resources, &scenario.initial_graph, &config, &mut progress_printer(c.quiet))?;
    let csv_path = c.out.join("tolerance.csv");
    write_file(&csv_path, &tolerance_csv(&records))?;
    let png_path = c.out.join("tolerance.png");
    write_png(&png_path, |area| draw_tolerance(area, &records, &c.policies))?;
    let resources: usize = scenario.initial_resources.iter().map(|g| g.count_ones() as usize).sum();
    let mut text = format!(
        "tolerance study: {} fault sequences, {} robots, {} initial resources, seed {}\n",
        args.sequences,
        scenario.robot_count(),
        resources,
        c.seed
    );
    text += &summary_table(&summarize(records.iter().map(|r| &r.outcome), &c.policies), bound_stats(records.iter().map(|r| &r.outcome)));
    let _ = writeln!(text, "wrote {} and {}", csv_path.display(), png_path.display());
    Ok(text)
}

fn run_density(args: &DensityArgs) -> Result<String, StudyError> {
    let c = &args.common;
    let scenario = team_model::embedded::load_scenario(c.scenario.as_deref())?;
    create_out_dir(&c.out)?;
    let densities = args.densities.clone().unwrap_or_else(paper_densities);
    let config = DensityConfig { densities, per_density: args.per_density, seed: c.seed, policies: c.policies.clone() };
    let records = density_study(&scenario.team, &scenario.initial_graph, &config, &mut progress_printer(c.quiet))?;
    let csv_path = c.out.join("density.csv");
    write_file(&csv_path, &density_csv(&records))?;
    let png_path = c.out.join("density.png");
    write_png(&png_path, |area| draw_density(area, &records, &c.policies))?;
    let mut text = format!(
        "density study: {} densities × {} initial distributions (one fault sequence each), {} robots, seed {}\n",
        config.densities.len(),
        args.per_density,
        scenario.robot_count(),
        c.seed
    );
    text += &summary_table(&summarize(records.iter().map(|r| &r.outcome), &c.policies), bound_stats(records.iter().map(|r| &r.outcome)));
    text += "\nmean faults tolerated per density:\n";
    text += &density_table(&records, &c.policies);
    let _ = writeln!(text, "wrote {} and {}", csv_path.display(), png_path.display());
    Ok(text)
}

/// A density as written in files and tables: shortest decimal, no binary noise (1.2, not 1.2000000000000002).
pub fn format_density(d: f64) -> String {
    format!("{}", (d * 1e6).round() / 1e6)
}

/// `sequence,policy,tolerated,collective_bound`, one row per sequence and policy.
pub fn tolerance_csv(records: &[ToleranceRecord]) -> String {
    let mut out = String::from("sequence,policy,tolerated,collective_bound\n");
    for r in records {
        for run in &r.outcome.runs {
            let _ = writeln!(out, "{},{},{},{}", r.sequence, run.policy, run.tolerated, r.outcome.collective_bound);
        }
    }
    out
}

/// `sequence,density,policy,tolerated,collective_bound`; `density` is the requested mean
/// resources per robot, `sequence` counts within its density from 1.
pub fn density_csv(records: &[DensityRecord]) -> String {
    let mut out = String::from("sequence,density,policy,tolerated,collective_bound\n");
    for r in records {
        for run in &r.outcome.runs {
            let _ = writeln!(out, "{},{},{},{},{}", r.sequence, format_density(r.density), run.policy, run.tolerated, r.outcome.collective_bound);
        }
    }
    out
}

fn millis(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Per policy: mean, min and max tolerated, sequences equal to the bound, planning times.
pub fn summary_table(summaries: &[PolicySummary], bound: Option<CountStats>) -> String {
    let mut out = format!("{:<15} {:>14} {:>9} {:>5} {:>5} {:>10} {:>12} {:>12}\n", "policy", "mean tolerated", "= bound", "min", "max", "decisions", "ms/decision", "slowest ms");
    for s in summaries {
        let per_decision = if s.decisions == 0 { 0.0 } else { millis(s.planning_time) / s.decisions as f64 };
        let _ = writeln!(
            out,
            "{:<15} {:>14.2} {:>9} {:>5} {:>5} {:>10} {:>12.3} {:>12.3}",
            s.policy.name(),
            s.tolerated.mean,
            format!("{}/{}", s.equal_to_bound, s.sequences),
            s.tolerated.min,
            s.tolerated.max,
            s.decisions,
            per_decision,
            millis(s.slowest_decision)
        );
    }
    if let Some(b) = bound {
        let _ = writeln!(out, "{:<15} {:>14.2} {:>9} {:>5} {:>5}", "bound", b.mean, "", b.min, b.max);
    }
    out
}

/// Rows: densities; columns: the mean collective bound and each policy's mean tolerated.
pub fn density_table(records: &[DensityRecord], policies: &[StudyPolicy]) -> String {
    let mut out = format!("{:<8} {:>8}", "density", "bound");
    for p in policies {
        let _ = write!(out, " {:>15}", p.name());
    }
    out.push('\n');
    for point in density_points(records, policies) {
        let _ = write!(out, "{:<8} {:>8.2}", format_density(point.density), point.bound.mean);
        for (_, s) in &point.tolerated {
            let _ = write!(out, " {:>15.2}", s.mean);
        }
        out.push('\n');
    }
    out
}

/// Draws with `draw` on a `PLOT_SIZE` bitmap and saves it as a PNG at `path`.
fn write_png<F>(path: &Path, draw: F) -> Result<(), StudyError>
where
    F: FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
{
    register_fonts();
    let plot_err = |message: String| StudyError::Plot { path: path.to_path_buf(), message };
    let root = BitMapBackend::new(path, PLOT_SIZE).into_drawing_area();
    draw(&root).map_err(plot_err)?;
    root.present().map_err(|e| plot_err(e.to_string()))
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum MarkerShape {
    Circle,
    Triangle,
    Square,
    Cross,
}

/// How a policy is drawn: the exact and paper policies usually coincide with the bound, so
/// their markers are hollow and of different shapes and the paper line is dashed (solid in the
/// legend, which shows one path per glyph).
struct PolicyStyle {
    color: RGBColor,
    shape: MarkerShape,
    dashed: bool,
}

fn policy_style(p: StudyPolicy) -> PolicyStyle {
    match p {
        StudyPolicy::Exact => PolicyStyle { color: RGBColor(0, 90, 200), shape: MarkerShape::Circle, dashed: false },
        StudyPolicy::Paper => PolicyStyle { color: RGBColor(0, 150, 70), shape: MarkerShape::Triangle, dashed: true },
        StudyPolicy::Greedy => PolicyStyle { color: RGBColor(210, 40, 40), shape: MarkerShape::Square, dashed: false },
        StudyPolicy::Random => PolicyStyle { color: RGBColor(230, 140, 0), shape: MarkerShape::Cross, dashed: false },
        StudyPolicy::GreedyOhoLost => PolicyStyle { color: RGBColor(140, 20, 90), shape: MarkerShape::Square, dashed: true },
        StudyPolicy::RandomOhoLost => PolicyStyle { color: RGBColor(150, 100, 40), shape: MarkerShape::Cross, dashed: true },
    }
}

const MARKER_RADIUS: i32 = 8;
const LINE_WIDTH: u32 = 2;
const BOUND_DOT_RADIUS: i32 = 4;

/// Outline of a hollow marker as one closed pixel polyline around (0, 0) that starts and ends
/// on the horizontal axis, so that a legend line can run into it and out again as one path
/// (the cross retraces its arms from the centre).
fn marker_outline(shape: MarkerShape, r: i32) -> Vec<(i32, i32)> {
    let s = r * 3 / 4;
    match shape {
        MarkerShape::Circle => (0..=24)
            .map(|k| {
                let a = std::f64::consts::PI + k as f64 * std::f64::consts::TAU / 24.0;
                ((r as f64 * a.cos()).round() as i32, (r as f64 * a.sin()).round() as i32)
            })
            .collect(),
        MarkerShape::Triangle => {
            // Apex up; the left edge crosses y = 0 at 40 % of the way from the base corner.
            let left = (-(r * 3) / 5, 0);
            vec![left, (0, -r), (r, r * 2 / 3), (-r, r * 2 / 3), left]
        }
        MarkerShape::Square => vec![(-s, 0), (-s, -s), (s, -s), (s, s), (-s, s), (-s, 0)],
        MarkerShape::Cross => vec![(0, 0), (-s, -s), (s, s), (0, 0), (-s, s), (s, -s), (0, 0)],
    }
}

fn stroke(style: &PolicyStyle) -> ShapeStyle {
    style.color.stroke_width(LINE_WIDTH)
}

/// Legend entries start this far left of the label.
const LEGEND_GLYPH_WIDTH: i32 = 28;

/// The legend entry: a short line through the marker, as one path in pixel coordinates.
fn legend_glyph((x, y): (i32, i32), style: &PolicyStyle) -> PathElement<(i32, i32)> {
    let centre = (x + LEGEND_GLYPH_WIDTH / 2, y);
    let mut path = vec![(x, y)];
    path.extend(marker_outline(style.shape, MARKER_RADIUS).into_iter().map(|(dx, dy)| (centre.0 + dx, centre.1 + dy)));
    path.push((x + LEGEND_GLYPH_WIDTH, y));
    PathElement::new(path, stroke(style))
}

/// One policy's line (dashed for `paper`), markers and legend entry.
fn draw_policy_series<'a, DB, X, Y>(chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>, points: Vec<(X::ValueType, Y::ValueType)>, policy: StudyPolicy) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    X: plotters::coord::ranged1d::Ranged,
    Y: plotters::coord::ranged1d::Ranged,
    X::ValueType: Clone + 'static,
    Y::ValueType: Clone + 'static,
{
    let style = policy_style(policy);
    let line = style.color.stroke_width(LINE_WIDTH);
    if style.dashed {
        chart.draw_series(DashedLineSeries::new(points.clone(), 10, 6, line)).map_err(|e| e.to_string())?;
    } else {
        chart.draw_series(LineSeries::new(points.clone(), line)).map_err(|e| e.to_string())?;
    }
    chart
        .draw_series(points.into_iter().map(|p| EmptyElement::at(p) + PathElement::new(marker_outline(style.shape, MARKER_RADIUS), stroke(&style))))
        .map_err(|e| e.to_string())?
        .label(policy.name())
        .legend(move |at| legend_glyph(at, &policy_style(policy)));
    Ok(())
}

fn draw_bound_dots<'a, DB, X, Y>(chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>, points: Vec<(X::ValueType, Y::ValueType)>) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    X: plotters::coord::ranged1d::Ranged,
    Y: plotters::coord::ranged1d::Ranged,
    X::ValueType: Clone + 'static,
    Y::ValueType: Clone + 'static,
{
    chart
        .draw_series(points.into_iter().map(|p| Circle::new(p, BOUND_DOT_RADIUS, BLACK.filled())))
        .map_err(|e| e.to_string())?
        .label("collective bound")
        .legend(|(x, y)| Circle::new((x + LEGEND_GLYPH_WIDTH / 2, y), BOUND_DOT_RADIUS, BLACK.filled()));
    Ok(())
}

fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(chart: &mut ChartContext<'a, DB, CT>, position: SeriesLabelPosition) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, 18))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .margin(12)
        .legend_area_size(34)
        .draw()
        .map_err(|e| e.to_string())
}

/// The top of the tolerance figure's y axis: headroom above the data for the legend, which sits
/// in the upper right (the counts of a fault sequence do not trend along x).
fn tolerance_y_top(max_value: f64) -> f64 {
    (max_value * 1.5).ceil().max(max_value + 5.0)
}

/// The top of the density figure's y axis: the counts grow with the density, so the legend sits
/// in the upper left above the low-density points and little headroom is needed.
fn density_y_top(max_value: f64) -> f64 {
    (max_value * 1.1).ceil().max(max_value + 2.0)
}

/// Fig. 8: x = fault sequence, y = faults tolerated; one line with markers per policy, black dots
/// for the collective bound.
pub fn draw_tolerance<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, records: &[ToleranceRecord], policies: &[StudyPolicy]) -> Result<(), String> {
    area.fill(&WHITE).map_err(|e| e.to_string())?;
    let sequences = records.len() as i32;
    let max_bound = records.iter().map(|r| r.outcome.collective_bound).max().unwrap_or(0) as f64;
    let mut chart = ChartBuilder::on(area)
        .caption("Faults tolerated per random fault sequence", (FONT, 26))
        .margin(16)
        .x_label_area_size(56)
        .y_label_area_size(70)
        .build_cartesian_2d(0..sequences + 1, 0..tolerance_y_top(max_bound) as i32)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("fault sequence")
        .y_desc("faults tolerated")
        .x_labels((sequences as usize + 2).min(25))
        .x_label_formatter(&|x| if *x >= 1 && *x <= sequences { x.to_string() } else { String::new() })
        .label_style((FONT, 17))
        .axis_desc_style((FONT, 20))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| e.to_string())?;
    for &policy in policies {
        let points: Vec<(i32, i32)> = records.iter().filter_map(|r| r.outcome.tolerated(policy).map(|t| (r.sequence as i32, t as i32))).collect();
        draw_policy_series(&mut chart, points, policy)?;
    }
    draw_bound_dots(&mut chart, records.iter().map(|r| (r.sequence as i32, r.outcome.collective_bound as i32)).collect())?;
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight)
}

/// Fig. 9: x = mean resources per robot, y = mean faults tolerated per policy, black dots for the
/// mean collective bound.
pub fn draw_density<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, records: &[DensityRecord], policies: &[StudyPolicy]) -> Result<(), String> {
    area.fill(&WHITE).map_err(|e| e.to_string())?;
    let points = density_points(records, policies);
    let (lo, hi) = points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.density), hi.max(p.density)));
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (1.0, 2.0) };
    let pad = ((hi - lo) * 0.05).max(0.2);
    let max_bound = points.iter().map(|p| p.bound.mean).fold(0.0, f64::max);
    let mut chart = ChartBuilder::on(area)
        .caption("Mean faults tolerated against the initial resource density", (FONT, 26))
        .margin(16)
        .x_label_area_size(56)
        .y_label_area_size(70)
        .build_cartesian_2d(lo - pad..hi + pad, 0.0..density_y_top(max_bound))
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("mean resources per robot")
        .y_desc("mean faults tolerated")
        .x_label_formatter(&|x| format!("{x:.1}"))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .label_style((FONT, 17))
        .axis_desc_style((FONT, 20))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| e.to_string())?;
    for &policy in policies {
        let series: Vec<(f64, f64)> = points.iter().filter_map(|p| p.tolerated.iter().find(|(q, _)| *q == policy).map(|(_, s)| (p.density, s.mean))).collect();
        draw_policy_series(&mut chart, series, policy)?;
    }
    draw_bound_dots(&mut chart, points.iter().map(|p| (p.density, p.bound.mean)).collect())?;
    draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)
}
