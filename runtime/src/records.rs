//! The run records every process appends to under `RUN_DIR/data/` (JSON lines), from which
//! `resmon run` assembles `summary.json` and `timeseries.csv`. Ids in records are 1-based.

use ipc_types::{BaseDecision, DecisionKind, InvalidMessage, MAX_ROBOTS, Validate, ValidationContext, Verdict};
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

/// The world's truth and the tracking system at one tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldRecord {
    pub tick: u64,
    pub time_s: f64,
    pub state: Vec<f64>,
    /// x, y, heading of every robot.
    pub poses: Vec<[f64; 3]>,
}

/// One agent's view at one tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentRecord {
    pub tick: u64,
    pub robot: usize,
    pub epoch: u64,
    pub healthy_sensors: Vec<usize>,
    pub oho: bool,
    pub lambda_min: f64,
    pub estimate: Vec<f64>,
    pub neighbours_heard: Vec<usize>,
    pub qp_mode: QpMode,
}

/// How the agent's FCBF QP ended at a tick (recorded as "nominal", "fcbf_slack", "stopped").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpMode {
    /// Every FCBF, safety, wall and speed row held.
    Nominal,
    /// The FCBF rows needed slack; the safety rows held.
    FcbfSlack,
    /// Even the relaxed QP failed: the robot was stopped.
    Stopped,
}

/// One base-station event; its wire form, sent as it is written, is
/// [`BaseDecision`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum BaseRecord {
    /// A fault accepted and decided.
    Fault {
        tick: u64,
        robot: usize,
        sensor: usize,
        /// Benign, reconfigured or catastrophic, never `Verdict::None`.
        verdict: Verdict,
        lost_oho: Vec<usize>,
        added: Vec<[usize; 2]>,
        removed: Vec<[usize; 2]>,
        decision_ms: f64,
        epoch: u64,
        decided_tick: u64,
        objective: Option<f64>,
    },
    /// Every edge of the desired graph of `epoch` is realised by the poses of `tick`.
    Assembled { epoch: u64, tick: u64 },
    /// Robots were declared lost (silent past the grace period) or came back, and the team
    /// was re-planned.
    TeamChanged { tick: u64, lost: Vec<usize>, rejoined: Vec<usize>, added: Vec<[usize; 2]>, removed: Vec<[usize; 2]>, epoch: u64, alive: Vec<usize> },
}

/// Message counters of one process, written when it exits.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ProcessStats {
    pub process: String,
    pub received: u64,
    pub invalid: u64,
    pub dropped: u64,
    pub deadline_misses: u64,
    pub qp_fallbacks: u64,
    /// CPU time the process used (user + system), milliseconds.
    #[serde(default)]
    pub cpu_ms: f64,
    /// Peak resident memory, KiB.
    #[serde(default)]
    pub max_rss_kib: u64,
    /// Agents: CPU time (user + system) from the first tick on, milliseconds: the loop's share
    /// of `cpu_ms`, without start-up.
    #[serde(default)]
    pub loop_cpu_ms: Option<f64>,
    /// Agents: voluntary context switches from the first tick on: how often the process slept.
    #[serde(default)]
    pub loop_sleeps: Option<u64>,
    /// What the process's waits did: agents from their first tick on, the recorder over its run.
    #[serde(default)]
    pub loop_waits: Option<crate::wait::WaitCounts>,
    /// The world only: wall time of each lockstep tick, from publishing it to every answer.
    #[serde(default)]
    pub tick_latency_us: Option<LatencySummary>,
    /// The world in realtime mode: ticks whose period ended before every alive agent's command
    /// of that tick had arrived (the loop did not keep up).
    #[serde(default)]
    pub late_ticks: u64,
}

/// Percentiles of a latency sample, microseconds.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LatencySummary {
    pub count: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
    /// Ticks per second of wall time over the whole loop.
    pub per_second: f64,
}

