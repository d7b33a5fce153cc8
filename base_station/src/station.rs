//! The base station's logic, free of IPC: accepting fault reports (each fault applied once),
//! deciding with a planner policy, tracking the assembly of the desired graph from the robots'
//! poses, and the desired-graph message. The `base_station` process is a thin shell around it.

use crate::journal::{JournalEntry, TeamState};
use planner::{plan, PlanRequest, PlanStatus, Policy};
use runtime::records::BaseRecord;
use ipc_types::{DesiredGraph, Phase, Verdict};
use std::collections::BTreeSet;
use team_model::graph::{distance, reference_point};
use team_model::sensors::SensorSet;
use team_model::{Graph, Scenario, TeamModel};

/// A fault as reported by an agent (0-based robot and sensor).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Fault {
    pub detected_tick: u64,
    pub robot: usize,
    pub sensor: usize,
}

pub struct StationCore {
    model: TeamModel,
    delta: f64,
    policy: Policy,
    resources: Vec<SensorSet>,
    graph: Graph,
    alive: u128,
    epoch: u64,
    applied: BTreeSet<(usize, usize)>,
    /// Epoch whose edges are not all realised yet.
    assembling: Option<u64>,
    last_verdict: Verdict,
}

impl StationCore {
    /// Starts from the scenario's initial graph and Γ, as epoch 1.
    pub fn new(s: &Scenario, policy: Policy) -> Self {
        let n = s.robot_count();
        Self {
            model: s.team.clone(),
            delta: s.file.team.communication_range,
            policy,
            resources: s.initial_resources.clone(),
            graph: s.initial_graph.clone(),
            alive: team_model::graph::all_robots(n),
            epoch: 1,
            applied: BTreeSet::new(),
            assembling: None,
            last_verdict: Verdict::None,
        }
    }

    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    pub fn resources(&self) -> &[SensorSet] {
        &self.resources
    }

    pub fn alive(&self) -> u128 {
        self.alive
    }

    /// What the base station publishes, for the journal.
    pub fn team_state(&self, decided_tick: u64) -> TeamState {
        TeamState {
            epoch: self.epoch,
            decided_tick,
            edges: self.graph.edges().into_iter().map(|(i, j)| (i as u32, j as u32)).collect(),
            resources: self.resources.clone(),
            alive: self.alive,
        }
    }

    /// Rebuilds the state a journal describes; returns the faults accepted but not decided
    /// (a decision in flight when the previous base station died), in order.
    pub fn restore(&mut self, entries: &[JournalEntry]) -> Vec<Fault> {
        let mut in_flight: Vec<Fault> = Vec::new();
        for e in entries {
            match e {
                JournalEntry::FaultAccepted { robot, sensor, detected_tick, .. } => {
                    let f = Fault { detected_tick: *detected_tick, robot: *robot as usize, sensor: *sensor as usize };
                    // In flight once, and only if undecided and of this team (a journal left by
                    // another scenario's run names robots and sensors this one lacks).
                    let listed = in_flight.iter().any(|g| (g.robot, g.sensor) == (f.robot, f.sensor));
                    if self.in_team(&f) && self.is_new(&f) && !listed {
                        in_flight.push(f);
                    }
                }
                JournalEntry::Decision { robot, sensor, state, .. } => {
                    let f = Fault { detected_tick: 0, robot: *robot as usize, sensor: *sensor as usize };
                    // Applied once: a repeated decision would roll the state back.
                    if !self.in_team(&f) || !self.applied.insert((f.robot, f.sensor)) {
                        continue;
                    }
                    in_flight.retain(|g| (g.robot, g.sensor) != (f.robot, f.sensor));
                    self.last_verdict = match e.record() {
                        Some(BaseRecord::Fault { verdict, .. }) => verdict,
                        _ => Verdict::Catastrophic,
                    };
                    if self.last_verdict == Verdict::Reconfigured {
                        self.assembling = Some(state.epoch);
                    }
                    self.adopt_state(state);
                }
                JournalEntry::Assembled { epoch, .. } => {
                    if self.assembling.is_some_and(|a| a <= *epoch) {
                        self.assembling = None;
                    }
                }
                JournalEntry::TeamChanged { state, .. } => {
                    // As `change_team` does: new edges are to be assembled.
                    let added = matches!(e.record(), Some(BaseRecord::TeamChanged { added, .. }) if !added.is_empty());
                    if self.adopt_state(state) && added {
                        self.assembling = Some(state.epoch);
                    }
                }
            }
        }
        in_flight
    }

