//! Choosing a scenario on the command line: a file, or the name of an embedded one.

use std::path::Path;
use team_model::embedded;
use team_model::{Scenario, ScenarioError};

/// The scenario `arg` names: an existing file, else an embedded scenario of that name
/// (`paper`, `paper-2026-12-12`); `None` is the embedded paper scenario.
pub fn load_scenario(arg: Option<&Path>) -> Result<Scenario, ScenarioError> {
    let Some(path) = arg else { return embedded::PAPER.load() };
    if !path.exists() {
        if let Some(found) = path.to_str().and_then(embedded::by_name) {
            return found.load();
        }
        let names: Vec<&str> = embedded::ALL.iter().map(|s| s.name).collect();
        let origin = path.display().to_string();
        return Err(ScenarioError::single(&origin, "file", format!("cannot read it (no such file), and no embedded scenario has that name (embedded: {})", names.join(", "))));
    }
    Scenario::load(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scenario_is_a_file_or_an_embedded_name_and_anything_else_is_named_in_the_error() {
        assert_eq!(load_scenario(None).unwrap().file, embedded::PAPER.load().unwrap().file);
        let old = load_scenario(Some(Path::new("paper-2026-12-12"))).unwrap();
        assert_eq!(old.file, embedded::PAPER_2026_12_12.load().unwrap().file);
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("mine.toml");
        std::fs::write(&file, embedded::PAPER_2026_12_12.toml).unwrap();
        assert_eq!(load_scenario(Some(&file)).unwrap().file, old.file);
        let err = load_scenario(Some(Path::new("no-such.toml"))).unwrap_err().to_string();
        assert!(err.contains("no-such.toml") && err.contains("paper-2026-12-12"), "{err}");
    }
}
