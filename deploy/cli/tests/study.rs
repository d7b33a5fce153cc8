//! `resmon study`: CSV files, figures, summaries and argument handling (small CI-sized runs).

use planner::study::StudyPolicy;
use clap::Parser;
use deploy::cmd_study::*;
use reports::plotting::png_size;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Parser)]
struct Cli {
    #[command(subcommand)]
    study: StudyCommand,
}

fn command(args: &[&str], out: &Path) -> StudyCommand {
    let mut argv = vec!["resmon-study"];
    argv.extend_from_slice(args);
    argv.extend_from_slice(&["--quiet", "--out", out.to_str().unwrap()]);
    Cli::try_parse_from(argv).unwrap().study
}

/// Rows of a study CSV keyed by column name, after checking the header.
fn read_csv(path: &Path, header: &str) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(header));
    let names: Vec<&str> = header.split(',').collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), names.len(), "row `{l}`");
            names.iter().zip(cells).map(|(n, c)| (n.to_string(), c.to_string())).collect()
        })
        .collect()
}

fn count(row: &BTreeMap<String, String>, column: &str) -> usize {
    row[column].parse().unwrap_or_else(|_| panic!("{column} = `{}` is not a count", row[column]))
}

/// Groups rows by `key` columns and checks, per group: one row per policy, one bound, exact and
/// paper equal to the bound, greedy and random at most exact.
fn assert_paper_property(rows: &[BTreeMap<String, String>], key: &[&str]) -> usize {
    let mut groups: BTreeMap<Vec<String>, Vec<&BTreeMap<String, String>>> = BTreeMap::new();
    for r in rows {
        groups.entry(key.iter().map(|k| r[*k].clone()).collect()).or_default().push(r);
    }
    for (k, g) in &groups {
        let tolerated: BTreeMap<&str, usize> = g.iter().map(|r| (r["policy"].as_str(), count(r, "tolerated"))).collect();
        assert_eq!(tolerated.keys().copied().collect::<Vec<_>>(), vec!["exact", "greedy", "paper", "random"], "{k:?}");
        let bounds: Vec<usize> = g.iter().map(|r| count(r, "collective_bound")).collect();
        assert!(bounds.windows(2).all(|w| w[0] == w[1]), "{k:?}: the bound differs between rows");
        assert_eq!(tolerated["exact"], bounds[0], "{k:?}: exact below the collective bound");
        assert_eq!(tolerated["paper"], bounds[0], "{k:?}: paper below the collective bound");
        assert!(tolerated["greedy"] <= tolerated["exact"] && tolerated["random"] <= tolerated["exact"], "{k:?}: {tolerated:?}");
    }
    groups.len()
}

#[test]
fn tolerance_study_writes_csv_figure_and_summary() {
    let dir = tempfile::tempdir().unwrap();
    let text = run(&command(&["tolerance", "--sequences", "3", "--seed", "4"], dir.path())).unwrap();
    let rows = read_csv(&dir.path().join("tolerance.csv"), "sequence,policy,tolerated,collective_bound");
    assert_eq!(rows.len(), 3 * 4);
    assert_eq!(assert_paper_property(&rows, &["sequence"]), 3);
    let png = std::fs::read(dir.path().join("tolerance.png")).unwrap();
    assert_eq!(png_size(&png), Some(PLOT_SIZE));
    for name in ["exact", "paper", "greedy", "random", "bound", "tolerance.csv", "tolerance.png"] {
        assert!(text.contains(name), "summary lacks `{name}`:\n{text}");
    }
    // The summary's mean for exact is the CSV's mean.
    let exact: Vec<usize> = rows.iter().filter(|r| r["policy"] == "exact").map(|r| count(r, "tolerated")).collect();
    let mean = exact.iter().sum::<usize>() as f64 / exact.len() as f64;
    let line = text.lines().find(|l| l.starts_with("exact")).unwrap();
    assert_eq!(line.split_whitespace().nth(1), Some(format!("{mean:.2}").as_str()), "{line}");
    assert_eq!(line.split_whitespace().nth(2), Some("3/3"), "{line}");
}

#[test]
fn density_study_writes_one_row_per_density_sequence_and_policy() {
    let dir = tempfile::tempdir().unwrap();
    let text = run(&command(&["density", "--per-density", "1"], dir.path())).unwrap();
    let rows = read_csv(&dir.path().join("density.csv"), "sequence,density,policy,tolerated,collective_bound");
    assert_eq!(rows.len(), 8 * 4);
    let densities: Vec<String> = rows.iter().map(|r| r["density"].clone()).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
    assert_eq!(densities, ["1.2", "1.6", "2", "2.4", "2.8", "3.2", "3.6", "4"]);
    assert!(rows.iter().all(|r| r["sequence"] == "1"));
    assert_eq!(assert_paper_property(&rows, &["density", "sequence"]), 8);
    let png = std::fs::read(dir.path().join("density.png")).unwrap();
    assert_eq!(png_size(&png), Some(PLOT_SIZE));
    assert!(text.contains("mean faults tolerated per density"), "{text}");
    assert!(text.lines().any(|l| l.starts_with("2.4 ")), "{text}");
}

