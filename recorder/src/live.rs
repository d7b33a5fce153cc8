//! The live scene: the scene channels served over the Foxglove WebSocket protocol (v1) while the
//! run goes, for Foxglove or Lichtblick to connect to (`ws://ADDR`). The recorder's writer thread
//! logs each scene message here after writing it to the file: the server queues it per client
//! (at most [`CLIENT_BACKLOG`] messages, the oldest dropped first) and sends it from its own
//! thread, so a slow, stalled or absent viewer never holds the recorder, let alone the run.

use crate::recording::tick_time_ns;
use crate::scene::{SceneChannel, SceneMessage};
use foxglove::{Context, PartialMetadata, RawChannel, WebSocketServerHandle};
use std::net::SocketAddr;
use std::sync::Arc;

/// The address `resmon run --foxglove` serves on when given none: Foxglove's default.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Messages queued per client before the oldest are dropped: a few seconds of the paper's run.
pub const CLIENT_BACKLOG: usize = 4096;
/// The server's name, shown by the viewer.
pub const SERVER_NAME: &str = "resmon";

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
        Ok(Self { _ctx: ctx, channels, server: Some(server), time_step_s, runtime: Some(runtime) })
    }

    /// The port served on (the one asked for, or the one the system chose for port 0).
    pub fn port(&self) -> u16 {
        self.server.as_ref().map(|s| s.port()).unwrap_or(0)
    }

    /// Queues one message for every client subscribed to its channel; never waits.
    pub fn log(&self, m: &SceneMessage) {
        if let Some(ch) = self.channels.get(m.channel) {
            ch.log_with_meta(&m.data, PartialMetadata::with_log_time(tick_time_ns(m.tick, self.time_step_s)));
        }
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
