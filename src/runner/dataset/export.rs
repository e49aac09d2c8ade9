//! `rally export-sft`'s files: finds the episode logs of collection directories, scores every
//! recorded call with the Check of `[sft]` ([`crate::sft`]) and writes the LLaMA-Factory
//! dataset: `NAME.json` (ShareGPT), `dataset_info.json` (an entry for NAME, merged into an
//! existing file), `NAME.samples.jsonl` (every candidate: role, reward, tokens, Check terms,
//! kept or not) and `NAME.summary.json` (kept, and dropped by failing term). Each file is
//! written atomically.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use crate::record::EpisodeLog;
use crate::sft::{Dataset, SftConfig, dataset_info, samples_of};

use super::collect::EPISODES_DIR;
use crate::runner::run::run_dir::{to_json, write_atomic};

/// A dataset built from logs, with a line per log that was left out.
#[derive(Clone, Debug, Default)]
pub struct Export {
    /// The dataset.
    pub dataset: Dataset,
    /// Why logs were left out, one line each.
    pub skipped: Vec<String>,
}

/// The `.mcap` logs `input` names: the file itself, or those directly in the directory (in its
/// `episodes/` when it is a collection directory), sorted; `.partial` files are counted apart.
fn logs_of(input: &Path) -> anyhow::Result<(Vec<PathBuf>, Vec<PathBuf>)> {
    if input.is_file() {
        return Ok((vec![input.to_path_buf()], Vec::new()));
    }
    if !input.is_dir() {
        bail!("{}: no such file or directory", input.display());
    }
    let dir = if input.join(EPISODES_DIR).is_dir() { input.join(EPISODES_DIR) } else { input.to_path_buf() };
    let entries = std::fs::read_dir(&dir).with_context(|| format!("cannot read {}", dir.display()))?;
    let (mut logs, mut partial) = (Vec::new(), Vec::new());
    for p in entries.filter_map(|e| e.ok().map(|e| e.path())) {
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if name.ends_with(".mcap") {
            logs.push(p);
        } else if name.ends_with(".mcap.partial") {
            partial.push(p);
        }
    }
    logs.sort();
    partial.sort();
    Ok((logs, partial))
}

/// Scores every call recorded in the finished logs of `inputs` (files or directories).
pub fn export_sft(inputs: &[PathBuf], cfg: &SftConfig) -> anyhow::Result<Export> {
    let mut out = Export::default();
    for input in inputs {
        let (logs, partial) = logs_of(input)?;
        for p in partial {
            out.dataset.skip_log();
            out.skipped.push(format!("{}: unfinished episode (.partial), left out", p.display()));
        }
        for path in logs {
            match EpisodeLog::read(&path) {
                Ok(log) if log.is_complete() => out.dataset.add(samples_of(&log, cfg)),
                Ok(_) => {
                    out.dataset.skip_log();
                    out.skipped.push(format!("{}: the episode did not finish, left out", path.display()));
                }
                Err(e) => {
                    out.dataset.skip_log();
                    out.skipped.push(format!("{e}; left out"));
                }
            }
        }
    }
    if cfg.balance_stages {
        out.dataset.balance_stages();
    }
    Ok(out)
}

/// Checks a dataset name: what LLaMA-Factory's `dataset:` key and a file name can both hold.
pub fn check_dataset_name(name: &str) -> anyhow::Result<()> {
    let ok = !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if !ok {
        bail!("dataset name {name:?} must be non-empty letters, digits, '_' or '-'");
    }
    Ok(())
}

/// Writes the dataset's four files into `out` (created if needed) and returns their paths.
pub fn write_dataset(ds: &Dataset, out: &Path, name: &str, force: bool) -> anyhow::Result<Vec<PathBuf>> {
    check_dataset_name(name)?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let data_file = format!("{name}.json");
    let records = to_json(&ds.records)?;
    let mut lines = String::new();
    for m in &ds.meta {
        lines.push_str(&serde_json::to_string(m).context("cannot serialise a sample")?);
        lines.push('\n');
    }
    let samples_file = format!("{name}.samples.jsonl");
    if !force {
        refuse_other_dataset(out, &data_file, &samples_file, &records, &lines, ds.records.len())?;
    }
    let write = |file: &str, bytes: &[u8]| -> anyhow::Result<PathBuf> {
        let path = out.join(file);
        write_atomic(&path, bytes).with_context(|| format!("cannot write {}", path.display()))?;
        Ok(path)
    };
    let mut written = vec![write(&data_file, records.as_bytes())?];
    // Merged into an existing dataset_info.json (LLaMA-Factory's data/ holds many datasets).
    let info_path = out.join("dataset_info.json");
    let mut info = match std::fs::read_to_string(&info_path) {
        Ok(text) => serde_json::from_str::<serde_json::Value>(&text)
            .ok()
            .filter(|v| v.is_object())
            .with_context(|| format!("{} is not a JSON object", info_path.display()))?,
        Err(_) => serde_json::json!({}),
    };
    if let (Some(map), serde_json::Value::Object(entry)) =
        (info.as_object_mut(), dataset_info(name, &data_file))
    {
        map.extend(entry);
    }
    written.push(write("dataset_info.json", to_json(&info)?.as_bytes())?);
    written.push(write(&samples_file, lines.as_bytes())?);
    written.push(write(&format!("{name}.summary.json"), to_json(&ds.summary)?.as_bytes())?);
    Ok(written)
}

/// An earlier export of another dataset under the same name (other logs or another `[sft]`:
/// other records or other scored samples) is not replaced without `--force`; the same dataset
/// is simply written again.
fn refuse_other_dataset(
    out: &Path,
    data_file: &str,
    samples_file: &str,
    records: &str,
    samples: &str,
    count: usize,
) -> anyhow::Result<()> {
    for (file, bytes) in [(data_file, records), (samples_file, samples)] {
        let path = out.join(file);
        let Ok(old) = std::fs::read(&path) else { continue };
        if old != bytes.as_bytes() {
            let there = serde_json::from_slice::<Vec<serde_json::Value>>(
                &std::fs::read(out.join(data_file)).unwrap_or_default(),
            )
            .map_or_else(|_| "not a dataset".to_string(), |v| format!("{} records", v.len()));
            bail!(
                "{} holds another dataset ({there} there, {count} here, or other scores); choose another \
                 --name or --out, or pass --force to replace it",
                path.display()
            );
        }
    }
    Ok(())
}
