//! The writer thread: encodes and writes what a bounded queue hands it, and the scene built from
//! it (to the file and, if served, to the live viewers), at a lower priority than the receiving
//! thread, so that the control loop's processes go first.

use crate::core::{RecorderCore, Refused};
use crate::live::LiveScene;
use crate::scene::SceneBuilder;
use crate::{Captured, RECORDING_FILE, RUN_METADATA, RecordingWriter};
use crossbeam::channel::{Receiver, Sender, TrySendError};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;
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

/// A recording being written on its own thread.
pub struct WriterThread<W: Write + Seek> {
    tx: Sender<Captured>,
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
        let (tx, rx) = crossbeam::channel::bounded(capacity);
        let thread = std::thread::Builder::new().name("mcap-writer".into()).spawn(move || write_loop(writer, scene, rx))?;
        Ok(Self { tx, thread })
    }

    /// Hands over the core's captures without waiting; the core counts the ones refused.
    pub fn queue(&self, core: &mut RecorderCore) {
        while let Some(c) = core.poll_capture() {
            match self.tx.try_send(c) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => core.handle_refused(Refused::QueueFull),
                Err(TrySendError::Disconnected(_)) => core.handle_refused(Refused::WriterGone),
            }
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

fn write_loop<W: Write + Seek>(mut writer: RecordingWriter<W>, mut scene: Option<Scene>, rx: Receiver<Captured>) -> (RecordingWriter<W>, u64) {
    lower_priority();
    let mut failures = 0u64;
    let mut fail = |e: crate::RecordingError| {
        if failures == 0 {
            error!("writing {}: {e}", RECORDING_FILE);
        }
        failures += 1;
    };
    for c in rx.iter() {
        if let Err(e) = writer.write(&c) {
            fail(e);
        }
        if let Some(scene) = &mut scene {
            scene.builder.handle(&c);
            write_scene(&mut writer, scene, &mut fail);
        }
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
