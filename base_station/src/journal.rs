//! The base station's journal: an append-only file of every accepted fault and every published
//! decision, flushed to disk (fsync) before a fault is acknowledged, so a restarted base station
//! replays it and loses nothing it acknowledged.
//!
//! Format: a sequence of frames `[u32 LE payload length][u32 LE CRC-32 of payload][payload]`,
//! the payload a bincode 2.0.1 (standard configuration) encoding of a `JournalEntry`. A torn last
//! frame (a crash mid-write) is dropped on open; a bad checksum elsewhere is an error naming its
//! offset. `resmon journal DIR` prints it.

use runtime::records::BaseRecord;
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// One journal record. Robots and sensors are 0-based here; `resmon journal` prints them 1-based.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum JournalEntry {
    /// A new fault report was accepted (before it is planned and acknowledged).
    FaultAccepted { robot: u32, sensor: u32, detected_tick: u64, received_tick: u64 },
    /// The decision for that fault, as published; `record` is its line in `base.jsonl` (a
    /// `BaseRecord::Fault` as JSON: internally tagged enums do not fit bincode's format).
    Decision { robot: u32, sensor: u32, detected_tick: u64, state: TeamState, record: String },
    /// The desired graph of `epoch` was realised at `tick`.
    Assembled { epoch: u64, tick: u64 },
    /// Robots were declared lost (or rejoined) and the team re-planned; `record` is its line in
    /// `base.jsonl` (a `BaseRecord::TeamChanged` as JSON).
    TeamChanged { lost: Vec<u32>, rejoined: Vec<u32>, state: TeamState, record: String },
}

impl JournalEntry {
    /// The `base.jsonl` record this entry stands for (none for an accepted fault).
    pub fn record(&self) -> Option<BaseRecord> {
        match self {
            JournalEntry::FaultAccepted { .. } => None,
            JournalEntry::Decision { record, .. } | JournalEntry::TeamChanged { record, .. } => serde_json::from_str(record).ok(),
            JournalEntry::Assembled { epoch, tick } => Some(BaseRecord::Assembled { epoch: *epoch, tick: *tick }),
        }
    }
}

/// A record as the journal stores it.
pub fn record_json(record: &BaseRecord) -> String {
    serde_json::to_string(record).unwrap_or_default()
}

/// The records of `entries` that are missing from a `base.jsonl` holding `recorded` records.
/// The base station journals an event before it records it, so the records are always a prefix
/// of the journal's: a crash between the two leaves only the tail to restore.
pub fn unrecorded(entries: &[JournalEntry], recorded: usize) -> Vec<BaseRecord> {
    entries.iter().filter_map(JournalEntry::record).skip(recorded).collect()
}

/// Everything the base station publishes: epoch, graph, Γ and the alive robots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeamState {
    pub epoch: u64,
    pub decided_tick: u64,
    pub edges: Vec<(u32, u32)>,
    pub resources: Vec<u32>,
    pub alive: u128,
}

#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("cannot open the journal {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("journal {path} is corrupt at byte {offset}: {reason}")]
    Corrupt { path: PathBuf, offset: u64, reason: String },
    #[error("cannot encode a journal entry: {0}")]
    Encode(String),
}

const HEADER: usize = 8;
/// A frame larger than this is not one we wrote.
const MAX_FRAME: usize = 1 << 24;

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// Decodes every complete frame of `bytes`; returns the entries and the length of the good prefix.
fn decode_all(path: &Path, bytes: &[u8]) -> Result<(Vec<JournalEntry>, usize), JournalError> {
    let mut entries = Vec::new();
    let mut at = 0;
    while bytes.len() - at >= HEADER {
        let len = u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes")) as usize;
        let crc = u32::from_le_bytes(bytes[at + 4..at + 8].try_into().expect("4 bytes"));
        let corrupt = |reason: String| JournalError::Corrupt { path: path.into(), offset: at as u64, reason };
        if len > MAX_FRAME {
            return Err(corrupt(format!("frame length {len}")));
        }
        // A torn last frame is dropped, unless an intact frame follows it: then its length was
        // damaged, and dropping the rest would lose acknowledged entries.
        if bytes.len() - at - HEADER < len {
            if let Some(next) = intact_frame_from(bytes, at + 1) {
                return Err(corrupt(format!("frame length {len} runs past the end, but an intact frame starts at byte {next}")));
            }
            break;
        }
        let payload = &bytes[at + HEADER..at + HEADER + len];
        if crc32fast::hash(payload) != crc {
            // A torn write can also leave a full-length frame of garbage at the very end.
            if at + HEADER + len == bytes.len() {
                if let Some(next) = intact_frame_from(bytes, at + 1) {
                    return Err(corrupt(format!("checksum mismatch, and an intact frame starts at byte {next}")));
                }
                break;
            }
            return Err(corrupt("checksum mismatch".into()));
        }
        let (entry, _) = bincode::serde::decode_from_slice::<JournalEntry, _>(payload, config()).map_err(|e| corrupt(e.to_string()))?;
        entries.push(entry);
        at += HEADER + len;
    }
    Ok((entries, at))
}

