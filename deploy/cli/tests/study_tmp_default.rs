use deploy::cmd_study::*;
#[test]
fn default_runs() {
    for sub in ["tolerance", "density"] {

        let cmd = match sub {
            "tolerance" => StudyCommand::Tolerance(ToleranceArgs { sequences: 20, common: common() }),
            _ => StudyCommand::Density(DensityArgs { per_density: 10, densities: None, common: common() }),
        };
        let t = std::time::Instant::now();
        let text = run(&cmd).unwrap();
        println!("{text}(wall {:.2} s)\n", t.elapsed().as_secs_f64());
    }
}
fn common() -> CommonArgs {
    CommonArgs { seed: 1, out: "/tmp/study_default".into(), scenario: None, policies: planner::study::StudyPolicy::ALL.to_vec(), quiet: false }
}