    /// Whether a fault names a robot and a sensor of this team.
    fn in_team(&self, f: &Fault) -> bool {
        f.robot < self.graph.n() && f.sensor < self.model.sensor_count()
    }

    /// Takes a journaled state as a whole, or not at all: not one of another team, and not an
    /// epoch already passed (a repeated entry).
    fn adopt_state(&mut self, st: &TeamState) -> bool {
        let n = self.graph.n();
        if st.resources.len() != n || st.epoch <= self.epoch {
            return false;
        }
        let edges: Vec<(usize, usize)> = st.edges.iter().map(|&(i, j)| (i as usize, j as usize)).collect();
        let Ok(g) = Graph::from_edges(n, &edges) else { return false };
        self.graph = g;
        self.resources = st.resources.clone();
        self.alive = st.alive;
        self.epoch = st.epoch;
        true
    }

    /// Robots leave (`lost`) or come back (`rejoined`); the team is planned again over the alive
    /// robots. Returns the record, or `None` when nothing changes.
    pub fn change_team(&mut self, lost: u128, rejoined: u128, decided_tick: u64, poses: &[[f64; 3]]) -> Option<BaseRecord> {
        let alive = (self.alive & !lost) | rejoined;
        if alive == self.alive {
            return None;
        }
        self.alive = alive;
        let mut req = PlanRequest::new(&self.model, &self.resources, &self.graph);
        req.alive = Some(alive.into());
        let positions: Vec<[f64; 2]> = poses.iter().map(|p| reference_point(*p)).collect();
        req.positions = (positions.len() == self.graph.n()).then_some(&positions[..]);
        let (added, removed) = match plan(&req, &self.policy) {
            Ok(o) => {
                let before = self.graph.clone();
                self.graph = o.graph;
                before.difference(&self.graph)
            }
            Err(e) => {
                tracing::error!("planner refused the team change: {e}");
                (vec![], vec![])
            }
        };
        self.epoch += 1;
        if !added.is_empty() {
            self.assembling = Some(self.epoch);
        }
        let ids = |m: u128| team_model::graph::bits(m).map(|i| i + 1).collect::<Vec<_>>();
        let one_based = |e: &[(usize, usize)]| e.iter().map(|&(i, j)| [i + 1, j + 1]).collect::<Vec<_>>();
        Some(BaseRecord::TeamChanged { tick: decided_tick, lost: ids(lost), rejoined: ids(rejoined), added: one_based(&added), removed: one_based(&removed), epoch: self.epoch, alive: ids(alive) })
    }

    /// Whether this fault is new (false for a duplicate report of an applied fault).
    pub fn is_new(&self, f: &Fault) -> bool {
        !self.applied.contains(&(f.robot, f.sensor))
    }

    /// Applies a new fault to Γ and decides the new graph; returns the record of the decision,
    /// or `None` for a duplicate.
    pub fn decide(&mut self, f: Fault, decided_tick: u64, poses: &[[f64; 3]]) -> Option<BaseRecord> {
        if !self.applied.insert((f.robot, f.sensor)) {
            return None;
        }
        self.resources[f.robot] &= !(1 << f.sensor);
        let positions: Vec<[f64; 2]> = poses.iter().map(|p| reference_point(*p)).collect();
        let mut req = PlanRequest::new(&self.model, &self.resources, &self.graph);
        req.alive = Some(self.alive.into());
        req.faulty_robot = Some(f.robot);
        req.positions = (positions.len() == self.graph.n()).then_some(&positions[..]);
        let started = std::time::Instant::now();
        let outcome = plan(&req, &self.policy);
        let decision_ms = started.elapsed().as_secs_f64() * 1e3;
        let one_based = |e: &[(usize, usize)]| e.iter().map(|&(i, j)| [i + 1, j + 1]).collect::<Vec<_>>();
        let (verdict, lost, added, removed, objective) = match outcome {
            Ok(o) => {
                let verdict = match o.status {
                    PlanStatus::Unchanged => Verdict::Benign,
                    PlanStatus::Reconfigured => Verdict::Reconfigured,
                    PlanStatus::Infeasible => Verdict::Catastrophic,
                };
                if o.status == PlanStatus::Reconfigured {
                    self.graph = o.graph.clone();
                }
                (verdict, o.lost_oho.iter().map(|i| i + 1).collect(), one_based(&o.added), one_based(&o.removed), o.objective)
            }
            Err(e) => {
                tracing::error!("planner refused the decision: {e}");
                (Verdict::Catastrophic, vec![], vec![], vec![], None)
            }
        };
        // Γ changed in every case, so every fault starts a new epoch.
        self.epoch += 1;
        self.last_verdict = verdict;
        if verdict == Verdict::Reconfigured {
            self.assembling = Some(self.epoch);
        }
        Some(BaseRecord::Fault {
            tick: f.detected_tick,
            robot: f.robot + 1,
            sensor: f.sensor + 1,
            verdict,
            lost_oho: lost,
            added,
            removed,
            decision_ms,
            epoch: self.epoch,
            decided_tick,
            objective,
        })
    }

