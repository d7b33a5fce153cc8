//! `resmon`: run the resilient-monitoring process set, inspect scenarios, plan, study, benchmark.

use clap::{Parser, Subcommand};
use deploy::{cmd_journal, cmd_layout, cmd_model, cmd_plan, cmd_study};
use hosts::bridge_config;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(name = "resmon", version, about = "Resilient monitoring in heterogeneous multi-robot teams")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the team model of a scenario: sensor Gramians, observable sensor sets, one-hop observability.
    Model(cmd_model::ModelArgs),
    /// Plan one reconfiguration: a JSON instance, or a scenario's K-th failure; prints one JSON result.
    Plan(cmd_plan::PlanArgs),
    /// Run the experiment: world, one agent per robot and the base station as separate processes
    /// (with --hosts, spread over simulated hosts of this machine).
    Run(runner::RunArgs),
    /// Run one host's share of a host layout and its zenoh link tunnel: what each machine of a
    /// multi-host deployment runs (the same layout, scenario and --prefix on every host).
    Host(hosts::run::HostArgs),
    /// Fault-tolerance studies of the paper's Figs. 8 and 9: CSV and PNG per study.
    #[command(subcommand)]
    Study(cmd_study::StudyCommand),
    /// Benchmarks of this machine: IPC latency (iceoryx2 vs Unix socket) and the full control loop.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Chaos suite: kill agents and the base station mid-reconfiguration and check recovery.
    Chaos(chaos::ChaosArgs),
    /// Print a base station's journal (a run directory, or the journal file itself).
    Journal(cmd_journal::JournalArgs),
    /// Draw the top view of a recording's 3D scene at one tick (a PNG), as a viewer shows it.
    Scene(reports::scene_view::SceneArgs),
    /// Print the Foxglove layout of a team's scene (3D panel, λ_min and error plots, phase, log).
    Layout(cmd_layout::LayoutArgs),
    /// Regenerate a run's summary, time series and figures from its recording (RUN_DIR/run.mcap) alone.
    Replay(reports::replay::ReplayArgs),
    /// Print the iceoryx2 configuration (TOML) of one domain of a run, for a bridge that reads
    /// iceoryx2's config file (the zenoh link tunnel reads ./config/iceoryx2.toml).
    #[command(name = "iceoryx2-config")]
    Iceoryx2Config(bridge_config::Iceoryx2ConfigArgs),
}

fn main() -> ExitCode {
    // The command's own iceoryx2 nodes (live view, chaos monitor, benchmarks) report problems
    // through their results; iceoryx2's warnings (e.g. "no config file loaded") are noise here.
    // IOX2_LOG_LEVEL overrides.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    let result: Result<String, Box<dyn std::error::Error>> = match &cli.command {
        Command::Model(args) => cmd_model::run(args).map_err(Into::into),
        Command::Plan(args) => cmd_plan::run(args).map_err(Into::into),
        Command::Run(args) => hosts::run(args).map(|(summary, dir)| runner::run::final_line(&summary, &dir) + "\n").map_err(Into::into),
        Command::Host(args) => hosts::run::run_host(args).map_err(Into::into),
        Command::Study(cmd) => cmd_study::run(cmd).map_err(Into::into),
        Command::Bench(cmd) => bench::run(cmd).map_err(Into::into),
        Command::Chaos(args) => chaos::run_campaign(args).map_err(Into::into).and_then(|c| if c.passed { Ok(c.table) } else { Err(format!("{}some chaos runs failed", c.table).into()) }),
        Command::Journal(args) => cmd_journal::run(args).map_err(Into::into),
        Command::Replay(args) => reports::replay::run(args).map_err(Into::into),
        Command::Layout(args) => cmd_layout::run(args).map_err(Into::into),
        Command::Scene(args) => reports::scene_view::run(args).map_err(Into::into),
        Command::Iceoryx2Config(args) => bridge_config::run(args),
    };
    match result {
        Ok(text) => {
            if text.ends_with('\n') {
                print!("{text}");
            } else {
                println!("{text}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
