//! Percentiles of latency samples (nearest rank) and small formatting helpers for the tables.

/// Percentiles of one sample, in the sample's unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Percentiles {
    pub count: usize,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub mean: f64,
}

impl Percentiles {
    /// Nearest-rank percentiles (the smallest value with at least p·n values at or below it);
    /// `None` for an empty sample or one containing a non-finite value.
    pub fn of(samples: &[f64]) -> Option<Self> {
        if samples.is_empty() || samples.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let mut sorted = samples.to_vec();
        sorted.sort_by(f64::total_cmp);
        let n = sorted.len();
        let rank = |p: f64| sorted[((p * n as f64).ceil() as usize).clamp(1, n) - 1];
        Some(Self {
            count: n,
            p50: rank(0.50),
            p90: rank(0.90),
            p99: rank(0.99),
            p999: rank(0.999),
            max: sorted[n - 1],
            mean: sorted.iter().sum::<f64>() / n as f64,
        })
    }

    /// Same, from integer samples (nanoseconds).
    pub fn of_u64(samples: &[u64]) -> Option<Self> {
        Self::of(&samples.iter().map(|&v| v as f64).collect::<Vec<_>>())
    }

    /// Every figure is finite.
    pub fn is_finite(&self) -> bool {
        [self.p50, self.p90, self.p99, self.p999, self.max, self.mean].iter().all(|v| v.is_finite())
    }
}

/// A duration in nanoseconds with a readable unit (ns, µs, ms).
pub fn human_ns(ns: f64) -> String {
    if ns < 1e3 {
        format!("{ns:.0} ns")
    } else if ns < 1e6 {
        format!("{:.1} µs", ns / 1e3)
    } else {
        format!("{:.2} ms", ns / 1e6)
    }
}

/// A byte count with a readable unit.
pub fn human_bytes(bytes: f64) -> String {
    if bytes < 1024.0 {
        format!("{bytes:.0} B")
    } else if bytes < 1024.0 * 1024.0 {
        format!("{:.1} KiB", bytes / 1024.0)
    } else {
        format!("{:.1} MiB", bytes / (1024.0 * 1024.0))
    }
}

/// Renders rows as a left-aligned text table with a header rule.
pub fn text_table(header: &[&str], rows: &[Vec<String>]) -> String {
    let cols = header.len();
    let mut width: Vec<usize> = header.iter().map(|h| h.chars().count()).collect();
    for r in rows {
        for (i, c) in r.iter().enumerate().take(cols) {
            width[i] = width[i].max(c.chars().count());
        }
    }
    let line = |cells: Vec<&str>| -> String {
        let mut s = String::new();
        for (i, c) in cells.iter().enumerate() {
            let pad = width[i] - c.chars().count();
            s.push_str(c);
            if i + 1 < cells.len() {
                s.push_str(&" ".repeat(pad + 2));
            }
        }
        s.trim_end().to_string() + "\n"
    };
    let mut out = line(header.to_vec());
    out.push_str(&line(width.iter().map(|w| "-".repeat(*w)).collect::<Vec<_>>().iter().map(String::as_str).collect()));
    for r in rows {
        out.push_str(&line(r.iter().map(String::as_str).collect()));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles_of_one_to_thousand() {
        let v: Vec<f64> = (1..=1000).map(f64::from).collect();
        let p = Percentiles::of(&v).unwrap();
        // Nearest rank: the ceil(p·n)-th smallest value.
        assert_eq!((p.p50, p.p90, p.p99, p.p999, p.max), (500.0, 900.0, 990.0, 999.0, 1000.0));
        assert!((p.mean - 500.5).abs() < 1e-12);
        assert_eq!(p.count, 1000);
    }

    #[test]
    fn order_does_not_matter_and_bad_samples_are_refused() {
        let p = Percentiles::of(&[3.0, 1.0, 2.0]).unwrap();
        assert_eq!((p.p50, p.max), (2.0, 3.0));
        assert_eq!(Percentiles::of_u64(&[7]).map(|p| (p.p50, p.p999)), Some((7.0, 7.0)));
        assert!(Percentiles::of(&[]).is_none());
        assert!(Percentiles::of(&[1.0, f64::NAN]).is_none());
    }

    #[test]
    fn table_columns_line_up() {
        let t = text_table(&["a", "bbb"], &[vec!["xx".into(), "y".into()]]);
        assert_eq!(t, "a   bbb\n--  ---\nxx  y\n");
        assert_eq!(human_ns(950.0), "950 ns");
        assert_eq!(human_ns(1500.0), "1.5 µs");
        assert_eq!(human_bytes(2048.0), "2.0 KiB");
    }
}
