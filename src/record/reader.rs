//! Reading a log back: [`read_messages`] gives every message with its channel and schema, as
//! far as the file can be read; [`EpisodeLog::read`] decodes our topics into typed messages.
//!
//! Nothing here panics on bad input: an empty file, a file that is not MCAP, an MCAP file from
//! another program, or a malformed message is a [`ReadError`] naming the file; a truncated rally
//! file (a run killed mid-episode, a copy cut short) reads up to its last complete chunk and says
//! where it stops.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::MessageStream;
use mcap::read::Options;
use serde::Serialize;

use super::error::ReadError;
use super::messages::{DecisionMessage, EpisodeEnd, EpisodeMessage, EpisodeStart, StateMessage};
use super::schemas::Topic;

/// One message as the file holds it.
#[derive(Clone, Debug, PartialEq)]
pub struct LoggedMessage {
    /// Its topic.
    pub topic: String,
    /// Log time, in ns.
    pub log_time: u64,
    /// The payload.
    pub data: Vec<u8>,
}

/// A channel of the file, with its schema and how many of its messages could be read.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChannelInfo {
    /// Topic name.
    pub topic: String,
    /// Message encoding, e.g. `json`.
    pub message_encoding: String,
    /// Schema name, e.g. `foxglove.SceneUpdate` (empty without a schema).
    pub schema_name: String,
    /// Schema encoding, e.g. `protobuf` (empty without a schema).
    pub schema_encoding: String,
    /// The schema itself.
    #[serde(skip)]
    pub schema_data: Vec<u8>,
    /// Messages read.
    pub messages: usize,
}

/// Where and why reading stopped before the end of a file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Stop {
    /// Offset of the first byte that could not be read (the start of the record cut short), when
    /// the framing says so.
    pub offset: Option<u64>,
    /// What the reader said.
    pub reason: String,
}

/// Everything readable from an MCAP file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RawLog {
    /// File size, in bytes.
    pub size: u64,
    /// Channels by topic.
    pub channels: BTreeMap<String, ChannelInfo>,
    /// Messages in file order.
    pub messages: Vec<LoggedMessage>,
    /// Set when the file could not be read to its end.
    pub stop: Option<Stop>,
    /// The library named in the file's header, e.g. `rally 0.1.0`.
    pub library: Option<String>,
}

/// Reads every message of the MCAP bytes `buf` (from `path`, for errors) as far as they go.
///
/// Fails only when `buf` is empty or is not MCAP at all; damage further in ends the reading and
/// is reported in [`RawLog::stop`].
pub fn read_messages(path: &Path, buf: &[u8]) -> Result<RawLog, ReadError> {
    if buf.is_empty() {
        return Err(ReadError::Empty { path: path.to_path_buf() });
    }
    let magic = mcap::MAGIC;
    let n = buf.len().min(magic.len());
    if buf[..n] != magic[..n] {
        return Err(ReadError::NotMcap { path: path.to_path_buf() });
    }
    let mut log = RawLog { size: buf.len() as u64, ..RawLog::default() };
    if buf.len() < magic.len() {
        log.stop = Some(Stop { offset: Some(0), reason: "the file ends inside the MCAP magic".into() });
        return Ok(log);
    }
    log.library = header_library(buf);
    // Chunk CRCs are checked, so a damaged chunk ends the reading instead of yielding garbage.
    let stream = match MessageStream::new_with_options(buf, Options::IgnoreEndMagic | Options::ValidateChunkCrcs) {
        Ok(s) => s,
        Err(e) => {
            log.stop = Some(Stop { offset: Some(0), reason: super::one_line(&e.to_string()) });
            return Ok(log);
        }
    };
    for item in stream {
        match item {
            Ok(m) => {
                let topic = m.channel.topic.clone();
                let info = log.channels.entry(topic.clone()).or_insert_with(|| ChannelInfo {
                    topic: topic.clone(),
                    message_encoding: m.channel.message_encoding.clone(),
                    schema_name: m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                    schema_encoding: m.channel.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
                    schema_data: m.channel.schema.as_ref().map(|s| s.data.to_vec()).unwrap_or_default(),
                    messages: 0,
                });
                info.messages += 1;
                log.messages.push(LoggedMessage { topic, log_time: m.log_time, data: m.data.into_owned() });
            }
            Err(e) => {
                log.stop = Some(Stop { offset: cut_offset(buf), reason: super::one_line(&e.to_string()) });
                break;
            }
        }
    }
    if log.stop.is_none() && !buf.ends_with(magic) {
        // With the end magic ignored, a file cut right after its data end record still reads.
        log.stop = Some(Stop { offset: cut_offset(buf), reason: "the file ends before its summary and footer".into() });
    }
    Ok(log)
}

/// The library string of the file's header record, if it can be read.
fn header_library(buf: &[u8]) -> Option<String> {
    let mut records = mcap::read::LinearReader::new_with_options(buf, Options::IgnoreEndMagic.into()).ok()?;
    match records.next()? {
        Ok(mcap::records::Record::Header(h)) => Some(h.library),
        _ => None,
    }
}