impl LatencySummary {
    /// From raw samples (µs) and the loop's total wall time.
    pub fn from_samples(mut samples: Vec<f64>, total_s: f64) -> Self {
        samples.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| samples.get(((samples.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(0.0);
        Self { count: samples.len() as u64, p50_us: q(0.5), p90_us: q(0.9), p99_us: q(0.99), max_us: samples.last().copied().unwrap_or(0.0), per_second: if total_s > 0.0 { samples.len() as f64 / total_s } else { 0.0 } }
    }
}

/// (CPU milliseconds, peak RSS KiB) of the calling process, from getrusage(2).
pub fn own_resource_usage() -> (f64, u64) {
    let Some(u) = rusage() else { return (0.0, 0) };
    // Linux carries ru_maxrss over execve from the pre-exec image (a child of a large
    // supervisor would report the supervisor's size); VmHWM belongs to this image only.
    let peak_kib = peak_resident_kib().unwrap_or(u.ru_maxrss.max(0) as u64);
    (cpu_ms(&u), peak_kib)
}

/// This process's CPU time (user + system, milliseconds) and voluntary context switches (each
/// a sleep: a wait that blocked) so far.
pub fn own_cpu_and_sleeps() -> (f64, u64) {
    rusage().map_or((0.0, 0), |u| (cpu_ms(&u), u.ru_nvcsw.max(0) as u64))
}

fn rusage() -> Option<libc::rusage> {
    // SAFETY: getrusage only writes the struct we pass.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    (unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } == 0).then_some(u)
}

fn cpu_ms(u: &libc::rusage) -> f64 {
    let ms = |t: libc::timeval| t.tv_sec as f64 * 1e3 + t.tv_usec as f64 / 1e3;
    ms(u.ru_utime) + ms(u.ru_stime)
}

/// `VmHWM` of /proc/self/status: this process image's peak resident memory, KiB.
fn peak_resident_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status.lines().find_map(|l| l.strip_prefix("VmHWM:")).and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot open {path}: {source}")]
    Open { path: PathBuf, source: std::io::Error },
    #[error("cannot write {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("{path}:{line}: {message}")]
    Parse { path: PathBuf, line: usize, message: String },
}

/// Appends JSON lines to a file (creating its directory).
pub struct JsonlWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl JsonlWriter {
    /// Opens `path` for appending. A torn last line (a process killed mid-write) is cut off
    /// first, so that the records appended after it stay readable: it was never complete.
    pub fn append(path: &Path) -> Result<Self, RecordError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| RecordError::Open { path: dir.into(), source })?;
        }
        let open_err = |source| RecordError::Open { path: path.into(), source };
        let mut file = OpenOptions::new().create(true).read(true).append(true).open(path).map_err(open_err)?;
        let complete = complete_lines_len(&mut file).map_err(open_err)?;
        if complete < file.metadata().map_err(open_err)?.len() {
            file.set_len(complete).map_err(open_err)?;
        }
        Ok(Self { path: path.into(), out: BufWriter::new(file) })
    }

    /// Buffers one record as one line; the line and its newline go to the file together.
    pub fn write<T: Serialize>(&mut self, record: &T) -> Result<(), RecordError> {
        let mut line = serde_json::to_vec(record).map_err(|e| RecordError::Write { path: self.path.clone(), source: e.into() })?;
        line.push(b'\n');
        self.out.write_all(&line).map_err(|source| RecordError::Write { path: self.path.clone(), source })
    }

    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.out.flush().map_err(|source| RecordError::Write { path: self.path.clone(), source })
    }
}

/// The length of the file up to and including its last newline.
fn complete_lines_len(file: &mut File) -> std::io::Result<u64> {
    use std::io::{Read, Seek, SeekFrom};
    let len = file.metadata()?.len();
    let mut end = len;
    let mut chunk = [0u8; 4096];
    while end > 0 {
        let start = end.saturating_sub(chunk.len() as u64);
        let part = &mut chunk[..(end - start) as usize];
        file.seek(SeekFrom::Start(start))?;
        file.read_exact(part)?;
        if let Some(i) = part.iter().rposition(|&b| b == b'\n') {
            return Ok(start + i as u64 + 1);
        }
        end = start;
    }
    Ok(0)
}

