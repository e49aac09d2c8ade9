//! Errors of recording ([`RecordError`]) and of reading a log back ([`ReadError`]); every
//! message is one line and names the file. The underlying error is part of the message, not a
//! `source`, so `{err:#}` does not print it twice.

use std::io;
use std::path::PathBuf;

use thiserror::Error;

/// Writing a log failed.
#[derive(Debug, Error)]
pub enum RecordError {
    /// The file could not be created, written or renamed.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        error: io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: cannot write MCAP: {error}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What the writer said.
        error: mcap::McapError,
    },
    /// A message could not be serialised (a non-finite number, in practice).
    #[error("cannot serialise a message: {0}")]
    Json(#[from] serde_json::Error),
    /// A scene update could not be encoded.
    #[error("cannot encode a scene update: {0}")]
    Protobuf(String),
    /// The live view could not start.
    #[error("cannot start the live view on {addr}: {reason}")]
    Live {
        /// The address asked for.
        addr: String,
        /// Why.
        reason: String,
    },
    /// Rendering failed.
    #[error("{path}: cannot render: {reason}")]
    Render {
        /// The output file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Drawing a live environment's frame failed.
    #[error("cannot render the frame: {0}")]
    Frame(String),
}

/// Reading a log failed; each variant names the file.
#[derive(Debug, Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("{path}: cannot read: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        error: io::Error,
    },
    /// The file is empty.
    #[error("{path}: empty file (0 bytes), not an MCAP episode log")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The file does not start with the MCAP magic.
    #[error("{path}: not an MCAP file (it does not start with the MCAP magic bytes)")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// The file is MCAP but was not written by rally.
    #[error("{path}: an MCAP file, but not a rally episode log ({found})")]
    Foreign {
        /// The file.
        path: PathBuf,
        /// What it holds instead.
        found: String,
    },
    /// The file ends before anything of the episode could be read.
    #[error("{path}: truncated at {size} bytes before the episode's first message ({reason})")]
    TooShort {
        /// The file.
        path: PathBuf,
        /// Its size.
        size: u64,
        /// What the reader said.
        reason: String,
    },
    /// A message of one of our topics does not decode.
    #[error("{path}: {topic} message {index} is malformed: {reason}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Its index within the topic, from 0.
        index: usize,
        /// Why.
        reason: String,
    },
}

impl ReadError {
    pub(crate) fn malformed(
        path: &std::path::Path,
        topic: &str,
        index: usize,
        reason: impl ToString,
    ) -> Self {
        let reason = crate::check::one_line(&reason.to_string());
        ReadError::Malformed { path: path.to_path_buf(), topic: topic.to_string(), index, reason }
    }
}
