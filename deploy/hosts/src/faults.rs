//! Link and host faults on simulated hosts (`resmon run --hosts LAYOUT --faults SCRIPT`, which
//! `resmon chaos --hosts` writes): a host's veth link taken down and up again (a radio link that
//! drops), its tunnel SIGKILLed, or every process of the host SIGKILLed and the host started again
//! (a robot's computer losing power). No `tc netem`: the VM's kernel has no `sch_netem`, so a
//! link is either up or down.
//!
//! [`FaultDriver`] is the pure part: it starts the script once the world has published its tick,
//! and says which action is due when. `run_simulated` carries the actions out and writes what it
//! did and saw to `RUN_DIR/faults.jsonl` as [`FaultEvent`]s, from which `resmon chaos` takes its
//! figures.

use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::{Duration, Instant};

/// The file `run_simulated` writes next to the run's records.
pub const FAULT_EVENTS_FILE: &str = "faults.jsonl";

/// Something done to one host.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultAction {
    /// The host's link to the switch goes down: nothing reaches it or leaves it.
    LinkDown,
    LinkUp,
    /// SIGKILL the host's tunnel (its supervisor restarts it).
    KillTunnel,
    /// SIGKILL every process of the host at once, its `resmon host` included.
    KillHost,
    /// Start the host's `resmon host` again after [`FaultAction::KillHost`].
    StartHost,
}

impl FaultAction {
    pub fn name(self) -> &'static str {
        match self {
            FaultAction::LinkDown => "link-down",
            FaultAction::LinkUp => "link-up",
            FaultAction::KillTunnel => "kill-tunnel",
            FaultAction::KillHost => "kill-host",
            FaultAction::StartHost => "start-host",
        }
    }
}

/// One action, this long after the previous one (or after the script began).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaultStep {
    pub after_ms: u64,
    pub action: FaultAction,
}

/// What to do to `host`, beginning when the world has published tick `at_tick`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultScript {
    pub host: String,
    pub at_tick: u64,
    pub steps: Vec<FaultStep>,
}

/// Why a fault script cannot be used.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FaultScriptError {
    #[error("cannot read the fault script {path}: {message}")]
    Read { path: String, message: String },
    #[error("the fault script {path} is not valid JSON of a fault script: {message}")]
    Parse { path: String, message: String },
    #[error("the fault script names host `{host}`, which is not in the layout (hosts: {known})")]
    UnknownHost { host: String, known: String },
    #[error("the fault script has no steps")]
    Empty,
    #[error("step {step} of the fault script: {message}")]
    Step { step: usize, message: String },
    #[error("the fault script leaves host `{host}` {state} at its end")]
    Unfinished { host: String, state: &'static str },
    #[error("host `{host}` runs the world, which cannot be restarted: kill-host would end the run")]
    WorldHost { host: String },
}

impl FaultScript {
    /// Reads and checks a script against the layout's hosts and the host running the world.
    pub fn load(path: &Path, hosts: &[String], world_host: Option<&str>) -> Result<FaultScript, FaultScriptError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| FaultScriptError::Read { path: shown.clone(), message: e.to_string() })?;
        let script: FaultScript = serde_json::from_str(&text).map_err(|e| FaultScriptError::Parse { path: shown, message: e.to_string() })?;
        script.check(hosts, world_host)?;
        Ok(script)
    }

    /// Every link taken down comes back up, every host killed is started again, in that order,
    /// and no host holding the world is killed.
    pub fn check(&self, hosts: &[String], world_host: Option<&str>) -> Result<(), FaultScriptError> {
        if !hosts.iter().any(|h| h == &self.host) {
            return Err(FaultScriptError::UnknownHost { host: self.host.clone(), known: hosts.join(", ") });
        }
        if self.steps.is_empty() {
            return Err(FaultScriptError::Empty);
        }
        let (mut link_down, mut host_down) = (false, false);
        for (k, step) in self.steps.iter().enumerate() {
            let bad = |message: &str| Err(FaultScriptError::Step { step: k + 1, message: message.to_string() });
            match step.action {
                FaultAction::LinkDown if link_down => return bad("link-down while the link is down"),
                FaultAction::LinkUp if !link_down => return bad("link-up while the link is up"),
                FaultAction::KillHost if host_down => return bad("kill-host while the host is down"),
                FaultAction::StartHost if !host_down => return bad("start-host while the host runs"),
                FaultAction::KillTunnel if host_down => return bad("kill-tunnel while the host is down"),
                FaultAction::KillHost if world_host == Some(self.host.as_str()) => return Err(FaultScriptError::WorldHost { host: self.host.clone() }),
                FaultAction::LinkDown | FaultAction::LinkUp => link_down = step.action == FaultAction::LinkDown,
                FaultAction::KillHost | FaultAction::StartHost => host_down = step.action == FaultAction::KillHost,
                FaultAction::KillTunnel => {}
            }
        }
        match (link_down, host_down) {
            (true, _) => Err(FaultScriptError::Unfinished { host: self.host.clone(), state: "with its link down" }),
            (_, true) => Err(FaultScriptError::Unfinished { host: self.host.clone(), state: "down" }),
            _ => Ok(()),
        }
    }
}