    /// Whether every edge of the desired graph between alive robots is realised at these poses.
    pub fn realised(&self, poses: &[[f64; 3]]) -> bool {
        self.graph.edges().iter().filter(|(i, j)| self.alive & (1u128 << i) != 0 && self.alive & (1u128 << j) != 0).all(|&(i, j)| {
            i < poses.len() && j < poses.len() && distance(reference_point(poses[i]), reference_point(poses[j])) <= self.delta
        })
    }

    /// Records the assembly of the pending epoch once the poses realise it.
    pub fn check_assembly(&mut self, tick: u64, poses: &[[f64; 3]]) -> Option<BaseRecord> {
        let epoch = self.assembling?;
        if !self.realised(poses) {
            return None;
        }
        self.assembling = None;
        Some(BaseRecord::Assembled { epoch, tick })
    }

    pub fn phase(&self) -> Phase {
        if self.assembling.is_some() { Phase::Assembling } else { Phase::Monitoring }
    }

    /// The desired-graph message for the current state.
    pub fn message(&self, decided_tick: u64) -> DesiredGraph {
        let mut m = DesiredGraph::zeroed();
        m.epoch = self.epoch;
        m.robot_count = self.graph.n() as u32;
        for i in 0..self.graph.n() {
            m.adjacency[i] = self.graph.neighbour_bits(i);
            m.resources[i] = self.resources[i];
        }
        m.alive = self.alive;
        m.decided_tick = decided_tick;
        m.phase = self.phase().into();
        m.last_verdict = self.last_verdict.into();
        m
    }
}

/// The newest status of each robot, kept across ticks. A base station that fell a tick behind
/// the world (a restarted one waits out the lockstep deadline for statuses sent before it was
/// up, while the world, after the same deadline, goes on) receives the statuses of tick t+1
/// while it handles tick t. Forgetting them at the end of tick t kept it behind for the rest of
/// the run, every tick a deadline; a status of a later tick answers tick t as well.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatusBoard {
    /// Per robot: (tick, sensors no longer believed healthy) of its newest status of a tick.
    newest: Vec<Option<(u64, SensorSet)>>,
}

impl StatusBoard {
    pub fn new(robot_count: usize) -> Self {
        Self { newest: vec![None; robot_count] }
    }

    /// Takes a status: `tick` ([`AgentStatus::HELLO`](ipc_types::AgentStatus::HELLO) is not a
    /// tick and is ignored), `healthy` the sensors the robot believes healthy. Robots beyond the
    /// team are ignored (the inbox has validated the index).
    pub fn record(&mut self, robot: usize, tick: u64, healthy: SensorSet) {
        if tick == ipc_types::AgentStatus::HELLO {
            return;
        }
        if let Some(slot) = self.newest.get_mut(robot) {
            if slot.is_none_or(|(newest, _)| tick >= newest) {
                *slot = Some((tick, !healthy));
            }
        }
    }

    /// Robots (bit mask) whose newest status is of tick `t` or later.
    pub fn answered(&self, t: u64) -> u128 {
        self.newest.iter().enumerate().filter(|(_, s)| s.is_some_and(|(tick, _)| tick >= t)).fold(0, |m, (i, _)| m | 1u128 << i)
    }