/// Reads every record of a JSON-lines file; a malformed line is an error naming it, except a
/// truncated last line (a process killed mid-write), which is skipped.
pub fn read_jsonl<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, RecordError> {
    let file = File::open(path).map_err(|source| RecordError::Open { path: path.into(), source })?;
    let lines: Vec<String> = BufReader::new(file).lines().collect::<Result<_, _>>().map_err(|source| RecordError::Open { path: path.into(), source })?;
    let mut out = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str(line) {
            Ok(r) => out.push(r),
            Err(_) if i + 1 == lines.len() => break,
            Err(e) => return Err(RecordError::Parse { path: path.into(), line: i + 1, message: e.to_string() }),
        }
    }
    Ok(out)
}

/// Follows a JSON-lines file another process appends to: each [`JsonlTail::read_new`] returns
/// the complete lines added since the last call (a line still being written waits for its
/// newline). A file not there yet has no lines.
#[derive(Debug, Clone)]
pub struct JsonlTail {
    path: PathBuf,
    offset: u64,
}

impl JsonlTail {
    pub fn new(path: PathBuf) -> Self {
        Self { path, offset: 0 }
    }

    /// The records of the new complete lines; lines that do not parse as `T` are skipped.
    pub fn read_new<T: DeserializeOwned>(&mut self) -> Vec<T> {
        use std::io::{Seek, SeekFrom};
        let mut out = Vec::new();
        let Ok(mut file) = File::open(&self.path) else { return out };
        if file.seek(SeekFrom::Start(self.offset)).is_err() {
            return out;
        }
        let mut reader = BufReader::new(file);
        let mut line = String::new();
        while let Ok(n) = reader.read_line(&mut line) {
            if n == 0 || !line.ends_with('\n') {
                break;
            }
            self.offset += n as u64;
            if let Ok(record) = serde_json::from_str(&line) {
                out.push(record);
            }
            line.clear();
        }
        out
    }
}

/// The last complete record of a JSON-lines file, read from its end (a restarted process needs
/// only its latest record, and the file grows with the run). `None` when there is none.
pub fn read_last_jsonl<T: DeserializeOwned>(path: &Path) -> Result<Option<T>, RecordError> {
    use std::io::{Read, Seek, SeekFrom};
    let open_err = |source| RecordError::Open { path: path.into(), source };
    let mut file = File::open(path).map_err(open_err)?;
    let end = complete_lines_len(&mut file).map_err(open_err)?;
    // The start of the last complete line: the newline before it, searched in growing windows.
    let mut window = 4096u64;
    loop {
        let start = end.saturating_sub(window);
        let mut buf = vec![0u8; (end - start) as usize];
        file.seek(SeekFrom::Start(start)).map_err(open_err)?;
        file.read_exact(&mut buf).map_err(open_err)?;
        let body = buf.strip_suffix(b"\n").unwrap_or(&buf);
        match body.iter().rposition(|&b| b == b'\n') {
            Some(i) => return parse_line(path, &body[i + 1..]).map(Some),
            None if start == 0 => return if body.iter().all(u8::is_ascii_whitespace) { Ok(None) } else { parse_line(path, body).map(Some) },
            None => window *= 4,
        }
    }
}

fn parse_line<T: DeserializeOwned>(path: &Path, line: &[u8]) -> Result<T, RecordError> {
    serde_json::from_slice(line).map_err(|e| RecordError::Parse { path: path.into(), line: 0, message: e.to_string() })
}

/// The process names of a run: the iceoryx2 node, the supervisor's process, the stats entry and
/// the record files (`agent-3.jsonl`) all use them.
pub const WORLD_PROCESS: &str = "world";
pub const BASE_STATION_PROCESS: &str = "base_station";
pub const RECORDER_PROCESS: &str = "recorder";

/// The agent process of robot `id` (1-based).
pub fn agent_process(id: impl std::fmt::Display) -> String {
    format!("agent-{id}")
}

/// `RUN_DIR/data/<name>`.
pub fn data_path(run_dir: &Path, name: &str) -> PathBuf {
    run_dir.join("data").join(name)
}