#[test]
fn csv_rows_follow_the_records() {
    let s = team_model::embedded::load_scenario(None).unwrap();
    let config = planner::study::ToleranceConfig { sequences: 2, seed: 1, policies: vec![StudyPolicy::Exact, StudyPolicy::Greedy] };
    let records = planner::study::tolerance_study(&s.team, &s.initial_resources, &s.initial_graph, &config, &mut |_| {}).unwrap();
    let csv = tolerance_csv(&records);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + 4);
    for (i, r) in records.iter().enumerate() {
        for (j, run) in r.outcome.runs.iter().enumerate() {
            assert_eq!(lines[1 + 2 * i + j], format!("{},{},{},{}", i + 1, run.policy, run.tolerated, r.outcome.collective_bound));
        }
    }
    assert_eq!(format_density(1.2 + 0.4 * 3.0), "2.4");
}

/// Pixels of an RGB buffer inside the rectangle [x0, x1) × [y0, y1).
fn pixels(buf: &[u8], width: u32, (x0, x1): (u32, u32), (y0, y1): (u32, u32)) -> impl Iterator<Item = [u8; 3]> + '_ {
    (y0..y1).flat_map(move |y| (x0..x1).map(move |x| {
        let i = 3 * (y * width + x) as usize;
        [buf[i], buf[i + 1], buf[i + 2]]
    }))
}

#[test]
fn figures_draw_every_series_inside_the_plot_area() {
    use plotters::prelude::*;
    reports::plotting::register_fonts();
    let s = team_model::embedded::load_scenario(None).unwrap();
    let config = planner::study::ToleranceConfig { sequences: 5, seed: 1, policies: StudyPolicy::ALL.to_vec() };
    let records = planner::study::tolerance_study(&s.team, &s.initial_resources, &s.initial_graph, &config, &mut |_| {}).unwrap();
    let (w, h) = PLOT_SIZE;
    let mut buf = vec![0u8; (3 * w * h) as usize];
    {
        let area = BitMapBackend::with_buffer(&mut buf, PLOT_SIZE).into_drawing_area();
        draw_tolerance(&area, &records, &StudyPolicy::ALL).unwrap();
        area.present().unwrap();
    }
    // The plot area: inside the axis label areas and below the caption.
    let inner: Vec<[u8; 3]> = pixels(&buf, w, (120, w - 40), (80, h - 80)).collect();
    let white = inner.iter().filter(|p| **p == [255, 255, 255]).count();
    assert!(white > inner.len() / 2, "the background should be white");
    assert!(inner.len() - white > 2000, "too few drawn pixels: {}", inner.len() - white);
    for (name, colour) in [("exact", [0, 90, 200]), ("greedy", [210, 40, 40]), ("bound", [0, 0, 0])] {
        assert!(inner.contains(&colour), "no {name} pixels in the plot area");
    }
    let density = planner::study::DensityConfig { densities: vec![1.2, 2.0, 4.0], per_density: 1, seed: 1, policies: StudyPolicy::ALL.to_vec() };
    let records = planner::study::density_study(&s.team, &s.initial_graph, &density, &mut |_| {}).unwrap();
    let mut buf = vec![0u8; (3 * w * h) as usize];
    {
        let area = BitMapBackend::with_buffer(&mut buf, PLOT_SIZE).into_drawing_area();
        draw_density(&area, &records, &StudyPolicy::ALL).unwrap();
        area.present().unwrap();
    }
    let inner: Vec<[u8; 3]> = pixels(&buf, w, (120, w - 40), (80, h - 80)).collect();
    for (name, colour) in [("paper", [0, 150, 70]), ("random", [230, 140, 0]), ("bound", [0, 0, 0])] {
        assert!(inner.contains(&colour), "no {name} pixels in the density plot area");
    }
}

#[test]
fn bad_arguments_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let err = Cli::try_parse_from(["x", "tolerance", "--policies", "exact,fastest"]).unwrap_err().to_string();
    assert!(err.contains("unknown study policy `fastest`"), "{err}");
    let zero = run(&command(&["tolerance", "--sequences", "0"], dir.path())).unwrap_err();
    assert_eq!(zero.to_string(), "the number of sequences must be at least 1");
    let dense = run(&command(&["density", "--densities", "1.2,6"], dir.path())).unwrap_err().to_string();
    assert!(dense.contains("density 6"), "{dense}");
    let file = dir.path().join("not-a-dir");
    std::fs::write(&file, "x").unwrap();
    let io = run(&command(&["tolerance", "--sequences", "1", "--policies", "exact"], &file)).unwrap_err().to_string();
    assert!(io.contains("not-a-dir"), "{io}");
    let missing = run(&command(&["tolerance", "--scenario", "/nonexistent/s.toml"], dir.path())).unwrap_err().to_string();
    assert!(missing.contains("/nonexistent/s.toml"), "{missing}");
}

#[test]
fn policies_can_be_chosen() {
    let dir = tempfile::tempdir().unwrap();
    run(&command(&["tolerance", "--sequences", "2", "--policies", "exact,random"], dir.path())).unwrap();
    let rows = read_csv(&dir.path().join("tolerance.csv"), "sequence,policy,tolerated,collective_bound");
    assert_eq!(rows.iter().map(|r| r["policy"].as_str()).collect::<Vec<_>>(), ["exact", "random", "exact", "random"]);
}
