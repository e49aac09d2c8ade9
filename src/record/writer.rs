//! [`McapSink`]: one episode's MCAP file, zstd-chunked, written as `NAME.mcap.partial` and
//! renamed to `NAME.mcap` once finished.
//!
//! A finished log is fsynced before its rename only with `record.fsync`: the rename alone keeps
//! the finished logs of a killed run whole, and the fsync costs a good part of an episode.
//!
//! The file holds no wall-clock time (log times are simulated time, the header names only the
//! library), and zstd runs single-threaded, so the same episode gives byte-identical files on
//! every machine. Chunks go straight to the file as they fill, so a run killed mid-episode
//! leaves a `.partial` file that reads up to its last complete chunk.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::thread;

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};

use super::config::RecordConfig;
use super::error::RecordError;
use super::schemas::Topic;

/// The library string in every file's header.
pub const LIBRARY: &str = concat!("rally ", env!("CARGO_PKG_VERSION"));

/// The MCAP profile of our files (none of the registered ones fits).
pub const PROFILE: &str = "";

/// `NAME.mcap.partial` for `NAME.mcap`: where a log is written until it is finished.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".partial");
    path.with_file_name(name)
}

/// Registers `topic`'s schema and channel; returns the channel id.
fn add_channel<W: std::io::Write + std::io::Seek>(
    writer: &mut Writer<W>,
    topic: Topic,
) -> mcap::McapResult<u16> {
    let schema = writer.add_schema(topic.schema_name(), topic.schema_encoding(), &topic.schema_data())?;
    writer.add_channel(schema, topic.name(), topic.message_encoding(), &Default::default())
}

/// An episode log being written.
pub struct McapSink {
    path: PathBuf,
    partial: PathBuf,
    fsync: bool,
    writer: Option<Writer<BufWriter<File>>>,
    /// Channel ids by [`slot`]; `/sitl/link` (slot 4) is added when first written.
    channels: [Option<u16>; 5],
    sequence: [u32; 5],
    messages: u64,
}

impl std::fmt::Debug for McapSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapSink").field("path", &self.path).field("messages", &self.messages).finish()
    }
}

fn slot(topic: Topic) -> usize {
    match topic {
        Topic::Episode => 0,
        Topic::Scene => 1,
        Topic::State => 2,
        Topic::Decision => 3,
        Topic::Link => 4,
    }
}

impl McapSink {
    /// Creates `path`'s `.partial` file and registers the four topics with their schemas.
    pub fn create(path: &Path, cfg: &RecordConfig) -> Result<Self, RecordError> {
        let partial = partial_path(path);
        let io = |error| RecordError::Io { path: partial.clone(), error };
        let file = File::create(&partial).map_err(io)?;
        let opts = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .compression_level(cfg.zstd_level)
            // One thread, so the bytes do not depend on the machine's core count.
            .compression_threads(0)
            .chunk_size(Some(cfg.chunk_kib * 1024))
            .profile(PROFILE)
            .library(LIBRARY);
        let mcap_err = |error| RecordError::Mcap { path: partial.clone(), error };
        let mut writer = opts.create(BufWriter::with_capacity(64 * 1024, file)).map_err(mcap_err)?;
        let mut channels = [None; 5];
        for topic in Topic::ALL {
            channels[slot(topic)] = Some(add_channel(&mut writer, topic).map_err(mcap_err)?);
        }
        Ok(Self {
            path: path.to_path_buf(),
            partial,
            fsync: cfg.fsync,
            writer: Some(writer),
            channels,
            sequence: [0; 5],
            messages: 0,
        })
    }