/// Follows the run's ticks and says when each step of a script is due.
#[derive(Debug)]
pub struct FaultDriver {
    script: FaultScript,
    /// When the next step is due, once the script has begun.
    next_at: Option<Instant>,
    next: usize,
    host_down: bool,
}

impl FaultDriver {
    pub fn new(script: FaultScript) -> Self {
        Self { script, next_at: None, next: 0, host_down: false }
    }

    pub fn host(&self) -> &str {
        &self.script.host
    }

    /// The world has published `tick` (seen at `now`): the script begins at its tick.
    pub fn see_tick(&mut self, tick: u64, now: Instant) {
        if self.next_at.is_none() && self.next == 0 && tick >= self.script.at_tick {
            self.next_at = self.script.steps.first().map(|s| now + Duration::from_millis(s.after_ms));
        }
    }

    /// The action due at `now`, if any (call again until `None`).
    pub fn poll(&mut self, now: Instant) -> Option<FaultAction> {
        let at = self.next_at.filter(|at| now >= *at)?;
        let action = self.script.steps[self.next].action;
        self.next += 1;
        self.next_at = self.script.steps.get(self.next).map(|s| at + Duration::from_millis(s.after_ms));
        match action {
            FaultAction::KillHost => self.host_down = true,
            FaultAction::StartHost => self.host_down = false,
            _ => {}
        }
        Some(action)
    }

    /// When the next step is due (`None` before the script began and after its end).
    pub fn next_due(&self) -> Option<Instant> {
        self.next_at
    }

    /// Every step was carried out.
    pub fn finished(&self) -> bool {
        self.next == self.script.steps.len()
    }

    /// Between kill-host and start-host: the host's exit is the fault, not a failure.
    pub fn host_down(&self) -> bool {
        self.host_down
    }
}

/// A line of `RUN_DIR/faults.jsonl`; `ms` counts from the start of the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum FaultEvent {
    /// An action was carried out on `host`.
    Injected { ms: f64, action: FaultAction, host: String },
    /// The world's record of `tick` appeared.
    Tick { ms: f64, tick: u64 },
    /// The base station's record of a team change appeared (robots 1-based).
    TeamChanged { ms: f64, tick: u64, lost: Vec<usize>, rejoined: Vec<usize> },
}

#[cfg(test)]
mod tests {
    use super::*;

    fn script(host: &str, steps: &[(u64, FaultAction)]) -> FaultScript {
        FaultScript { host: host.into(), at_tick: 100, steps: steps.iter().map(|&(after_ms, action)| FaultStep { after_ms, action }).collect() }
    }

    fn hosts() -> Vec<String> {
        ["sim", "base", "team-a"].map(String::from).to_vec()
    }

    #[test]
    fn the_script_begins_at_its_tick_and_steps_at_their_offsets() {
        use FaultAction::*;
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut d = FaultDriver::new(script("team-a", &[(0, LinkDown), (300, LinkUp), (200, KillHost), (500, StartHost)]));
        d.see_tick(99, t0);
        assert_eq!((d.poll(ms(10_000)), d.next_due()), (None, None), "nothing before tick 100");
        d.see_tick(100, ms(1000));
        assert_eq!(d.poll(ms(1000)), Some(LinkDown));
        assert_eq!(d.poll(ms(1000)), None);
        assert_eq!(d.next_due(), Some(ms(1300)));
        // Steps count from the previous step's due time, not from when it was polled.
        assert_eq!(d.poll(ms(1350)), Some(LinkUp));
        assert_eq!(d.next_due(), Some(ms(1500)));
        d.see_tick(105, ms(1400));
        assert_eq!(d.next_due(), Some(ms(1500)), "a later tick does not restart the script");
        assert_eq!(d.poll(ms(1500)), Some(KillHost));
        assert!(d.host_down() && !d.finished());
        assert_eq!(d.poll(ms(1999)), None);
        assert_eq!(d.poll(ms(2000)), Some(StartHost));
        assert!(!d.host_down() && d.finished());
        assert_eq!((d.poll(ms(99_999)), d.next_due()), (None, None));
    }

