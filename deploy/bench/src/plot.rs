//! What the benchmark figures share (the IPC latency figure is `ipc`'s, the ticks per second
//! figure `control_loop`'s): errors naming the file, log axes of whole decades.

use super::BenchError;
use std::path::Path;

pub(crate) fn plot_error(path: &Path) -> impl Fn(String) -> BenchError + '_ {
    move |message| BenchError::Plot { path: path.to_path_buf(), message }
}

/// (min, max) of positive values, widened to whole decades for a log axis.
pub(crate) fn log_bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.filter(|v| *v > 0.0 && v.is_finite()).fold((f64::INFINITY, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() || hi <= 0.0 {
        return (1.0, 10.0);
    }
    (10f64.powf(lo.log10().floor()), 10f64.powf(hi.log10().ceil().max(lo.log10().floor() + 1.0)))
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
