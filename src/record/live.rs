//! The live view: the same `/scene` and `/state` messages a log holds, streamed to the Foxglove
//! app while episodes run, through the Foxglove SDK's WebSocket server (bound to 127.0.0.1 by
//! default; open Foxglove, "Open connection", `ws://127.0.0.1:8765`).
//!
//! Episodes stream one after another on one timeline: episode k's simulated time is offset by
//! the episodes before it, so the app never sees time jump backwards. A feed paces itself to
//! `speed` times real time (0 = as fast as the simulation runs); the pacing uses the wall clock,
//! which is never written anywhere.

use std::sync::Arc;
use std::time::{Duration, Instant};

use foxglove::{
    ChannelBuilder, Context, PartialMetadata, RawChannel, WebSocketServer, WebSocketServerHandle,
};

use super::error::RecordError;
use super::schemas::Topic;

/// Where the live view listens by default.
pub const DEFAULT_LIVE_ADDR: &str = "127.0.0.1:8765";

/// A running WebSocket server with the `/scene` and `/state` channels.
pub struct LiveServer {
    handle: Option<WebSocketServerHandle>,
    host: String,
    scene: Arc<RawChannel>,
    state: Arc<RawChannel>,
    _context: Arc<Context>,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer").field("url", &self.url()).finish()
    }
}

fn channel(ctx: &Arc<Context>, topic: Topic) -> Result<Arc<RawChannel>, String> {
    ChannelBuilder::new(topic.name())
        .context(ctx)
        .message_encoding(topic.message_encoding())
        .schema(topic.foxglove_schema())
        .build_raw()
        .map_err(|e| e.to_string())
}

impl LiveServer {
    /// Starts the server on `host:port` (port 0 picks a free one).
    ///
    /// Must not be called from inside an async runtime (the SDK starts its own).
    pub fn start(host: &str, port: u16) -> Result<Self, RecordError> {
        let fail = |reason: String| RecordError::Live { addr: format!("{host}:{port}"), reason };
        let ctx = Context::new();
        let scene = channel(&ctx, Topic::Scene).map_err(fail)?;
        let state = channel(&ctx, Topic::State).map_err(fail)?;
        let handle = WebSocketServer::new()
            .name("rally")
            .bind(host, port)
            .context(&ctx)
            .start_blocking()
            .map_err(|e| fail(crate::check::one_line(&e.to_string())))?;
        Ok(Self { handle: Some(handle), host: host.to_string(), scene, state, _context: ctx })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.handle.as_ref().map_or(0, WebSocketServerHandle::port)
    }

    /// The URL to open in Foxglove, e.g. `ws://127.0.0.1:8765`.
    pub fn url(&self) -> String {
        let host = if self.host.contains(':') { format!("[{}]", self.host) } else { self.host.clone() };
        format!("ws://{host}:{}", self.port())
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.handle.as_ref().map_or(0, WebSocketServerHandle::client_count)
    }

    /// A feed for one episode whose simulated time starts at `offset` ns on the live timeline,
    /// paced at `speed` times real time (0 = unpaced).
    pub fn feed(&self, offset: u64, speed: f64) -> LiveFeed {
        LiveFeed {
            scene: self.scene.clone(),
            state: self.state.clone(),
            offset,
            speed: if speed.is_finite() && speed > 0.0 { speed } else { 0.0 },
            started: None,
        }
    }

    /// Stops the server and waits until it has shut down.
    pub fn stop(mut self) {
        if let Some(h) = self.handle.take() {
            h.stop().wait_blocking();
        }
    }
}

/// One episode's stream into a [`LiveServer`].
#[derive(Debug)]
pub struct LiveFeed {
    scene: Arc<RawChannel>,
    state: Arc<RawChannel>,
    offset: u64,
    speed: f64,
    started: Option<Instant>,
}

impl LiveFeed {
    /// Publishes a message of `topic` at simulated time `log_time` (ns, from the episode's
    /// start); topics other than `/scene` and `/state` are not streamed. A `/state` message
    /// first waits until its time has come at the feed's speed.
    pub fn publish(&mut self, topic: Topic, log_time: u64, data: &[u8]) {
        let meta = PartialMetadata { log_time: Some(self.offset.saturating_add(log_time)) };
        match topic {
            Topic::Scene => self.scene.log_with_meta(data, meta),
            Topic::State => {
                self.pace(log_time);
                self.state.log_with_meta(data, meta);
            }
            Topic::Decision | Topic::Episode | Topic::Link => {}
        }
    }

    fn pace(&mut self, log_time: u64) {
        if self.speed <= 0.0 {
            return;
        }
        let started = *self.started.get_or_insert_with(Instant::now);
        let due = started + Duration::from_secs_f64(log_time as f64 * 1e-9 / self.speed);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}