impl BaseRecord {
    /// The message of this record, the `seq`-th of `base.jsonl`, in the run `ctx`. Fails on
    /// a record no message can carry exactly: an id outside the run, robots or edges not in
    /// ascending order (the station writes them sorted), a non-finite time.
    pub fn decision(&self, seq: u64, ctx: &ValidationContext) -> Result<BaseDecision, InvalidMessage> {
        let n = ctx.robot_count();
        let mut m = BaseDecision::zeroed();
        m.seq = seq;
        m.robot_count = n;
        match self {
            BaseRecord::Fault { tick, robot, sensor, verdict, lost_oho, added, removed, decision_ms, epoch, decided_tick, objective } => {
                m.kind = DecisionKind::Fault.into();
                m.epoch = *epoch;
                m.detected_tick = *tick;
                m.decided_tick = *decided_tick;
                m.robot = index_of_id("robot", *robot, n)?;
                m.sensor = index_of_id("sensor", *sensor, ctx.sensor_count())?;
                m.verdict = (*verdict).into();
                // As base.jsonl holds it: JSON has no non-finite numbers, serde_json writes null.
                if let Some(j) = objective.filter(|j| j.is_finite()) {
                    (m.has_objective, m.objective) = (1, j);
                }
                m.decision_ms = *decision_ms;
                m.lost_oho = robot_mask("lost_oho", lost_oho, n)?;
                m.added = edge_rows("added", added, n)?;
                m.removed = edge_rows("removed", removed, n)?;
            }
            BaseRecord::TeamChanged { tick, lost, rejoined, added, removed, epoch, alive } => {
                m.kind = DecisionKind::TeamChanged.into();
                m.epoch = *epoch;
                m.decided_tick = *tick;
                m.lost = robot_mask("lost", lost, n)?;
                m.rejoined = robot_mask("rejoined", rejoined, n)?;
                m.alive = robot_mask("alive", alive, n)?;
                m.added = edge_rows("added", added, n)?;
                m.removed = edge_rows("removed", removed, n)?;
            }
            BaseRecord::Assembled { epoch, tick } => {
                m.kind = DecisionKind::Assembled.into();
                m.epoch = *epoch;
                m.assembled_tick = *tick;
            }
        }
        m.validate(ctx)?;
        Ok(m)
    }

    /// The record the message `m` carries, if it is valid in the run `ctx`.
    pub fn from_decision(m: &BaseDecision, ctx: &ValidationContext) -> Result<Self, InvalidMessage> {
        m.validate(ctx)?;
        let n = m.robot_count as usize;
        let ids = |mask: u128| (0..n).filter(|&i| mask >> i & 1 == 1).map(|i| i + 1).collect::<Vec<_>>();
        let edges = |rows: &[u128; MAX_ROBOTS]| {
            (0..n).flat_map(|i| (i + 1..n).filter(move |&j| rows[i] >> j & 1 == 1).map(move |j| [i + 1, j + 1])).collect::<Vec<_>>()
        };
        // Validated: the kind and the verdict are known values.
        let kind = m.kind().map_err(|e| InvalidMessage::InvalidEnum { field: "kind".into(), kind: e.kind, value: e.value })?;
        Ok(match kind {
            DecisionKind::Fault => BaseRecord::Fault {
                tick: m.detected_tick,
                robot: m.robot as usize + 1,
                sensor: m.sensor as usize + 1,
                verdict: Verdict::try_from(m.verdict).map_err(|e| InvalidMessage::InvalidEnum { field: "verdict".into(), kind: e.kind, value: e.value })?,
                lost_oho: ids(m.lost_oho),
                added: edges(&m.added),
                removed: edges(&m.removed),
                decision_ms: m.decision_ms,
                epoch: m.epoch,
                decided_tick: m.decided_tick,
                objective: (m.has_objective == 1).then_some(m.objective),
            },
            DecisionKind::TeamChanged => BaseRecord::TeamChanged {
                tick: m.decided_tick,
                lost: ids(m.lost),
                rejoined: ids(m.rejoined),
                added: edges(&m.added),
                removed: edges(&m.removed),
                epoch: m.epoch,
                alive: ids(m.alive),
            },
            DecisionKind::Assembled => BaseRecord::Assembled { epoch: m.epoch, tick: m.assembled_tick },
        })
    }
}