/// The first offset from `from` on where a whole frame with a matching checksum and a decodable
/// entry starts (a torn tail holds none: a stray match needs a 32-bit checksum collision).
fn intact_frame_from(bytes: &[u8], from: usize) -> Option<usize> {
    (from..bytes.len().saturating_sub(HEADER - 1)).find(|&at| {
        let len = u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes")) as usize;
        let crc = u32::from_le_bytes(bytes[at + 4..at + 8].try_into().expect("4 bytes"));
        len <= MAX_FRAME
            && bytes.len() - at - HEADER >= len
            && crc32fast::hash(&bytes[at + HEADER..at + HEADER + len]) == crc
            && bincode::serde::decode_from_slice::<JournalEntry, _>(&bytes[at + HEADER..at + HEADER + len], config()).is_ok()
    })
}

/// Reads a journal (a missing file is an empty journal).
pub fn read_journal(path: &Path) -> Result<Vec<JournalEntry>, JournalError> {
    match std::fs::read(path) {
        Ok(bytes) => decode_all(path, &bytes).map(|(e, _)| e),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(source) => Err(JournalError::Io { path: path.into(), source }),
    }
}

pub struct Journal {
    path: PathBuf,
    file: File,
}

impl Journal {
    /// Opens (creating) the journal, drops a torn last frame, and returns the entries so far.
    pub fn open(path: &Path) -> Result<(Self, Vec<JournalEntry>), JournalError> {
        let io = |source| JournalError::Io { path: path.into(), source };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut file = OpenOptions::new().create(true).read(true).append(true).open(path).map_err(io)?;
        let mut bytes = Vec::new();
        file.read_to_end(&mut bytes).map_err(io)?;
        let (entries, good) = decode_all(path, &bytes)?;
        if good < bytes.len() {
            file.set_len(good as u64).map_err(io)?;
        }
        Ok((Self { path: path.into(), file }, entries))
    }

    /// Appends an entry and forces it to disk before returning.
    pub fn append(&mut self, entry: &JournalEntry) -> Result<(), JournalError> {
        let payload = bincode::serde::encode_to_vec(entry, config()).map_err(|e| JournalError::Encode(e.to_string()))?;
        let mut frame = Vec::with_capacity(HEADER + payload.len());
        frame.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        frame.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        frame.extend_from_slice(&payload);
        let io = |source| JournalError::Io { path: self.path.clone(), source };
        self.file.write_all(&frame).map_err(io)?;
        self.file.sync_data().map_err(io)
    }
}