    #[test]
    fn scripts_that_leave_a_host_cut_off_or_down_or_kill_the_world_are_refused() {
        use FaultAction::*;
        let check = |s: FaultScript| s.check(&hosts(), Some("sim")).map_err(|e| e.to_string());
        assert_eq!(check(script("team-a", &[(0, LinkDown), (10, LinkUp), (0, KillTunnel), (0, KillHost), (5, StartHost)])), Ok(()));
        assert_eq!(check(script("team-z", &[(0, KillTunnel)])), Err("the fault script names host `team-z`, which is not in the layout (hosts: sim, base, team-a)".into()));
        assert_eq!(check(script("team-a", &[])), Err("the fault script has no steps".into()));
        assert_eq!(check(script("team-a", &[(0, LinkDown)])), Err("the fault script leaves host `team-a` with its link down at its end".into()));
        assert_eq!(check(script("team-a", &[(0, KillHost)])), Err("the fault script leaves host `team-a` down at its end".into()));
        assert_eq!(check(script("team-a", &[(0, LinkUp)])), Err("step 1 of the fault script: link-up while the link is up".into()));
        assert_eq!(check(script("team-a", &[(0, LinkDown), (0, LinkDown)])), Err("step 2 of the fault script: link-down while the link is down".into()));
        assert_eq!(check(script("team-a", &[(0, StartHost)])), Err("step 1 of the fault script: start-host while the host runs".into()));
        assert_eq!(check(script("team-a", &[(0, KillHost), (0, KillTunnel), (0, StartHost)])), Err("step 2 of the fault script: kill-tunnel while the host is down".into()));
        assert_eq!(check(script("sim", &[(0, KillHost), (0, StartHost)])), Err("host `sim` runs the world, which cannot be restarted: kill-host would end the run".into()));
        assert_eq!(check(script("sim", &[(0, LinkDown), (9, LinkUp)])), Ok(()), "the world's host may be cut off");
    }

    #[test]
    fn a_script_file_that_is_not_one_says_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("faults.json");
        std::fs::write(&path, r#"{"host": "team-a", "at_tick": 3, "steps": [{"after_ms": 0, "action": "unplug"}]}"#).unwrap();
        let e = FaultScript::load(&path, &hosts(), None).unwrap_err().to_string();
        assert!(e.contains("is not valid JSON of a fault script") && e.contains("unknown variant `unplug`"), "{e}");
        let e = FaultScript::load(&dir.path().join("absent.json"), &hosts(), None).unwrap_err().to_string();
        assert!(e.starts_with("cannot read the fault script"), "{e}");
        let good = script("team-a", &[(0, FaultAction::LinkDown), (1500, FaultAction::LinkUp)]);
        std::fs::write(&path, serde_json::to_string(&good).unwrap()).unwrap();
        assert_eq!(FaultScript::load(&path, &hosts(), None), Ok(good));
    }

    #[test]
    fn events_read_back_as_written() {
        let events = [
            FaultEvent::Injected { ms: 1.5, action: FaultAction::KillTunnel, host: "base".into() },
            FaultEvent::Tick { ms: 2.0, tick: 7 },
            FaultEvent::TeamChanged { ms: 3.0, tick: 8, lost: vec![6, 7], rejoined: vec![] },
        ];
        for e in events {
            let line = serde_json::to_string(&e).unwrap();
            assert_eq!(serde_json::from_str::<FaultEvent>(&line).unwrap(), e, "{line}");
        }
        assert_eq!(serde_json::to_string(&FaultEvent::Tick { ms: 2.0, tick: 7 }).unwrap(), r#"{"event":"tick","ms":2.0,"tick":7}"#);
    }
}