    /// Per robot, the sensors its answer to tick `t` no longer believes healthy (none for a robot
    /// that has not answered).
    pub fn believed_failed(&self, t: u64) -> Vec<SensorSet> {
        self.newest.iter().map(|s| s.filter(|&(tick, _)| tick >= t).map_or(0, |(_, failed)| failed)).collect()
    }
}

/// Whether the station holds a report for every sensor that the robots' statuses of a tick no
/// longer believe healthy (`believed_failed`, per robot) while the station still counts it
/// (`resources`, its Γ): a decision of the tick waits for those reports. An agent sends its
/// report before its status, but across hosts the two travel separately.
pub fn reports_in_hand(resources: &[SensorSet], believed_failed: &[SensorSet], reported: &[SensorSet]) -> bool {
    resources.iter().zip(believed_failed).zip(reported).all(|((&has, &failed), &got)| has & failed & !got == 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_decision_waits_for_the_report_of_every_fault_a_status_shows() {
        let resources = [0b111, 0b011];
        // Robot 0 no longer believes in sensor 2 and the station still counts it: wait.
        assert!(!reports_in_hand(&resources, &[0b100, 0], &[0, 0]));
        assert!(reports_in_hand(&resources, &[0b100, 0], &[0b100, 0]));
        // A sensor the station already dropped (its report was decided) needs nothing more.
        assert!(reports_in_hand(&resources, &[0, 0b100], &[0, 0]));
        // Every robot is checked.
        assert!(!reports_in_hand(&resources, &[0b100, 0b001], &[0b100, 0]));
        assert!(reports_in_hand(&resources, &[!0b111, !0b011], &[0, 0]), "a status's unused bits are no faults");
    }

    #[test]
    fn a_status_of_a_later_tick_answers_the_tick_in_hand_and_hellos_answer_none() {
        let mut board = StatusBoard::new(3);
        assert_eq!(board.answered(0), 0);
        board.record(0, ipc_types::AgentStatus::HELLO, 0b111);
        assert_eq!(board.answered(0), 0, "a hello is no answer");
        // Robot 0 answers tick 5; robot 1 is already at tick 6 (a station a tick behind).
        board.record(0, 5, 0b111);
        board.record(1, 6, 0b101);
        assert_eq!(board.answered(5), 0b011);
        assert_eq!(board.answered(6), 0b010, "robot 0's tick-5 status does not answer tick 6");
        assert_eq!(board.believed_failed(5), vec![!0b111, !0b101, 0]);
        assert_eq!(board.believed_failed(6), vec![0, !0b101, 0]);
        // An older status (a late one) does not replace a newer one; a hello neither.
        board.record(1, 4, 0b111);
        board.record(1, ipc_types::AgentStatus::HELLO, 0b111);
        assert_eq!(board.believed_failed(6)[1], !0b101);
        // Kept across ticks: the tick-6 statuses received during tick 5 answer tick 6.
        board.record(0, 6, 0b011);
        board.record(2, 6, 0b111);
        assert_eq!(board.answered(6), 0b111);
        assert_eq!(board.answered(7), 0);
        // A robot index beyond the team is ignored.
        board.record(3, 6, 0);
        assert_eq!(board.answered(6), 0b111);
    }

    fn paper() -> Scenario {
        team_model::embedded::paper()
    }

    #[test]
    fn paper_faults_are_decided_once_each_with_the_papers_verdicts() {
        let s = paper();
        let mut st = StationCore::new(&s, Policy::Exact);
        let poses = s.initial_poses();
        let mut verdicts = Vec::new();
        for (k, (tick, robot, sensor)) in s.failures().into_iter().enumerate() {
            let f = Fault { detected_tick: tick, robot, sensor };
            let Some(BaseRecord::Fault { verdict, lost_oho, epoch, .. }) = st.decide(f, tick + 2, &poses) else { panic!("fault {k} not decided") };
            assert_eq!(epoch, 2 + k as u64);
            if k == 0 {
                assert_eq!(lost_oho, vec![8], "failure 1 leaves robot 8 without OHO");
            }
            verdicts.push(verdict);
            assert!(st.decide(f, tick + 12, &poses).is_none(), "a duplicate report is applied once");
            assert!(s.team.team_oho(st.graph(), st.resources()));
        }
        use Verdict::{Benign, Reconfigured};
        assert_eq!(verdicts, [Reconfigured, Benign, Reconfigured, Benign, Reconfigured, Benign]);
        assert_eq!(st.resources(), &s.resources_after_failures(6)[..]);
    }

    #[test]
    fn a_restarted_station_replays_its_journal_and_finds_the_decision_in_flight() {
        let s = paper();
        let poses = s.initial_poses();
        let mut st = StationCore::new(&s, Policy::Exact);
        let mut journal = Vec::new();
        for (k, (tick, robot, sensor)) in s.failures().into_iter().enumerate().take(3) {
            let f = Fault { detected_tick: tick, robot, sensor };
            journal.push(JournalEntry::FaultAccepted { robot: robot as u32, sensor: sensor as u32, detected_tick: tick, received_tick: tick + 2 });
            if k == 2 {
                break; // the base station dies before deciding the third fault
            }
            let record = st.decide(f, tick + 2, &poses).unwrap();
            journal.push(JournalEntry::Decision { robot: robot as u32, sensor: sensor as u32, detected_tick: tick, state: st.team_state(tick + 2), record: crate::journal::record_json(&record) });
        }
        let mut again = StationCore::new(&s, Policy::Exact);
        let in_flight = again.restore(&journal);
        assert_eq!(again.graph(), st.graph());
        assert_eq!(again.resources(), st.resources());
        assert_eq!(again.epoch(), st.epoch());
        let (tick, robot, sensor) = s.failures()[2];
        assert_eq!(in_flight, vec![Fault { detected_tick: tick, robot, sensor }]);
        assert!(again.decide(Fault { detected_tick: 150, robot: 6, sensor: 3 }, 999, &poses).is_none(), "replayed faults are not applied twice");
    }

    #[test]
    fn a_lost_robot_leaves_the_plan_and_rejoins_it() {
        let s = paper();
        let poses = s.initial_poses();
        let mut st = StationCore::new(&s, Policy::Exact);
        let Some(BaseRecord::TeamChanged { lost, removed, alive, .. }) = st.change_team(1 << 1, 0, 40, &poses) else { panic!("no team change") };
        assert_eq!(lost, vec![2]);
        assert_eq!(alive, vec![1, 3, 4, 5, 6, 7, 8, 9]);
        assert!(removed.iter().all(|e| e.contains(&2)) && removed.len() == s.initial_graph.degree(1), "every edge of robot 2 goes: {removed:?}");
        assert_eq!(st.graph().degree(1), 0);
        assert!(planner::is_healthy(&s.team, st.graph(), st.resources(), st.alive()));
        assert!(st.change_team(1 << 1, 0, 41, &poses).is_none(), "already lost");
        let Some(BaseRecord::TeamChanged { rejoined, added, .. }) = st.change_team(0, 1 << 1, 90, &poses) else { panic!("no rejoin") };
        assert_eq!(rejoined, vec![2]);
        assert!(!added.is_empty() && st.graph().degree(1) > 0);
        assert!(planner::is_healthy(&s.team, st.graph(), st.resources(), st.alive()));
    }

    #[test]
    fn assembly_is_detected_when_the_new_edges_are_in_range() {
        let s = paper();
        let mut st = StationCore::new(&s, Policy::Exact);
        let mut poses = s.initial_poses();
        let (tick, robot, sensor) = s.failures()[0];
        st.decide(Fault { detected_tick: tick, robot, sensor }, tick, &poses).unwrap();
        assert_eq!(st.phase(), Phase::Assembling);
        assert!(st.check_assembly(tick, &poses).is_none());
        // Put every robot on one spot-ish cluster: every edge realised.
        for (i, p) in poses.iter_mut().enumerate() {
            *p = [0.02 * i as f64, 0.0, 0.0];
        }
        assert_eq!(st.check_assembly(tick + 40, &poses), Some(BaseRecord::Assembled { epoch: 2, tick: tick + 40 }));
        assert_eq!(st.phase(), Phase::Monitoring);
        let m = st.message(tick + 40);
        assert_eq!(m.epoch, 2);
        assert!(m.has_edge(0, 1));
    }
}