/// One line per entry, 1-based, for `resmon journal`.
pub fn describe(e: &JournalEntry) -> String {
    let edges = |s: &TeamState| s.edges.iter().map(|(i, j)| format!("{}-{}", i + 1, j + 1)).collect::<Vec<_>>().join(" ");
    let ids = |v: &[u32]| v.iter().map(|i| (i + 1).to_string()).collect::<Vec<_>>().join(",");
    match e {
        JournalEntry::FaultAccepted { robot, sensor, detected_tick, received_tick } => {
            format!("fault accepted: robot {} sensor {} (first silent at tick {detected_tick}, received at tick {received_tick})", robot + 1, sensor + 1)
        }
        JournalEntry::Decision { robot, sensor, state, .. } => format!(
            "decision for robot {} sensor {}: {} → epoch {} at tick {}, edges [{}]",
            robot + 1,
            sensor + 1,
            match e.record() {
                Some(BaseRecord::Fault { verdict, decision_ms, .. }) => format!("{verdict} in {decision_ms:.3} ms"),
                other => format!("unexpected record {other:?}"),
            },
            state.epoch,
            state.decided_tick,
            edges(state)
        ),
        JournalEntry::Assembled { epoch, tick } => format!("epoch {epoch} assembled at tick {tick}"),
        JournalEntry::TeamChanged { lost, rejoined, state, .. } => {
            format!("team changed: lost [{}], rejoined [{}] → epoch {} at tick {}, edges [{}]", ids(lost), ids(rejoined), state.epoch, state.decided_tick, edges(state))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(epoch: u64) -> TeamState {
        TeamState { epoch, decided_tick: 10 * epoch, edges: vec![(0, 1), (1, 2)], resources: vec![3, 1, 2], alive: 0b111 }
    }

    #[test]
    fn round_trip_survives_reopen_and_a_torn_tail() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("data/base.journal");
        let entries = vec![
            JournalEntry::FaultAccepted { robot: 6, sensor: 3, detected_tick: 150, received_tick: 152 },
            JournalEntry::Decision { robot: 6, sensor: 3, detected_tick: 150, state: state(2), record: record_json(&fault_record(2)) },
            JournalEntry::Assembled { epoch: 2, tick: 215 },
        ];
        {
            let (mut j, old) = Journal::open(&path).unwrap();
            assert!(old.is_empty());
            for e in &entries {
                j.append(e).unwrap();
            }
        }
        // A crash mid-write leaves half a frame.
        let good_len = std::fs::metadata(&path).unwrap().len();
        std::fs::OpenOptions::new().append(true).open(&path).unwrap().write_all(&[40, 0, 0, 0, 1, 2]).unwrap();
        let (mut j, back) = Journal::open(&path).unwrap();
        assert_eq!(back, entries);
        assert_eq!(std::fs::metadata(&path).unwrap().len(), good_len, "the torn frame is cut off");
        let team_changed = BaseRecord::TeamChanged { tick: 300, lost: vec![3], rejoined: vec![], added: vec![[1, 2]], removed: vec![], epoch: 3, alive: vec![1, 2] };
        j.append(&JournalEntry::TeamChanged { lost: vec![2], rejoined: vec![], state: state(3), record: record_json(&team_changed) }).unwrap();
        let all = read_journal(&path).unwrap();
        assert_eq!(all.len(), 4);
        assert!(describe(&back[1]).contains("robot 7 sensor 4: reconfigured in 0.300 ms"), "{}", describe(&back[1]));
        // The base.jsonl records missing after a crash between journaling and recording.
        let records = vec![fault_record(2), BaseRecord::Assembled { epoch: 2, tick: 215 }, team_changed];
        assert_eq!(unrecorded(&all, 0), records);
        assert_eq!(unrecorded(&all, 2), records[2..].to_vec());
        assert!(unrecorded(&all, 3).is_empty());
        assert!(unrecorded(&all, 7).is_empty());
    }

    fn fault_record(epoch: u64) -> BaseRecord {
        BaseRecord::Fault { tick: 150, robot: 7, sensor: 4, verdict: ipc_types::Verdict::Reconfigured, lost_oho: vec![8], added: vec![[4, 8]], removed: vec![], decision_ms: 0.3, epoch, decided_tick: 152, objective: Some(1.5) }
    }

    #[test]
    fn corruption_in_the_middle_is_an_error_naming_the_offset() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j");
        {
            let (mut j, _) = Journal::open(&path).unwrap();
            j.append(&JournalEntry::Assembled { epoch: 1, tick: 1 }).unwrap();
            j.append(&JournalEntry::Assembled { epoch: 2, tick: 2 }).unwrap();
        }
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[HEADER] ^= 0xff; // first payload byte
        std::fs::write(&path, &bytes).unwrap();
        let err = read_journal(&path).unwrap_err().to_string();
        assert!(err.contains("corrupt at byte 0"), "{err}");
        assert!(read_journal(&dir.path().join("missing")).unwrap().is_empty());
    }
}