    /// The finished file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The path written to until [`McapSink::finish`].
    pub fn partial(&self) -> &Path {
        &self.partial
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Writes one message of `topic` at simulated time `log_time` (ns).
    pub fn write(&mut self, topic: Topic, log_time: u64, data: &[u8]) -> Result<(), RecordError> {
        let Some(writer) = self.writer.as_mut() else {
            return Err(RecordError::Io {
                path: self.partial.clone(),
                error: std::io::Error::other("already finished"),
            });
        };
        let k = slot(topic);
        let mcap_err = |error| RecordError::Mcap { path: self.partial.clone(), error };
        let channel_id = match self.channels[k] {
            Some(id) => id,
            None => {
                let id = add_channel(writer, topic).map_err(mcap_err)?;
                self.channels[k] = Some(id);
                id
            }
        };
        let header =
            MessageHeader { channel_id, sequence: self.sequence[k], log_time, publish_time: log_time };
        self.sequence[k] = self.sequence[k].wrapping_add(1);
        self.messages += 1;
        writer
            .write_to_known_channel(&header, data)
            .map_err(|error| RecordError::Mcap { path: self.partial.clone(), error })
    }

    /// Writes the summary and footer, fsyncs (with `record.fsync`), and renames the `.partial`
    /// file to its final name.
    pub fn finish(self) -> Result<PathBuf, RecordError> {
        self.close()?.commit()
    }

    /// Writes the summary and footer and flushes them to the OS; [`ClosedLog::commit`] (or a
    /// [`Finisher`]) then makes the file durable and gives it its final name.
    pub fn close(mut self) -> Result<ClosedLog, RecordError> {
        let partial = self.partial.clone();
        let io = |error| RecordError::Io { path: partial.clone(), error };
        let Some(mut writer) = self.writer.take() else {
            return Err(io(std::io::Error::other("already finished")));
        };
        writer.finish().map_err(|error| RecordError::Mcap { path: partial.clone(), error })?;
        let mut buffered = writer.into_inner();
        buffered.flush().map_err(io)?;
        let file = buffered.into_inner().map_err(|e| io(e.into_error()))?;
        Ok(ClosedLog { file, partial: self.partial.clone(), path: self.path.clone(), fsync: self.fsync })
    }
}

/// A log whose content is complete, still under its `.partial` name.
#[derive(Debug)]
pub struct ClosedLog {
    file: File,
    partial: PathBuf,
    path: PathBuf,
    fsync: bool,
}

impl ClosedLog {
    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Renames the file to its final name; with `record.fsync`, fsyncs it first and the
    /// directory after (best effort).
    pub fn commit(self) -> Result<PathBuf, RecordError> {
        if self.fsync {
            self.file.sync_all().map_err(|error| RecordError::Io { path: self.partial.clone(), error })?;
        }
        drop(self.file);
        fs::rename(&self.partial, &self.path)
            .map_err(|error| RecordError::Io { path: self.path.clone(), error })?;
        if self.fsync
            && let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty())
            && let Ok(d) = File::open(dir)
        {
            // Makes the rename survive a crash where directories can be fsynced.
            let _ = d.sync_all();
        }
        Ok(self.path)
    }
}

/// Commits closed logs on a background thread, so the simulation does not wait for the disk:
/// with `record.fsync` a commit costs milliseconds, a good fraction of an episode.
/// [`Finisher::wait`] returns once every log handed over is committed.
#[derive(Debug)]
pub struct Finisher {
    tx: mpsc::Sender<ClosedLog>,
    worker: thread::JoinHandle<Vec<RecordError>>,
}

impl Finisher {
    /// Starts the background thread.
    pub fn start() -> Result<Self, RecordError> {
        let (tx, rx) = mpsc::channel::<ClosedLog>();
        let worker = thread::Builder::new()
            .name("rally-log-commit".into())
            .spawn(move || rx.into_iter().filter_map(|log| log.commit().err()).collect())
            .map_err(|error| RecordError::Io { path: PathBuf::from("<log commit thread>"), error })?;
        Ok(Self { tx, worker })
    }

    /// Hands `log` over; returns its final path (valid once [`Finisher::wait`] returned).
    pub fn submit(&self, log: ClosedLog) -> Result<PathBuf, RecordError> {
        let path = log.path.clone();
        match self.tx.send(log) {
            Ok(()) => Ok(path),
            // The thread is gone (it cannot panic short of a bug): commit here instead.
            Err(mpsc::SendError(log)) => log.commit(),
        }
    }

    /// Waits until every log handed over is committed; the first error, if any.
    pub fn wait(self) -> Result<(), RecordError> {
        drop(self.tx);
        let errors = self.worker.join().unwrap_or_default();
        errors.into_iter().next().map_or(Ok(()), Err)
    }
}
