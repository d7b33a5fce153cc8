//! `resmon layout [SCENARIO] [--robot R]`: the Foxglove layout of a team's scene (see
//! `recorder::layout`), for opening a recording or a live run in Foxglove or Lichtblick. Every
//! recording has its own beside it (RUN_DIR/resmon-layout.json); deploy/foxglove/resmon-layout.json
//! is `resmon layout --robot 8` of the paper's team.

use std::path::PathBuf;

#[derive(Debug, Clone, clap::Args)]
pub struct LayoutArgs {
    /// Scenario file (TOML); the embedded paper scenario when omitted.
    pub scenario: Option<PathBuf>,
    /// The robot whose Δ-disk and estimate the 3D panel shows (1-based).
    #[arg(long, default_value_t = 1)]
    pub robot: usize,
}

/// The layout as JSON text.
pub fn run(args: &LayoutArgs) -> Result<String, String> {
    let s = team_model::embedded::load_scenario(args.scenario.as_deref()).map_err(|e| e.to_string())?;
    let n = s.robot_count();
    if !(1..=n).contains(&args.robot) {
        return Err(format!("--robot {}: the team has robots 1..={n}", args.robot));
    }
    Ok(reports::replay::recorder::layout::layout_text(n, args.robot - 1))
}