/// The 0-based index of the 1-based id `id` of one of `count` robots or sensors.
fn index_of_id(field: &str, id: usize, count: u32) -> Result<u32, InvalidMessage> {
    if (1..=count as usize).contains(&id) {
        Ok(id as u32 - 1)
    } else {
        Err(InvalidMessage::NotAnId { field: field.into(), value: id as u64, count })
    }
}

/// The mask of a strictly ascending list of 1-based robot ids.
fn robot_mask(field: &str, ids: &[usize], n: u32) -> Result<u128, InvalidMessage> {
    let mut mask = 0u128;
    for (k, &id) in ids.iter().enumerate() {
        let i = index_of_id(&format!("{field}[{k}]"), id, n)?;
        if mask >> i != 0 {
            return Err(InvalidMessage::Unordered { field: field.into() });
        }
        mask |= 1 << i;
    }
    Ok(mask)
}

/// The neighbour bitsets of a list of edges [i, j] (1-based ids, i < j), strictly ascending.
fn edge_rows(field: &str, edges: &[[usize; 2]], n: u32) -> Result<[u128; MAX_ROBOTS], InvalidMessage> {
    let mut rows = [0u128; MAX_ROBOTS];
    let mut previous = None;
    for (k, &[a, b]) in edges.iter().enumerate() {
        let i = index_of_id(&format!("{field}[{k}][0]"), a, n)? as usize;
        let j = index_of_id(&format!("{field}[{k}][1]"), b, n)? as usize;
        if i >= j || previous.is_some_and(|p| p >= (i, j)) {
            return Err(InvalidMessage::Unordered { field: field.into() });
        }
        previous = Some((i, j));
        rows[i] |= 1 << j;
        rows[j] |= 1 << i;
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 4 robots, 3 sensors, state dimension 6, at most 8 rows per robot.
    fn ctx() -> ValidationContext {
        ValidationContext::new(4, 3, 6, 8).expect("valid context")
    }

    fn fault_record() -> BaseRecord {
        BaseRecord::Fault {
            tick: 150,
            robot: 3,
            sensor: 2,
            verdict: Verdict::Reconfigured,
            lost_oho: vec![1, 3],
            added: vec![[1, 4], [2, 3]],
            removed: vec![[3, 4]],
            decision_ms: 0.1 + 0.2,
            epoch: 2,
            decided_tick: 152,
            objective: Some(1.0 / 3.0),
        }
    }

    /// One record of each kind, with and without the optional parts.
    fn every_kind_of_record() -> Vec<BaseRecord> {
        vec![
            fault_record(),
            BaseRecord::Fault { tick: 0, robot: 4, sensor: 1, verdict: Verdict::Catastrophic, lost_oho: vec![], added: vec![], removed: vec![], decision_ms: 0.0, epoch: 9, decided_tick: 3, objective: None },
            BaseRecord::Fault { tick: 7, robot: 1, sensor: 3, verdict: Verdict::Benign, lost_oho: vec![], added: vec![], removed: vec![], decision_ms: 12.5e-3, epoch: 3, decided_tick: 8, objective: Some(20.0) },
            BaseRecord::TeamChanged { tick: 300, lost: vec![2], rejoined: vec![], added: vec![[1, 3]], removed: vec![[1, 2], [2, 4]], epoch: 4, alive: vec![1, 3, 4] },
            BaseRecord::TeamChanged { tick: 400, lost: vec![], rejoined: vec![2], added: vec![], removed: vec![], epoch: 5, alive: vec![1, 2, 3, 4] },
            BaseRecord::Assembled { epoch: 2, tick: 190 },
        ]
    }

    #[test]
    fn decisions_and_their_records_convert_into_each_other_exactly() {
        let c = ctx();
        for (seq, record) in every_kind_of_record().into_iter().enumerate() {
            let m = record.decision(seq as u64, &c).unwrap_or_else(|e| panic!("{record:?}: {e}"));
            assert_eq!(m.validate(&c), Ok(()));
            assert_eq!(m.seq, seq as u64);
            let back = BaseRecord::from_decision(&m, &c).unwrap();
            assert_eq!(back, record);
            assert_eq!(back.decision(seq as u64, &c), Ok(m), "and back again");
            // Bit for bit, also through the JSON of base.jsonl.
            let line = serde_json::to_string(&back).unwrap();
            assert_eq!(serde_json::from_str::<BaseRecord>(&line).unwrap(), record);
            assert_eq!(line, serde_json::to_string(&record).unwrap());
        }
        let m = fault_record().decision(0, &c).unwrap();
        assert_eq!((m.kind(), m.robot, m.sensor, m.lost_oho), (Ok(DecisionKind::Fault), 2, 1, 0b101));
        assert!(m.added[0] >> 3 & 1 == 1 && m.added[3] & 1 == 1, "edges are symmetric bitsets");
        assert_eq!(m.decision_ms.to_bits(), (0.1f64 + 0.2).to_bits());
    }

    #[test]
    fn a_record_no_decision_carries_exactly_is_refused() {
        let c = ctx();
        let with = |f: &dyn Fn(&mut BaseRecord)| {
            let mut r = fault_record();
            f(&mut r);
            r.decision(0, &c).unwrap_err()
        };
        let e = with(&|r| if let BaseRecord::Fault { robot, .. } = r { *robot = 0 });
        assert_eq!(e, InvalidMessage::NotAnId { field: "robot".into(), value: 0, count: 4 });
        let e = with(&|r| if let BaseRecord::Fault { sensor, .. } = r { *sensor = 4 });
        assert_eq!(e.field(), "sensor");
        let e = with(&|r| if let BaseRecord::Fault { lost_oho, .. } = r { *lost_oho = vec![3, 1] });
        assert_eq!(e, InvalidMessage::Unordered { field: "lost_oho".into() });
        let e = with(&|r| if let BaseRecord::Fault { lost_oho, .. } = r { *lost_oho = vec![1, 1] });
        assert_eq!(e.field(), "lost_oho");
        let e = with(&|r| if let BaseRecord::Fault { lost_oho, .. } = r { *lost_oho = vec![5] });
        assert_eq!(e.field(), "lost_oho[0]");
        let e = with(&|r| if let BaseRecord::Fault { added, .. } = r { *added = vec![[4, 1]] });
        assert_eq!(e, InvalidMessage::Unordered { field: "added".into() });
        let e = with(&|r| if let BaseRecord::Fault { added, .. } = r { *added = vec![[2, 3], [1, 4]] });
        assert_eq!(e.field(), "added");
        let e = with(&|r| if let BaseRecord::Fault { removed, .. } = r { *removed = vec![[1, 9]] });
        assert_eq!(e.field(), "removed[0][1]");
        let e = with(&|r| if let BaseRecord::Fault { verdict, .. } = r { *verdict = Verdict::None });
        assert_eq!(e.field(), "verdict");
        let e = with(&|r| if let BaseRecord::Fault { decision_ms, .. } = r { *decision_ms = f64::NAN });
        assert_eq!(e.field(), "decision_ms");
        let team = BaseRecord::TeamChanged { tick: 1, lost: vec![], rejoined: vec![], added: vec![], removed: vec![], epoch: 2, alive: vec![0] };
        assert_eq!(team.decision(0, &c).unwrap_err().field(), "alive[0]");
        // A non-finite objective is stored as base.jsonl stores it: as none.
        let mut r = fault_record();
        if let BaseRecord::Fault { objective, .. } = &mut r {
            *objective = Some(f64::INFINITY);
        }
        assert!(matches!(BaseRecord::from_decision(&r.decision(0, &c).unwrap(), &c), Ok(BaseRecord::Fault { objective: None, .. })));
    }

    #[test]
    fn base_decision_bad_fields_are_named() {
        let c = ctx();
        let good = fault_record().decision(0, &c).unwrap();
        let assembled = BaseRecord::Assembled { epoch: 2, tick: 190 }.decision(1, &c).unwrap();
        let team = every_kind_of_record()[3].decision(2, &c).unwrap();
        let bad = |base: &BaseDecision, f: &dyn Fn(&mut BaseDecision), field: &str| {
            let mut m = *base;
            f(&mut m);
            let e = m.validate(&c).expect_err(field);
            assert_eq!(e.field(), field, "{e} names the wrong field");
            // Compared as text: a NaN in the error is not equal to itself.
            assert_eq!(BaseRecord::from_decision(&m, &c).map_err(|e| e.to_string()), Err(e.to_string()), "no record of an invalid message");
            e
        };
        assert!(matches!(bad(&good, &|m| m.kind = 3, "kind"), InvalidMessage::InvalidEnum { kind: "DecisionKind", value: 3, .. }));
        bad(&good, &|m| m.robot_count = 5, "robot_count");
        bad(&good, &|m| m.robot = 4, "robot");
        bad(&good, &|m| m.sensor = 3, "sensor");
        bad(&good, &|m| m.verdict = 9, "verdict");
        bad(&good, &|m| m.verdict = Verdict::None.into(), "verdict");
        bad(&good, &|m| m.has_objective = 2, "has_objective");
        bad(&good, &|m| m.objective = f64::NAN, "objective");
        bad(&good, &|m| (m.has_objective, m.objective) = (0, 1.0), "objective");
        bad(&good, &|m| m.decision_ms = f64::INFINITY, "decision_ms");
        bad(&good, &|m| m.lost_oho = 1 << 4, "lost_oho");
        assert!(matches!(bad(&good, &|m| m.added[0] |= 1 << 2, "added"), InvalidMessage::Asymmetric { .. }));
        bad(&good, &|m| m.removed[1] |= 1 << 1, "removed[1]");
        bad(&good, &|m| m.removed[5] = 1, "removed[5]");
        assert_eq!(bad(&good, &|m| m.alive = 1, "alive"), InvalidMessage::Unused { field: "alive".into(), kind: "fault" });
        bad(&good, &|m| m.assembled_tick = 3, "assembled_tick");
        bad(&team, &|m| m.verdict = Verdict::Benign.into(), "verdict");
        bad(&team, &|m| m.lost = 1 << 4, "lost");
        bad(&team, &|m| m.detected_tick = 1, "detected_tick");
        bad(&team, &|m| m.decision_ms = -0.0, "decision_ms");
        bad(&assembled, &|m| m.decided_tick = 1, "decided_tick");
        bad(&assembled, &|m| m.added[0] = 0b10, "added");
        bad(&assembled, &|m| m.robot = 1, "robot");
        assert_eq!(BaseDecision::zeroed().validate(&c).map_err(|e| e.field().to_string()), Err("robot_count".into()));
    }

    #[test]
    fn latency_percentiles() {
        let l = LatencySummary::from_samples((1..=100).map(f64::from).collect(), 2.0);
        assert_eq!((l.count, l.p50_us, l.p99_us, l.max_us), (100, 51.0, 99.0, 100.0));
        assert_eq!(l.per_second, 50.0);
        let (cpu, rss) = own_resource_usage();
        assert!(cpu > 0.0 && rss > 0);
        // VmHWM is at least the current resident set (VmRSS).
        let status = std::fs::read_to_string("/proc/self/status").unwrap();
        let vm_rss: u64 = status.lines().find_map(|l| l.strip_prefix("VmRSS:")).unwrap().trim().trim_end_matches("kB").trim().parse().unwrap();
        assert!(peak_resident_kib().unwrap() >= vm_rss);
    }

    #[test]
    fn round_trip_and_truncated_tail() {
        let dir = std::env::temp_dir().join(format!("resmon-records-{}", std::process::id()));
        let path = dir.join("data/base.jsonl");
        let _ = std::fs::remove_file(&path);
        let mut w = JsonlWriter::append(&path).unwrap();
        let rec = BaseRecord::Assembled { epoch: 2, tick: 190 };
        w.write(&rec).unwrap();
        w.write(&BaseRecord::Assembled { epoch: 3, tick: 500 }).unwrap();
        w.flush().unwrap();
        std::fs::OpenOptions::new().append(true).open(&path).unwrap().write_all(b"{\"kind\":\"assem").unwrap();
        let back: Vec<BaseRecord> = read_jsonl(&path).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[0], rec);
        // A malformed line in the middle is an error naming the line.
        std::fs::write(&path, "{\"kind\":\"assembled\",\"epoch\":1,\"tick\":2}\nnot json\n{\"kind\":\"assembled\",\"epoch\":1,\"tick\":2}\n").unwrap();
        let err = read_jsonl::<BaseRecord>(&path).unwrap_err().to_string();
        assert!(err.contains(":2:"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn appending_after_a_torn_line_cuts_it_off() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("agent-1.jsonl");
        // Longer than one read chunk, so the search for the last newline crosses chunks.
        let long = BaseRecord::TeamChanged { tick: 1, lost: (1..2000).collect(), rejoined: vec![], added: vec![], removed: vec![], epoch: 2, alive: vec![] };
        {
            let mut w = JsonlWriter::append(&path).unwrap();
            w.write(&BaseRecord::Assembled { epoch: 1, tick: 1 }).unwrap();
            w.write(&long).unwrap();
            w.flush().unwrap();
        }
        let intact = std::fs::read(&path).unwrap();
        // Killed mid-line, then restarted: the torn line goes, the next record is readable.
        std::fs::OpenOptions::new().append(true).open(&path).unwrap().write_all(&intact[..intact.len() - 7]).unwrap();
        let mut w = JsonlWriter::append(&path).unwrap();
        w.write(&BaseRecord::Assembled { epoch: 3, tick: 9 }).unwrap();
        w.flush().unwrap();
        let back: Vec<BaseRecord> = read_jsonl(&path).unwrap();
        assert_eq!(back.len(), 4, "two records, the complete first line of the torn copy, and the new one");
        assert_eq!(back[1], long);
        assert_eq!(back[3], BaseRecord::Assembled { epoch: 3, tick: 9 });
        assert_eq!(read_last_jsonl::<BaseRecord>(&path).unwrap(), Some(BaseRecord::Assembled { epoch: 3, tick: 9 }));
        // A file that is one torn line becomes empty.
        std::fs::write(&path, b"{\"kind\"").unwrap();
        drop(JsonlWriter::append(&path).unwrap());
        assert_eq!(std::fs::read(&path).unwrap(), b"");
        assert_eq!(read_last_jsonl::<BaseRecord>(&path).unwrap(), None);
    }

    #[test]
    fn the_last_record_is_read_from_the_end() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.jsonl");
        let mut w = JsonlWriter::append(&path).unwrap();
        // Records longer than the first search window, so the window has to grow.
        for tick in 0..50 {
            w.write(&BaseRecord::TeamChanged { tick, lost: (0..1500).collect(), rejoined: vec![], added: vec![], removed: vec![], epoch: tick, alive: vec![] }).unwrap();
        }
        w.flush().unwrap();
        let all: Vec<BaseRecord> = read_jsonl(&path).unwrap();
        assert_eq!(read_last_jsonl::<BaseRecord>(&path).unwrap().as_ref(), all.last());
        std::fs::write(&path, "{\"kind\":\"assembled\",\"epoch\":1,\"tick\":2}\n").unwrap();
        assert_eq!(read_last_jsonl::<BaseRecord>(&path).unwrap(), Some(BaseRecord::Assembled { epoch: 1, tick: 2 }));
        std::fs::write(&path, "not json\n").unwrap();
        assert!(read_last_jsonl::<BaseRecord>(&path).is_err());
    }
}

impl ProcessStats {
    /// Adds one inbox's counters.
    pub fn absorb(&mut self, s: &crate::transport::InboxStats) {
        self.received += s.received;
        self.invalid += s.invalid;
        self.dropped += s.receive_errors;
    }

    /// Writes `RUN_DIR/data/<process>.stats.json`, with the process's CPU time and peak memory.
    pub fn write(&self, run_dir: &Path) -> Result<(), RecordError> {
        let mut this = self.clone();
        (this.cpu_ms, this.max_rss_kib) = own_resource_usage();
        let path = data_path(run_dir, &format!("{}.stats.json", self.process));
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| RecordError::Open { path: dir.into(), source })?;
        }
        let text = serde_json::to_string_pretty(&this).unwrap_or_default();
        std::fs::write(&path, text).map_err(|source| RecordError::Write { path, source })
    }
}
