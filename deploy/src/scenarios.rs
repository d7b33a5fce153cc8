//! The scenarios shipped inside the binary, and loading a user's scenario file.

use std::path::Path;
use team_model::{Scenario, ScenarioError};

/// The paper's Robotarium experiment (9 robots, 5 drones, the failure table of the paper).
pub const PAPER_SCENARIO_TOML: &str = include_str!("../scenarios/paper.toml");

/// The scenario at `path`, or the embedded paper scenario when `path` is `None`.
pub fn load_scenario(path: Option<&Path>) -> Result<Scenario, ScenarioError> {
    match path {
        Some(p) => Scenario::load(p),
        None => Scenario::from_toml_str(PAPER_SCENARIO_TOML, "embedded paper scenario"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_scenario_has_the_same_numbers_as_the_shared_paper_scenario() {
        let shared = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/scenarios/paper.toml");
        // CI lays shared/ beside the clone; a checkout without it still tests the embedded copy.
        let embedded = load_scenario(None).unwrap();
        if let Ok(text) = std::fs::read_to_string(&shared) {
            let theirs = Scenario::from_toml_str(&text, "shared").unwrap();
            assert_eq!(embedded.file, theirs.file);
        }
        assert_eq!(embedded.robot_count(), 9);
    }
}
