//! The live scene: the scene channels served over the Foxglove WebSocket protocol (v1) while the
//! run goes, for Foxglove or Lichtblick to connect to (`ws://ADDR`). The recorder's writer thread
//! logs each scene message here after writing it to the file: the server queues it per client
//! (at most [`CLIENT_BACKLOG`] messages, the oldest dropped first) and sends it from its own
//! thread, so a slow, stalled or absent viewer never holds the recorder, let alone the run.
//!
//! A channel sends about [`LIVE_RATE_HZ`] messages a second of wall-clock time (the newest
//! one when it is due; the log of events is never thinned): a realtime run (30 Hz) goes out
//! about whole, a lockstep run (about 1,000 ticks a second) at the rate a viewer can show, so that the
//! server and the viewer do not take the cores the run needs. The recording keeps every tick.

use crate::recording::tick_time_ns;
use crate::scene::{SceneChannel, SceneMessage, SceneTopic};
use foxglove::{Context, PartialMetadata, RawChannel, WebSocketServerHandle};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Instant;

/// The address `resmon run --foxglove` serves on when given none: Foxglove's default.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Messages queued per client before the oldest are dropped: a few seconds of the paper's run.
pub const CLIENT_BACKLOG: usize = 4096;
/// The server's name, shown by the viewer.
pub const SERVER_NAME: &str = "resmon";
/// About this many messages a second per channel go to the viewers: a channel skips a message
/// that comes less than 0.8 / LIVE_RATE_HZ s after its last one, so a realtime run's ticks, which
/// come every 1 / 30 s with some jitter, nearly all go out.
pub const LIVE_RATE_HZ: f64 = 30.0;

/// Why the live server did not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("cannot start the server's runtime: {0}")]
    Runtime(std::io::Error),
    #[error("cannot serve the scene on {addr}: {message}")]
    Bind { addr: SocketAddr, message: String },
    #[error("scene channel {topic}: {message}")]
    Channel { topic: String, message: String },
}

/// A running live server.
pub struct LiveScene {
    // Channels log only while their context lives.
    _ctx: Arc<Context>,
    channels: Vec<Arc<RawChannel>>,
    /// Per channel: when it last sent, and whether it is thinned (see [`LIVE_RATE_HZ`]).
    last_sent: Vec<Option<Instant>>,
    thinned: Vec<bool>,
    server: Option<WebSocketServerHandle>,
    time_step_s: f64,
    // Dropped last: the server's tasks run on it.
    runtime: Option<tokio::runtime::Runtime>,
}

impl LiveScene {
    /// Serves `channels` on `addr`; messages are stamped with simulated time (tick × `time_step_s`).
    pub fn start(addr: SocketAddr, channels: &[SceneChannel], time_step_s: f64) -> Result<Self, LiveError> {
        // One worker, at the writer thread's lower priority: the viewer comes after the run.
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("foxglove-live")
            .on_thread_start(crate::writer::lower_priority)
            .enable_all()
            .build()
            .map_err(LiveError::Runtime)?;
        let ctx = Context::new();
        let channels = channels
            .iter()
            .map(|c| {
                ctx.channel_builder(c.topic.clone())
                    .message_encoding(c.message_encoding)
                    .schema(c.schema.clone())
                    .metadata(c.metadata.clone())
                    .build_raw()
                    .map_err(|e| LiveError::Channel { topic: c.topic.clone(), message: e.to_string() })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let server = ctx
            .websocket_server()
            .name(SERVER_NAME)
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(CLIENT_BACKLOG)
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|e| LiveError::Bind { addr, message: e.to_string() })?;
        let thinned = channels.iter().map(|c| c.topic() != SceneTopic::Events.topic()).collect();
        Ok(Self { _ctx: ctx, last_sent: vec![None; channels.len()], thinned, channels, server: Some(server), time_step_s, runtime: Some(runtime) })
    }

    /// The port served on (the one asked for, or the one the system chose for port 0).
    pub fn port(&self) -> u16 {
        self.server.as_ref().map(|s| s.port()).unwrap_or(0)
    }

    /// Queues one message for every client subscribed to its channel, unless the channel sent
    /// one too recently (see [`LIVE_RATE_HZ`]); never waits.
    pub fn log(&mut self, m: &SceneMessage) {
        let Some(ch) = self.channels.get(m.channel) else { return };
        if self.thinned[m.channel] {
            let now = Instant::now();
            let last = &mut self.last_sent;
            if last[m.channel].is_some_and(|t| now.duration_since(t).as_secs_f64() < 0.8 / LIVE_RATE_HZ) {
                return;
            }
            last[m.channel] = Some(now);
        }
        ch.log_with_meta(&m.data, PartialMetadata::with_log_time(tick_time_ns(m.tick, self.time_step_s)));
    }

    /// Stops serving: clients are disconnected.
    pub fn stop(mut self) {
        if let (Some(server), Some(rt)) = (self.server.take(), self.runtime.take()) {
            let shutdown = server.stop();
            rt.block_on(shutdown.wait());
            rt.shutdown_background();
        }
    }
}
