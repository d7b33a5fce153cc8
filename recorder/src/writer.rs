//! The writer thread: encodes and writes the batches a queue bounded in messages hands it, and
//! the scene built from them (to the file and, if served, to the live viewers), at a lower
//! priority than the receiving thread, so that the control loop's processes go first.

use crate::core::{RecorderCore, Refused};
use crate::live::LiveScene;
use crate::scene::SceneBuilder;
use crate::{Captured, RECORDING_FILE, RUN_METADATA, RecordingWriter};
use crossbeam::channel::{Receiver, Sender};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;
use tracing::{error, warn};

/// The writer thread's nice value.
const WRITER_NICE: i32 = 10;

/// The scene of a recording: built from its messages, written to it and, if served, sent live.
pub struct Scene {
    pub builder: SceneBuilder,
    pub live: Option<LiveScene>,
}

/// A recording being written on its own thread. The captures go over in batches, one per
/// [`Self::queue`] (the recorder drains every channel once a tick): handing them over one by one
/// woke the thread, or made it spin and yield, once per message.
pub struct WriterThread<W: Write + Seek> {
    tx: Sender<Vec<Captured>>,
    /// Messages handed over and not yet written.
    pending: Arc<AtomicUsize>,
    capacity: usize,
    thread: JoinHandle<(RecordingWriter<W>, u64)>,
}

impl WriterThread<BufWriter<File>> {
    /// Creates the recording at `path` with the scenario attached, the run's `facts` and the
    /// scene's channels, written out before any message, and starts its thread.
    pub fn create(path: &Path, time_step_s: f64, scenario_toml: &str, facts: BTreeMap<String, String>, scene: Scene, capacity: usize) -> Result<Self, Box<dyn std::error::Error>> {
        let file = File::create(path).map_err(|e| format!("cannot create {}: {e}", path.display()))?;
        let mut writer = RecordingWriter::create(BufWriter::new(file), time_step_s)?;
        writer.add_scene_channels(scene.builder.channels())?;
        writer.attach_scenario(scenario_toml)?;
        writer.write_metadata(RUN_METADATA, facts)?;
        writer.flush()?;
        Ok(Self::spawn(writer, Some(scene), capacity)?)
    }
}

impl<W: Write + Seek + Send + 'static> WriterThread<W> {
    /// Starts writing to `writer` what [`Self::queue`] hands over, holding at most `capacity`
    /// messages not yet written, and the scene built from them (its channels already added).
    pub fn spawn(writer: RecordingWriter<W>, scene: Option<Scene>, capacity: usize) -> std::io::Result<Self> {
        // Unbounded: `pending` bounds the messages.
        let (tx, rx) = crossbeam::channel::unbounded();
        let pending = Arc::new(AtomicUsize::new(0));
        let written = pending.clone();
        let thread = std::thread::Builder::new().name("mcap-writer".into()).spawn(move || write_loop(writer, scene, rx, &written))?;
        Ok(Self { tx, pending, capacity, thread })
    }

    /// Hands over the core's captures, in one batch, without waiting; the core counts the ones
    /// refused (those beyond the capacity).
    pub fn queue(&self, core: &mut RecorderCore) {
        let room = self.capacity.saturating_sub(self.pending.load(Ordering::Acquire));
        let mut batch = Vec::new();
        while let Some(c) = core.poll_capture() {
            if batch.len() < room {
                batch.push(c);
            } else {
                core.handle_refused(Refused::QueueFull);
            }
        }
        if batch.is_empty() {
            return;
        }
        let n = batch.len();
        self.pending.fetch_add(n, Ordering::AcqRel);
        if self.tx.send(batch).is_err() {
            self.pending.fetch_sub(n, Ordering::AcqRel);
            (0..n).for_each(|_| core.handle_refused(Refused::WriterGone));
        }
    }

    /// Closes the queue and waits for the backlog to be written, calling `alive` meanwhile;
    /// returns the writer and its failures.
    pub fn finish(self, mut alive: impl FnMut()) -> Result<(RecordingWriter<W>, u64), &'static str> {
        drop(self.tx);
        while !self.thread.is_finished() {
            alive();
            std::thread::sleep(Duration::from_millis(20));
        }
        self.thread.join().map_err(|_| "the writer thread panicked")
    }
}

