//! Reading a log back: [`read_messages`] gives every message with its channel and schema, as
//! far as the file can be read; [`EpisodeLog::read`] decodes our topics into typed messages.
//!
//! Nothing here panics on bad input: an empty file, a file that is not MCAP, an MCAP file from
//! another program, or a malformed message is a [`ReadError`] naming the file; a truncated rally
//! file (a run killed mid-episode, a copy cut short) reads up to its last complete chunk and says
//! where it stops.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mcap::read::Options;
use mcap::sans_io::{LinearReaderOptions, MessageReadEvent, MessageReader};
use serde::Serialize;

use super::error::ReadError;
use super::messages::{DecisionMessage, EpisodeEnd, EpisodeMessage, EpisodeStart, StateMessage};
use super::schemas::Topic;

/// The smallest bound on a record's length (bytes): the file's size is the bound for larger
/// files, since a record inside a chunk can be larger than the file only if it compresses well,
/// and no message of ours comes near this.
const MIN_RECORD_LIMIT: usize = 16 << 20;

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
    /// Offset of the top-level record (a chunk, usually) the reader stopped in, or of the one
    /// cut short at the end of the file, from the framing.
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
    // Driven by hand so that every record length is bounded: a corrupt length inside a chunk
    // must not make the reader allocate what it says (mcap's `MessageStream` sets no bound on
    // records inside chunks). Chunk CRCs are checked before a chunk's records are yielded, so a
    // damaged chunk ends the reading instead of yielding garbage.
    let options = LinearReaderOptions::default()
        .with_skip_end_magic(true)
        .with_validate_chunk_crcs(true)
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(buf.len().max(MIN_RECORD_LIMIT));
    let mut reader = MessageReader::new_with_options(options);
    let mut rest = buf;
    while let Some(event) = reader.next_event() {
        match event {
            Ok(MessageReadEvent::ReadRequest(need)) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            Ok(MessageReadEvent::Message(m)) => {
                let topic = m.channel.topic.clone();
                let info = log.channels.entry(topic.clone()).or_insert_with(|| ChannelInfo {
                    topic: topic.clone(),
                    message_encoding: m.channel.message_encoding.clone(),
                    schema_name: m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                    schema_encoding: m
                        .channel
                        .schema
                        .as_ref()
                        .map(|s| s.encoding.clone())
                        .unwrap_or_default(),
                    schema_data: m.channel.schema.as_ref().map(|s| s.data.to_vec()).unwrap_or_default(),
                    messages: 0,
                });
                info.messages += 1;
                log.messages.push(LoggedMessage { topic, log_time: m.log_time, data: m.data.into_owned() });
            }
            Err(e) => {
                let fed = buf.len() - rest.len();
                log.stop = Some(Stop {
                    offset: record_at(buf, fed),
                    reason: crate::check::one_line(&e.to_string()),
                });
                break;
            }
        }
    }
    if log.stop.is_none() && mcap::read::footer(buf).is_err() {
        // With the end magic ignored, a file cut right after its data end record still reads.
        log.stop = Some(Stop {
            offset: record_at(buf, buf.len()),
            reason: "the file ends before its summary and footer".into(),
        });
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

/// The start of the top-level record that holds the last of the first `fed` bytes (the record
/// the reader was in when it stopped), or of the first record that runs past the end of `buf`,
/// from the framing alone (opcode byte, little-endian u64 length, body).
fn record_at(buf: &[u8], fed: usize) -> Option<u64> {
    // At the end of the file, a record that ends exactly there is complete: look past it.
    let limit = if fed >= buf.len() { fed as u64 + 1 } else { fed as u64 };
    let mut at = mcap::MAGIC.len();
    loop {
        let Some(head) = buf.get(at..at + 9) else {
            return (at <= buf.len()).then_some(at as u64);
        };
        let mut len = [0u8; 8];
        len.copy_from_slice(&head[1..9]);
        match (at as u64 + 9).checked_add(u64::from_le_bytes(len)) {
            Some(next) if next <= buf.len() as u64 && next < limit => at = next as usize,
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
        let is_ours = raw
            .channels
            .get(Topic::Episode.name())
            .is_some_and(|c| c.schema_name == Topic::Episode.schema_name());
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
                format!(
                    "written by {writer}, no {} channel; its topics: {}",
                    Topic::Episode.name(),
                    topics.join(", ")
                )
            };
            return Err(ReadError::Foreign { path: path.to_path_buf(), found });
        }
        let mut start = None;
        let mut end = None;
        let mut states = Vec::new();
        let mut decisions = Vec::new();
        let mut scenes = 0;
        let mut counts = [0usize; 5];
        for m in &raw.messages {
            let Some(topic) = Topic::from_name(&m.topic) else { continue };
            let index = counts[topic as usize];
            counts[topic as usize] += 1;
            let bad = |e: serde_json::Error| ReadError::malformed(path, topic.name(), index, e);
            match topic {
                Topic::Scene => scenes += 1,
                Topic::Link => {}
                Topic::State => states.push(serde_json::from_slice::<StateMessage>(&m.data).map_err(bad)?),
                Topic::Decision => {
                    decisions.push(serde_json::from_slice::<DecisionMessage>(&m.data).map_err(bad)?)
                }
                Topic::Episode => match serde_json::from_slice::<EpisodeMessage>(&m.data).map_err(bad)? {
                    EpisodeMessage::Start(s) if start.is_none() => start = Some(s),
                    EpisodeMessage::End(e) if start.is_some() && end.is_none() => end = Some(e),
                    _ => {
                        return Err(ReadError::malformed(
                            path,
                            topic.name(),
                            index,
                            "an /episode message out of order (start first, end last, one each)",
                        ));
                    }
                },
            }
        }
        let Some(start) = start else {
            let reason = raw
                .stop
                .as_ref()
                .map_or("the /episode start message is missing".to_string(), |s| s.reason.clone());
            return Err(ReadError::TooShort { path: path.to_path_buf(), size: raw.size, reason });
        };
        for (k, s) in states.iter().enumerate() {
            if s.step != k + 1 || s.agents.len() != start.agents {
                let why = format!(
                    "expected step {} with {} agents, found step {} with {}",
                    k + 1,
                    start.agents,
                    s.step,
                    s.agents.len()
                );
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Magic, then records of `(opcode, body length)`.
    fn framed(records: &[(u8, usize)]) -> Vec<u8> {
        let mut buf = mcap::MAGIC.to_vec();
        for &(op, len) in records {
            buf.push(op);
            buf.extend_from_slice(&(len as u64).to_le_bytes());
            buf.extend(std::iter::repeat_n(0u8, len));
        }
        buf
    }

    #[test]
    fn the_record_at_a_position_comes_from_the_framing() {
        let buf = framed(&[(1, 10), (6, 100), (6, 50)]);
        // Records start at 8, 27 and 136; the file ends at 195.
        assert_eq!(record_at(&buf, 30), Some(27), "inside the second record");
        assert_eq!(record_at(&buf, 136), Some(27), "fed exactly to its end: the reader was in it");
        assert_eq!(record_at(&buf, 140), Some(136));
        assert_eq!(record_at(&buf, buf.len()), Some(195), "a clean end: the next record is missing");
        assert_eq!(record_at(&buf[..150], 150), Some(136), "cut inside the third record");
        let mut huge = framed(&[(1, 10)]);
        huge.push(6);
        huge.extend_from_slice(&u64::MAX.to_le_bytes());
        assert_eq!(record_at(&huge, huge.len()), Some(27), "an absurd length does not overflow");
    }

    #[test]
    fn empty_and_foreign_bytes_are_told_apart() {
        let p = Path::new("x.mcap");
        assert!(matches!(read_messages(p, b""), Err(ReadError::Empty { .. })));
        assert!(matches!(read_messages(p, b"PK\x03\x04 zip"), Err(ReadError::NotMcap { .. })));
        let cut = read_messages(p, &mcap::MAGIC[..3]).unwrap();
        assert!(cut.stop.is_some() && cut.messages.is_empty());
    }
}
