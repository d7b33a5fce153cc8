//! The benchmark figures: IPC latency percentiles per payload size, ticks per second versus N.

use super::control_loop::LoopRow;
use super::ipc::{IpcRow, Transport, Wait};
use super::BenchError;
use reports::plotting::{register_fonts, FONT};
use plotters::coord::combinators::IntoLogRange;
use plotters::prelude::*;
use std::path::Path;

fn plot_error(path: &Path) -> impl Fn(String) -> BenchError + '_ {
    move |message| BenchError::Plot { path: path.to_path_buf(), message }
}

/// (min, max) of positive values, widened to whole decades for a log axis.
fn log_bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.filter(|v| *v > 0.0 && v.is_finite()).fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() || hi <= 0.0 {
        return (1.0, 10.0);
    }
    (10f64.powf(lo.log10().floor()), 10f64.powf(hi.log10().ceil().max(lo.log10().floor() + 1.0)))
}

const CASES: [(Transport, Wait, RGBColor); 4] = [
    (Transport::Iceoryx2, Wait::Poll, RGBColor(0, 114, 178)),
    (Transport::Iceoryx2, Wait::Block, RGBColor(86, 180, 233)),
    (Transport::Uds, Wait::Poll, RGBColor(213, 94, 0)),
    (Transport::Uds, Wait::Block, RGBColor(230, 159, 0)),
];

/// Two panels (median and 99th percentile round trip) over payload size, log-log.
pub fn ipc_latency(path: &Path, rows: &[IpcRow]) -> Result<(), BenchError> {
    register_fonts();
    let err = plot_error(path);
    let root = BitMapBackend::new(path, (1400, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(format!("{e:?}")))?;
    let panels = root.split_evenly((1, 2));
    let (x0, x1) = log_bounds(rows.iter().map(|r| r.payload.size() as f64));
    let (y0, y1) = log_bounds(rows.iter().flat_map(|r| [r.round_trip.p50, r.round_trip.p99]));
    let picks: [(&str, fn(&IpcRow) -> f64); 2] = [("median round trip", |r| r.round_trip.p50), ("99th percentile round trip", |r| r.round_trip.p99)];
    for (panel, (title, pick)) in panels.iter().zip(picks) {
        let mut chart = ChartBuilder::on(panel)
            .caption(title, (FONT, 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(|e| err(format!("{e:?}")))?;
        chart
            .configure_mesh()
            .x_desc("payload (bytes)")
            .y_desc("latency (ns)")
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .draw()
            .map_err(|e| err(format!("{e:?}")))?;
        for (t, w, color) in CASES {
            let mut points: Vec<(f64, f64)> = rows.iter().filter(|r| r.transport == t && r.wait == w).map(|r| (r.payload.size() as f64, pick(r))).collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))
                .map_err(|e| err(format!("{e:?}")))?
                .label(format!("{} {}", t.name(), w.name()))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, color.filled()))).map_err(|e| err(format!("{e:?}")))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(format!("{e:?}")))?;
    }
    root.present().map_err(|e| err(format!("{e:?}")))
}

/// Lockstep ticks per second versus team size, with the targets as dashed marks.
pub fn ticks_per_second(path: &Path, rows: &[LoopRow]) -> Result<(), BenchError> {
    register_fonts();
    let err = plot_error(path);
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(format!("{e:?}")))?;
    let lockstep: Vec<&LoopRow> = rows.iter().filter(|r| r.mode == "lockstep").collect();
    let n_max = lockstep.iter().map(|r| r.robots).max().unwrap_or(64).max(9) as f64;
    let (y0, y1) = log_bounds(lockstep.iter().map(|r| r.ticks_per_s).chain([100.0, 1000.0]));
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
    chart
        .draw_series([(9.0, 1000.0), (64.0, 100.0)].map(|p| Cross::new(p, 7, red.stroke_width(2))))
        .map_err(|e| err(format!("{e:?}")))?
        .label("target (9: 1000/s, 64: 100/s)")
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

    #[test]
    fn log_bounds_are_whole_decades_around_the_data() {
        assert_eq!(log_bounds([24.0, 69_000.0].into_iter()), (10.0, 100_000.0));
        assert_eq!(log_bounds([100.0].into_iter()), (100.0, 1000.0));
        assert_eq!(log_bounds([f64::NAN, -1.0].into_iter()), (1.0, 10.0));
    }
}
