//! `resmon journal DIR`: the base station's journal of a run, one line per entry (robots and
//! sensors 1-based), for inspecting what was accepted and decided after a crash.

use base_station::journal::{describe, read_journal};
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct JournalArgs {
    /// A run directory (its `data/base.journal`) or a journal file.
    pub path: PathBuf,
}

/// The journal as text: a header line, then one numbered line per entry.
pub fn run(args: &JournalArgs) -> Result<String, String> {
    let file = if args.path.is_dir() { runtime::records::data_path(&args.path, "base.journal") } else { args.path.clone() };
    if !file.exists() {
        return Err(format!("no journal at {}", file.display()));
    }
    let entries = read_journal(&file).map_err(|e| e.to_string())?;
    let mut out = format!("{}: {} entries\n", file.display(), entries.len());
    for (i, e) in entries.iter().enumerate() {
        let _ = writeln!(out, "{:>4}  {}", i + 1, describe(e));
    }
    Ok(out)
}
