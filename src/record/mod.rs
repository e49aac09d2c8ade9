//! Episode logs in MCAP, read back, re-checked and drawn; and the live view in Foxglove.
//!
//! One MCAP file per episode, zstd-chunked, with four topics (see [`Topic`]): `/scene`
//! (`foxglove.SceneUpdate`, Foxglove's own protobuf schema from the SDK, so the Foxglove app
//! shows a run with no custom code), and our JSON topics with JSON Schemas: `/state` every step,
//! `/decision` every agent at every decision round, `/episode` at the start (parameters and
//! scene) and the end (totals). Log times are simulated time.
//!
//! - writing: [`Recorder`] (built once by [`EpisodeEncoder`], sent to a [`McapSink`] file
//!   and/or a [`LiveFeed`] of a [`LiveServer`]);
//! - reading: [`EpisodeLog::read`] (and [`read_messages`] for any MCAP file), [`check()`] for the
//!   re-check of the totals, [`timeline()`] and [`Replay`] for what `rally replay` prints;
//! - drawing: [`render_gif`], [`render_frames`], [`plot_rewards`]; learning curves
//!   ([`plot_curves`]); experiment figures ([`draw_boxplot`], [`draw_curves`]).
//!
//! Rank 6: uses `env` (and `world`, `math`). The only module that names the mcap, foxglove,
//! plotters, gif and png crates.

mod check;
mod config;
mod curves;
mod encode;
mod error;
mod live;
mod figures;
mod messages;
mod plot;
mod raster;
mod reader;
mod recorder;
mod render;
mod report;
mod scene;
mod schemas;
mod state_json;
mod timeline;
mod writer;

pub use check::{Check, Mismatch, Recomputed, check, recompute};
pub use config::RecordConfig;
pub use curves::{Curve, plot_curves};
pub use encode::{AgentDecision, EpisodeEncoder, EpisodeMeta, EpisodeTotals, sim_nanos};
pub use error::{ReadError, RecordError};
pub use figures::{BoxSeries, CurvePoint, CurveSeries, draw_boxplot, draw_curves};
pub use live::{DEFAULT_LIVE_ADDR, LiveFeed, LiveServer};
pub use messages::{
    AgentState, BodyState, DecisionMessage, EpisodeEnd, EpisodeMessage, EpisodeStart, KINEMATIC_DECIMALS,
    LOG_FORMAT, LlmCall, ObstacleRecord, PromptMessage, StateMessage, StepEvents, StepReward, TargetState,
    Xy, round_kinematic,
};
pub use plot::plot_rewards;
pub use reader::{ChannelInfo, EpisodeLog, LoggedMessage, RawLog, Stop, read_messages};
pub use recorder::Recorder;
pub use render::{FrameOptions, SIZE_RANGE, check_size, render_env, render_frames, render_gif};
pub use report::{Replay, TopicCount, Truncation};
pub use scene::{FRAME, dynamic_entities, role_rgb, scene_update, static_entities, urgency_rgb};
pub use schemas::{DECISION_SCHEMA, EPISODE_SCHEMA, LINK_SCHEMA, STATE_SCHEMA, Topic};
pub use timeline::{Move, Round, Window, render_timeline, timeline};
pub use writer::{ClosedLog, Finisher, LIBRARY, McapSink, partial_path};

/// Decodes a `/scene` payload into Foxglove's `SceneUpdate` (for checks and tools).
pub fn decode_scene(data: &[u8]) -> Result<foxglove::messages::SceneUpdate, String> {
    use foxglove::Decode;
    foxglove::messages::SceneUpdate::decode(data).map_err(|e| e.to_string())
}
