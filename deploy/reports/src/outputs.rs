//! Writes a run's outputs: `summary.json`, `timeseries.csv` and the figures.

use crate::figures;
use crate::summary::{read_records, summarize, timeseries_csv, RunRecords, Summary};
use std::path::Path;
use team_model::Scenario;

/// Writes `summary.json` and `timeseries.csv` into `run_dir` from the run's own records; returns
/// the summary.
pub fn write_outputs(run_dir: &Path, s: &Scenario) -> Result<Summary, String> {
    let records = read_records(run_dir, s).map_err(|e| e.to_string())?;
    write_outputs_from(run_dir, s, &records)
}

/// Writes `summary.json`, `timeseries.csv` and the figures (`figures/`) into `out_dir` from
/// `records` (a run's files, or a recording); returns the summary.
pub fn write_outputs_from(out_dir: &Path, s: &Scenario, records: &RunRecords) -> Result<Summary, String> {
    let run_dir = out_dir;
    let summary = summarize(s, records);
    let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
    std::fs::write(run_dir.join("summary.json"), json + "\n").map_err(|e| format!("cannot write summary.json: {e}"))?;
    std::fs::write(run_dir.join("timeseries.csv"), timeseries_csv(s, records)).map_err(|e| format!("cannot write timeseries.csv: {e}"))?;
    figures::write_run_figures(out_dir, s, records)?;
    Ok(summary)
}