/// The offset of the first top-level record that runs past the end of `buf`, from the framing
/// alone (opcode byte, little-endian u64 length, body).
fn cut_offset(buf: &[u8]) -> Option<u64> {
    let mut at = mcap::MAGIC.len();
    loop {
        let Some(head) = buf.get(at..at + 9) else {
            return (at < buf.len()).then_some(at as u64);
        };
        let mut len = [0u8; 8];
        len.copy_from_slice(&head[1..9]);
        let next = (at as u64 + 9).checked_add(u64::from_le_bytes(len));
        match next {
            Some(next) if next <= buf.len() as u64 => at = next as usize,
            _ => return Some(at as u64),
        }
    }
}

/// A rally episode log, decoded.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeLog {
    /// The file.
    pub path: PathBuf,
    /// Its size, in bytes.
    pub size: u64,
    /// The channels and how many messages each had.
    pub channels: Vec<ChannelInfo>,
    /// The `/episode` start message.
    pub start: EpisodeStart,
    /// Every `/state` message read, in step order.
    pub states: Vec<StateMessage>,
    /// Every `/decision` message read.
    pub decisions: Vec<DecisionMessage>,
    /// `/scene` updates read.
    pub scenes: usize,
    /// The `/episode` end message, if the episode finished.
    pub end: Option<Box<EpisodeEnd>>,
    /// Set when the file could not be read to its end.
    pub stop: Option<Stop>,
}

impl EpisodeLog {
    /// Reads and decodes the log at `path`.
    pub fn read(path: &Path) -> Result<Self, ReadError> {
        let buf = std::fs::read(path).map_err(|error| ReadError::Io { path: path.to_path_buf(), error })?;
        Self::from_bytes(path, &buf)
    }

    /// Decodes the log bytes `buf` (read from `path`).
    pub fn from_bytes(path: &Path, buf: &[u8]) -> Result<Self, ReadError> {
        let raw = read_messages(path, buf)?;
        Self::from_raw(path, raw)
    }

    /// Decodes our topics of `raw`.
    pub fn from_raw(path: &Path, raw: RawLog) -> Result<Self, ReadError> {
        let is_ours =
            raw.channels.get(Topic::Episode.name()).is_some_and(|c| c.schema_name == Topic::Episode.schema_name());
        if !is_ours {
            let writer = raw.library.as_deref();
            let by_other = writer.is_some_and(|l| !l.starts_with("rally"));
            // A file cut before its first chunk ended holds no channel yet: if its header is
            // not another program's, it is a log cut short.
            if let (Some(stop), false) = (&raw.stop, by_other) {
                let reason = stop.reason.clone();
                return Err(ReadError::TooShort { path: path.to_path_buf(), size: raw.size, reason });
            }
            let writer = writer.filter(|l| !l.is_empty()).unwrap_or("an unnamed library");
            let topics: Vec<&str> = raw.channels.keys().map(String::as_str).take(6).collect();
            let found = if topics.is_empty() {
                format!("written by {writer}, no messages")
            } else {
                format!("written by {writer}, no {} channel; its topics: {}", Topic::Episode.name(), topics.join(", "))
            };
            return Err(ReadError::Foreign { path: path.to_path_buf(), found });
        }
        let mut start = None;
        let mut end = None;
        let mut states = Vec::new();
        let mut decisions = Vec::new();
        let mut scenes = 0;
        let mut counts = [0usize; 4];
        for m in &raw.messages {
            let Some(topic) = Topic::from_name(&m.topic) else { continue };
            let index = counts[topic as usize];
            counts[topic as usize] += 1;
            let bad = |e: serde_json::Error| ReadError::malformed(path, topic.name(), index, e);
            match topic {
                Topic::Scene => scenes += 1,
                Topic::State => states.push(serde_json::from_slice::<StateMessage>(&m.data).map_err(bad)?),
                Topic::Decision => decisions.push(serde_json::from_slice::<DecisionMessage>(&m.data).map_err(bad)?),
                Topic::Episode => match serde_json::from_slice::<EpisodeMessage>(&m.data).map_err(bad)? {
                    EpisodeMessage::Start(s) if start.is_none() => start = Some(s),
                    EpisodeMessage::End(e) if start.is_some() && end.is_none() => end = Some(e),
                    _ => return Err(ReadError::malformed(path, topic.name(), index, "an /episode message out of order (start first, end last, one each)")),
                },
            }
        }
        let Some(start) = start else {
            let reason = raw.stop.as_ref().map_or("the /episode start message is missing".to_string(), |s| s.reason.clone());
            return Err(ReadError::TooShort { path: path.to_path_buf(), size: raw.size, reason });
        };
        for (k, s) in states.iter().enumerate() {
            if s.step != k + 1 || s.agents.len() != start.agents {
                let why = format!("expected step {} with {} agents, found step {} with {}", k + 1, start.agents, s.step, s.agents.len());
                return Err(ReadError::malformed(path, Topic::State.name(), k, why));
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            size: raw.size,
            channels: raw.channels.into_values().collect(),
            start: *start,
            states,
            decisions,
            scenes,
            end,
            stop: raw.stop,
        })
    }

    /// Whether the episode was read to its end (the `/episode` end message is there).
    pub fn is_complete(&self) -> bool {
        self.end.is_some()
    }

    /// The channel of `topic`, if the file has it.
    pub fn channel(&self, topic: &str) -> Option<&ChannelInfo> {
        self.channels.iter().find(|c| c.topic == topic)
    }
}
