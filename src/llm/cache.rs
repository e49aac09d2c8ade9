//! The persistent response cache (the one place that names SQLite, via rusqlite): answers keyed
//! by the SHA-256 of the request body (model, messages, sampling settings, constraint), in one
//! table of a WAL-mode database, so a re-run of the same seeds at temperature 0 makes no network
//! call and several processes can read it at once.
//!
//! A lookup or store that fails mid-run counts as a miss (and is counted); only opening fails.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rusqlite::{Connection, OptionalExtension, params};
use sha2::{Digest, Sha256};

use super::client::ChatReply;
use super::config::CacheMode;
use super::error::LlmError;

/// The key of a request body: lowercase hex SHA-256 of its JSON bytes.
pub fn cache_key(body_json: &[u8]) -> String {
    Sha256::digest(body_json).iter().map(|b| format!("{b:02x}")).collect()
}

/// The response cache.
#[derive(Debug)]
pub struct ResponseCache {
    mode: CacheMode,
    path: PathBuf,
    conn: Option<Mutex<Connection>>,
}

fn sql_error(path: &Path, e: rusqlite::Error) -> LlmError {
    LlmError::Cache { path: path.display().to_string(), message: crate::check::one_line(&e.to_string()) }
}

impl ResponseCache {
    /// A cache that never hits and never stores.
    pub fn off() -> Self {
        Self { mode: CacheMode::Off, path: PathBuf::new(), conn: None }
    }

    /// Opens (and in `readwrite` mode creates, with its parent directory) the cache at `path`.
    /// In `read` mode a missing file is an empty cache and nothing is created.
    pub fn open(path: &Path, mode: CacheMode) -> Result<Self, LlmError> {
        if mode == CacheMode::Off || (mode == CacheMode::Read && !path.exists()) {
            return Ok(Self { mode, path: path.to_path_buf(), conn: None });
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|e| LlmError::Cache { path: path.display().to_string(), message: e.to_string() })?;
        }
        let conn = Connection::open(path).map_err(|e| sql_error(path, e))?;
        conn.busy_timeout(Duration::from_secs(10)).map_err(|e| sql_error(path, e))?;
        let journal: String =
            conn.query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0)).map_err(|e| sql_error(path, e))?;
        if !journal.eq_ignore_ascii_case("wal") {
            return Err(LlmError::Cache {
                path: path.display().to_string(),
                message: format!("journal mode {journal}, not WAL"),
            });
        }
        conn.execute_batch(
            "PRAGMA synchronous=NORMAL;
             CREATE TABLE IF NOT EXISTS responses (
                 key TEXT PRIMARY KEY,
                 model TEXT NOT NULL,
                 request TEXT NOT NULL,
                 reply TEXT NOT NULL,
                 finish_reason TEXT,
                 prompt_tokens INTEGER NOT NULL,
                 completion_tokens INTEGER NOT NULL,
                 created_unix INTEGER NOT NULL
             );",
        )
        .map_err(|e| sql_error(path, e))?;
        Ok(Self { mode, path: path.to_path_buf(), conn: Some(Mutex::new(conn)) })
    }

    /// The mode.
    pub fn mode(&self) -> CacheMode {
        self.mode
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The stored reply for `key`; `Err` when the lookup itself failed (counted as a miss).
    pub fn get(&self, key: &str) -> Result<Option<ChatReply>, LlmError> {
        let Some(conn) = &self.conn else { return Ok(None) };
        let conn = conn.lock().unwrap_or_else(|e| e.into_inner());
        conn.query_row(
            "SELECT reply, finish_reason, prompt_tokens, completion_tokens FROM responses WHERE key = ?1",
            [key],
            |r| {
                Ok(ChatReply {
                    text: r.get(0)?,
                    finish_reason: r.get(1)?,
                    prompt_tokens: r.get::<_, i64>(2)?.clamp(0, u32::MAX as i64) as u32,
                    completion_tokens: r.get::<_, i64>(3)?.clamp(0, u32::MAX as i64) as u32,
                })
            },
        )
        .optional()
        .map_err(|e| sql_error(&self.path, e))
    }

    /// Stores `reply` under `key` (readwrite mode only; otherwise nothing happens).
    pub fn put(&self, key: &str, model: &str, request_json: &str, reply: &ChatReply) -> Result<(), LlmError> {
        let (CacheMode::Readwrite, Some(conn)) = (self.mode, &self.conn) else { return Ok(()) };
        let now = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs() as i64);
        let conn = conn.lock().unwrap_or_else(|e| e.into_inner());
        conn.execute(
            "INSERT OR REPLACE INTO responses
                 (key, model, request, reply, finish_reason, prompt_tokens, completion_tokens, created_unix)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
            params![
                key,
                model,
                request_json,
                reply.text,
                reply.finish_reason,
                reply.prompt_tokens as i64,
                reply.completion_tokens as i64,
                now
            ],
        )
        .map(|_| ())
        .map_err(|e| sql_error(&self.path, e))
    }

    /// Number of stored answers (0 without a file).
    pub fn len(&self) -> usize {
        let Some(conn) = &self.conn else { return 0 };
        let conn = conn.lock().unwrap_or_else(|e| e.into_inner());
        conn.query_row("SELECT COUNT(*) FROM responses", [], |r| r.get::<_, i64>(0))
            .map_or(0, |n| n.max(0) as usize)
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reply(text: &str) -> ChatReply {
        ChatReply {
            text: text.into(),
            finish_reason: Some("stop".into()),
            prompt_tokens: 7,
            completion_tokens: 3,
        }
    }

    #[test]
    fn stores_and_reads_back_across_opens_in_wal_mode() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/cache.sqlite");
        let k = cache_key(b"{\"model\":\"m\"}");
        assert_eq!(k.len(), 64);
        {
            let c = ResponseCache::open(&path, CacheMode::Readwrite).unwrap();
            assert_eq!(c.get(&k).unwrap(), None);
            c.put(&k, "m", "{}", &reply("I recommend going to target [8, 8]")).unwrap();
            assert_eq!(c.get(&k).unwrap(), Some(reply("I recommend going to target [8, 8]")));
        }
        assert!(dir.path().join("sub/cache.sqlite-wal").exists() || path.exists());
        let c = ResponseCache::open(&path, CacheMode::Read).unwrap();
        assert_eq!(c.len(), 1);
        assert_eq!(c.get(&k).unwrap().map(|r| r.text), Some("I recommend going to target [8, 8]".into()));
        // Read mode never stores.
        c.put("other", "m", "{}", &reply("x")).unwrap();
        assert_eq!(c.get("other").unwrap(), None);
    }

    #[test]
    fn read_mode_on_a_missing_file_creates_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("none.sqlite");
        let c = ResponseCache::open(&path, CacheMode::Read).unwrap();
        assert_eq!(c.get("k").unwrap(), None);
        assert!(!path.exists());
        assert!(ResponseCache::off().is_empty());
    }
}
