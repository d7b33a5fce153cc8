//! The scenarios shipped inside every binary, in one place every crate can use.

use crate::{Scenario, ScenarioError};
use std::path::Path;

/// A scenario file compiled into the binaries, selectable by name (`resmon run paper`).
#[derive(Debug, Clone, Copy)]
pub struct EmbeddedScenario {
    pub name: &'static str,
    pub about: &'static str,
    pub toml: &'static str,
}

impl EmbeddedScenario {
    pub fn load(&self) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml_str(self.toml, &format!("embedded scenario {}", self.name))
    }
}

/// The paper's Robotarium experiment, reconstructed so that every decision the paper reports
/// holds (ξ1 adds (5,8); ξ3 adds (1,3) and (3,9); ξ5 leaves only robot 8 without OHO). The
/// default of every command.
pub const PAPER: EmbeddedScenario = EmbeddedScenario {
    name: "paper",
    about: "the paper's Robotarium experiment: 9 robots, 5 drones, its failure table and decisions",
    toml: include_str!("../scenarios/paper.toml"),
};

/// An earlier reconstruction of the same experiment with another Γ and graph (13 resources):
/// its decisions differ from the paper's (ξ1 adds (4,8), ξ5 hits robot 1), a second team of
/// the same size with a different structure.
pub const PAPER_2026_12_12: EmbeddedScenario = EmbeddedScenario {
    name: "paper-2026-12-12",
    about: "an earlier reconstruction of the paper's experiment with another Γ and graph",
    toml: include_str!("../scenarios/paper_2026-12-12.toml"),
};

pub const ALL: [EmbeddedScenario; 2] = [PAPER, PAPER_2026_12_12];

/// The embedded scenario called `name`.
pub fn by_name(name: &str) -> Option<EmbeddedScenario> {
    ALL.into_iter().find(|s| s.name == name)
}

/// The default scenario, parsed (it is checked by this module's tests, so this cannot fail).
pub fn paper() -> Scenario {
    PAPER.load().expect("the embedded paper scenario is valid")
}

/// The scenario `arg` names: an existing file, else an embedded scenario of that name
/// (`paper`, `paper-2026-12-12`); `None` is the embedded paper scenario.
pub fn load_scenario(arg: Option<&Path>) -> Result<Scenario, ScenarioError> {
    let Some(path) = arg else { return PAPER.load() };
    if !path.exists() {
        if let Some(found) = path.to_str().and_then(by_name) {
            return found.load();
        }
        let names: Vec<&str> = ALL.iter().map(|s| s.name).collect();
        let origin = path.display().to_string();
        return Err(ScenarioError::single(&origin, "file", format!("cannot read it (no such file), and no embedded scenario has that name (embedded: {})", names.join(", "))));
    }
    Scenario::load(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_embedded_scenario_is_valid_and_found_by_its_name() {
        for s in ALL {
            let parsed = s.load().unwrap_or_else(|e| panic!("{}: {e}", s.name));
            assert_eq!(parsed.robot_count(), 9, "{}", s.name);
            assert_eq!(by_name(s.name).map(|f| f.toml), Some(s.toml));
        }
        assert!(by_name("no-such-scenario").is_none());
    }

    #[test]
    fn the_embedded_scenarios_have_the_numbers_of_the_shared_files() {
        // CI lays shared/ beside the clone; a checkout without it still tests the embedded copies.
        let shared = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/scenarios");
        for (s, file) in [(PAPER, "paper.toml"), (PAPER_2026_12_12, "paper_2026-12-12.toml")] {
            if let Ok(text) = std::fs::read_to_string(shared.join(file)) {
                assert_eq!(s.load().unwrap().file, Scenario::from_toml_str(&text, file).unwrap().file, "{file}");
            }
        }
    }

    #[test]
    fn a_scenario_is_a_file_or_an_embedded_name_and_anything_else_is_named_in_the_error() {
        assert_eq!(load_scenario(None).unwrap().file, PAPER.load().unwrap().file);
        let old = load_scenario(Some(Path::new("paper-2026-12-12"))).unwrap();
        assert_eq!(old.file, PAPER_2026_12_12.load().unwrap().file);
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("mine.toml");
        std::fs::write(&file, PAPER_2026_12_12.toml).unwrap();
        assert_eq!(load_scenario(Some(&file)).unwrap().file, old.file);
        let err = load_scenario(Some(Path::new("no-such.toml"))).unwrap_err().to_string();
        assert!(err.contains("no-such.toml") && err.contains("paper-2026-12-12"), "{err}");
    }
}