/// Lowers the calling thread's priority to the writer's nice value.
pub(crate) fn lower_priority() {
    // Linux: the nice value of a thread is its own (setpriority(2) with a thread id).
    // SAFETY: plain syscalls on the calling thread.
    unsafe {
        let tid = libc::gettid();
        if libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, WRITER_NICE) != 0 {
            warn!("cannot lower the priority of thread {tid}");
        }
    }
}

fn write_loop<W: Write + Seek>(mut writer: RecordingWriter<W>, mut scene: Option<Scene>, rx: Receiver<Vec<Captured>>, pending: &AtomicUsize) -> (RecordingWriter<W>, u64) {
    lower_priority();
    let mut failures = 0u64;
    let mut fail = |e: crate::RecordingError| {
        if failures == 0 {
            error!("writing {}: {e}", RECORDING_FILE);
        }
        failures += 1;
    };
    for batch in rx.iter() {
        for c in &batch {
            if let Err(e) = writer.write(c) {
                fail(e);
            }
            if let Some(scene) = &mut scene {
                scene.builder.handle(c);
                write_scene(&mut writer, scene, &mut fail);
            }
        }
        pending.fetch_sub(batch.len(), Ordering::AcqRel);
    }
    if let Some(mut scene) = scene {
        scene.builder.finish();
        write_scene(&mut writer, &mut scene, &mut fail);
        if let Some(live) = scene.live {
            live.stop();
        }
    }
    (writer, failures)
}

fn write_scene<W: Write + Seek>(writer: &mut RecordingWriter<W>, scene: &mut Scene, fail: &mut impl FnMut(crate::RecordingError)) {
    while let Some(m) = scene.builder.poll_message() {
        if let Err(e) = writer.write_scene(&m) {
            fail(e);
        }
        if let Some(live) = &mut scene.live {
            live.log(&m);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::RecorderConfig;
    use ipc_types::{Channel, ValidationContext, WorldTick};
    use std::io::Cursor;
    use std::time::Instant;

    fn core_with_ticks(ticks: u64) -> RecorderCore {
        let ctx = ValidationContext::new(2, 3, 6, 8).expect("valid context");
        let mut core = RecorderCore::new(RecorderConfig { robots: 2, ctx, stats_wait: Duration::from_secs(1) }, Instant::now());
        (0..ticks).for_each(|tick| take_tick(&mut core, tick));
        core
    }

    fn take_tick(core: &mut RecorderCore, tick: u64) {
        let mut t = Box::new(WorldTick::zeroed());
        t.tick = tick;
        core.handle_world_tick(&t);
    }

    #[test]
    fn a_batch_beyond_the_capacity_is_refused_and_counted_and_the_rest_is_written() {
        let mut core = core_with_ticks(5);
        let writer = RecordingWriter::create(Cursor::new(Vec::new()), 0.033).unwrap();
        let thread = WriterThread::spawn(writer, None, 3).unwrap();
        thread.queue(&mut core);
        let (writer, failures) = thread.finish(|| {}).unwrap();
        assert_eq!((writer.written(Channel::WorldTick), failures), (3, 0));
        let ending = core.ending(&[], |_| 0, 0, (0.0, 0), None).unwrap();
        assert_eq!(ending.recorder["queue_full"].as_str(), "2");
    }

    #[test]
    fn every_batch_within_the_capacity_is_written() {
        let writer = RecordingWriter::create(Cursor::new(Vec::new()), 0.033).unwrap();
        let thread = WriterThread::spawn(writer, None, 1000).unwrap();
        let mut core = core_with_ticks(0);
        for tick in 0..50 {
            take_tick(&mut core, tick);
            thread.queue(&mut core);
        }
        let (writer, _) = thread.finish(|| {}).unwrap();
        assert_eq!(writer.written(Channel::WorldTick), 50);
        let ending = core.ending(&[], |_| 0, 0, (0.0, 0), None).unwrap();
        assert_eq!(ending.recorder["queue_full"].as_str(), "0");
    }
}
