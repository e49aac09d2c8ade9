//! The GGUF file the `local` backend loads for `llm.model`: the file itself when it already runs
//! as `llm.local.weights` asks; else a copy with its block-quantised weights re-quantised, made
//! once and cached by the SHA-256 of the source (`<stem>.<type>-<hash>.gguf` under
//! `$XDG_CACHE_HOME/rally/models`, or `~/.cache/rally/models`; beside the model when neither can
//! be written: a model's own directory, often a package's or a shared one, is not written first,
//! and a copy there would match the globs that look for the model); with
//! `llm.local.lora`, the adapter merged into a temporary file that also carries the
//! re-quantisation and is deleted once llama.cpp has loaded it.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::llm::local::Weights;
use crate::llm::{LlmConfig, cache_key};
use crate::nn::{LoraAdapter, WeightType, needs_requantizing, rewrite_gguf};

use super::checkpoint::PolicyError;

/// A file removed when dropped (llama.cpp maps the model, so the mapping outlives the name).
pub(super) struct TempFile(pub(super) PathBuf);

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The file to load, and the temporary file to delete after loading it, if any.
pub(super) enum ModelFile {
    /// `llm.model` as it is.
    Given,
    /// A cached re-quantised copy.
    Cached(PathBuf),
    /// A temporary merge (LoRA, and the re-quantisation when asked).
    Temp(TempFile),
}

impl ModelFile {
    /// The path to load: `None` for `llm.model` itself.
    pub(super) fn path(&self) -> Option<&Path> {
        match self {
            Self::Given => None,
            Self::Cached(p) => Some(p),
            Self::Temp(t) => Some(&t.0),
        }
    }
}

/// The tensor type of `w`, or `None` for the file's own.
fn weight_type(w: Weights) -> Option<WeightType> {
    match w {
        Weights::AsStored => None,
        Weights::Q8_0 => Some(WeightType::Q8_0),
        Weights::Q4_0 => Some(WeightType::Q4_0),
        Weights::F16 => Some(WeightType::F16),
        Weights::F32 => Some(WeightType::F32),
    }
}

fn model_error(path: &Path, reason: impl std::fmt::Display) -> PolicyError {
    PolicyError::Checkpoint { path: path.to_path_buf(), reason: reason.to_string() }
}

/// The user cache directory for re-quantised models.
fn user_cache() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("rally").join("models"))
}

/// The cached copy of `model` re-quantised to `to`: found in one of the two cache places, or
/// written into the first that takes it.
fn cached(model: &Path, to: WeightType) -> Result<PathBuf, PolicyError> {
    let bytes = std::fs::read(model).map_err(|e| model_error(model, e))?;
    let hash = cache_key(&bytes);
    let stem = model.file_stem().unwrap_or_default().to_string_lossy();
    let name = format!("{stem}.{}-{}.gguf", to.name(), &hash[..16]);
    let beside = model.parent().map(|d| if d.as_os_str().is_empty() { Path::new(".") } else { d });
    let places: Vec<PathBuf> = user_cache().into_iter().chain(beside.map(Path::to_path_buf)).collect();
    if let Some(hit) = places.iter().map(|d| d.join(&name)).find(|p| p.is_file()) {
        return Ok(hit);
    }
    drop(bytes);
    let (out, _) = rewrite_gguf(model, None, Some(to))?;
    let mut last = String::from("no directory to cache it in");
    for dir in &places {
        let path = dir.join(&name);
        // A name of this process's own, renamed into place: two runs making the same copy at once
        // both succeed, and a reader never sees half a file.
        let tmp = dir.join(format!("{name}.{}", std::process::id()));
        let written = std::fs::create_dir_all(dir)
            .and_then(|_| crate::fsio::write_atomic(&tmp, &out))
            .and_then(|_| std::fs::rename(&tmp, &path));
        match written {
            Ok(()) => return Ok(path),
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                last = format!("{}: {e}", dir.display());
            }
        }
    }
    Err(model_error(model, format!("cannot cache its {} copy ({last})", to.name())))
}

/// The file the `local` backend should load for `llm` (see the module header).
pub(super) fn model_file(llm: &LlmConfig) -> Result<ModelFile, PolicyError> {
    let model = Path::new(&llm.model);
    let to = weight_type(llm.local.weights);
    if !llm.local.lora.is_empty() {
        static MERGES: AtomicUsize = AtomicUsize::new(0);
        let adapter = LoraAdapter::open(Path::new(&llm.local.lora))?;
        let n = MERGES.fetch_add(1, Ordering::Relaxed);
        let merged =
            TempFile(std::env::temp_dir().join(format!("rally-lora-{}-{n}.gguf", std::process::id())));
        let (bytes, _) = rewrite_gguf(model, Some((&adapter, llm.local.lora_scale)), to)?;
        crate::fsio::write_atomic(&merged.0, &bytes).map_err(|e| model_error(&merged.0, e))?;
        return Ok(ModelFile::Temp(merged));
    }
    match to {
        Some(to) if needs_requantizing(model, to)? => Ok(ModelFile::Cached(cached(model, to)?)),
        _ => Ok(ModelFile::Given),
    }
}
