//! `--resume` and the config flags, one rule for every subcommand that resumes a run directory
//! (`collect-gpt`, `train-rmix` / `train-cihrl`, `train-pursuer`):
//!
//! - no config flag: the run goes on with the directory's config;
//! - config flags: they are resolved as a fresh run would resolve them, and must give the
//!   directory's config, except for the command's *free* keys; then the run goes on with it;
//! - flags that give another config: a one-line error naming the first differing key and both
//!   values, e.g. `--resume: runs/x was made with episode.steps = 1000, these flags give 200`.
//!
//! Free keys do not change what the run computes (thread counts, collection prices, the
//! export's Check; see [`RUN_ONLY`]) or are the budget a resume may raise (`rmix.t_max`,
//! `ppo.steps`). A free key takes the flags' value when a flag set it, else the directory's.

use std::path::Path;

use anyhow::{Context, bail};
use toml::{Table, Value};

use crate::config::{Config, DEFAULT_LAYER, Layers, Resolved, resolve};

/// Keys free in every resume: thread counts, collection prices and the export's Check (the same
/// keys `Config::results_hash` leaves out, less `record`, which shapes a collection's episode logs).
pub(super) const RUN_ONLY: &[&str] = &["eval.jobs", "ppo.jobs", "collect", "sft"];

/// Whether `layers` hold any config flag (scenario, file, `--set` or sugar flag).
pub(super) fn any_config_flag(layers: &Layers) -> bool {
    layers.scenario.is_some()
        || !layers.files.is_empty()
        || !layers.sets.is_empty()
        || !layers.sugar.is_empty()
}

/// The config to resume `dir` with: its config file `saved` (config.toml, or a checkpoint's
/// .toml), checked against `fresh`, what the command's config flags resolve to (`None` when no
/// config flag was given). `free` lists the dotted keys (or sections) that may differ.
pub(super) fn resume_config(
    dir: &Path,
    saved: &Path,
    fresh: Option<Resolved>,
    free: &[&str],
) -> anyhow::Result<Config> {
    let made = resolve(&Layers { files: vec![saved.to_path_buf()], ..Layers::default() })
        .with_context(|| format!("--resume: cannot read the config of {}", dir.display()))?;
    let Some(fresh) = fresh else { return Ok(made) };
    // The directory's config with every free key as the flags give it: what must equal them.
    let compared = with_keys(&made, &fresh.config, free)?;
    if let Some((key, was, now)) = compared.first_difference(&fresh.config) {
        bail!(
            "--resume: {} was made with {key} = {was}, these flags give {now} (leave out the config flags to resume with {})",
            dir.display(),
            saved.display()
        );
    }
    let set: Vec<&str> = free.iter().copied().filter(|k| set_by_flags(&fresh, k)).collect();
    let cfg = with_keys(&made, &fresh.config, &set)?;
    cfg.validate().with_context(|| format!("--resume {}", dir.display()))?;
    Ok(cfg)
}

/// Whether a layer other than the defaults set `key` (a leaf) or a key under it (a section).
fn set_by_flags(fresh: &Resolved, key: &str) -> bool {
    let under = format!("{key}.");
    fresh.provenance.iter().any(|(k, layer)| (k == key || k.starts_with(&under)) && layer != DEFAULT_LAYER)
}

/// `base` with the values of `keys` (dotted paths) taken from `from`.
fn with_keys(base: &Config, from: &Config, keys: &[&str]) -> anyhow::Result<Config> {
    let mut out = table(base)?;
    let source = table(from)?;
    for key in keys {
        let path: Vec<&str> = key.split('.').collect();
        set(&mut out, &path, get(&source, &path).cloned());
    }
    Value::Table(out).try_into().context("cannot combine the directory's config with the flags'")
}

/// The config as a TOML table.
fn table(cfg: &Config) -> anyhow::Result<Table> {
    match Value::try_from(cfg).context("cannot represent the config as TOML")? {
        Value::Table(t) => Ok(t),
        _ => bail!("the config is not a TOML table"),
    }
}

/// The value at `path`, if there is one.
fn get<'a>(t: &'a Table, path: &[&str]) -> Option<&'a Value> {
    match path {
        [] => None,
        [last] => t.get(*last),
        [head, rest @ ..] => get(t.get(*head)?.as_table()?, rest),
    }
}

/// Sets (or, for `None`, removes) the value at `path`, creating tables on the way.
fn set(t: &mut Table, path: &[&str], value: Option<Value>) {
    match path {
        [] => {}
        [last] => {
            match value {
                Some(v) => t.insert((*last).to_string(), v),
                None => t.remove(*last),
            };
        }
        [head, rest @ ..] => {
            let entry = t.entry((*head).to_string()).or_insert_with(|| Value::Table(Table::new()));
            if let Value::Table(inner) = entry {
                set(inner, rest, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::resolve_traced;

    fn fresh(sets: &[&str]) -> Resolved {
        let layers = Layers { sets: sets.iter().map(|s| s.to_string()).collect(), ..Layers::default() };
        resolve_traced(&layers).unwrap()
    }

    /// A run directory holding `cfg` as config.toml.
    fn made(cfg: &Config) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.toml");
        std::fs::write(&path, cfg.to_toml_string()).unwrap();
        (dir, path)
    }

    #[test]
    fn no_flags_resume_with_the_directory_s_config() {
        let mut cfg = Config::default();
        cfg.episode.steps = 200;
        let (dir, path) = made(&cfg);
        assert_eq!(resume_config(dir.path(), &path, None, RUN_ONLY).unwrap(), cfg);
    }

    #[test]
    fn the_original_flags_resume_and_other_ones_name_the_first_differing_key() {
        let original = fresh(&["episode.steps=200", "uav.count=4"]);
        let (dir, path) = made(&original.config);
        let again = fresh(&["uav.count=4", "episode.steps=200"]);
        assert_eq!(resume_config(dir.path(), &path, Some(again), RUN_ONLY).unwrap(), original.config);
        let err = resume_config(dir.path(), &path, Some(fresh(&["uav.count=4"])), RUN_ONLY).unwrap_err();
        let msg = format!("{err:#}");
        let want = format!(
            "--resume: {} was made with episode.steps = 200, these flags give 1000",
            dir.path().display()
        );
        assert!(msg.starts_with(&want) && !msg.contains('\n'), "{msg}");
    }

    #[test]
    fn free_keys_may_differ_and_follow_the_flags_only_when_a_flag_sets_them() {
        let original = fresh(&["eval.jobs=1", "ppo.steps=5000", "episode.steps=200"]);
        let (dir, path) = made(&original.config);
        let free = [RUN_ONLY, &["ppo.steps"]].concat();
        // eval.jobs set by the flags: theirs; ppo.steps left at its default: the directory's.
        let cfg = resume_config(dir.path(), &path, Some(fresh(&["eval.jobs=2", "episode.steps=200"])), &free)
            .unwrap();
        assert_eq!((cfg.eval.jobs, cfg.ppo.steps, cfg.episode.steps), (2, 5000, 200));
        let cfg =
            resume_config(dir.path(), &path, Some(fresh(&["ppo.steps=9000", "episode.steps=200"])), &free)
                .unwrap();
        assert_eq!((cfg.eval.jobs, cfg.ppo.steps), (1, 9000));
        // Without ppo.steps among the free keys the budget is a difference like any other.
        let err =
            resume_config(dir.path(), &path, Some(fresh(&["episode.steps=200"])), RUN_ONLY).unwrap_err();
        assert!(format!("{err:#}").contains("ppo.steps = 5000, these flags give 640000"), "{err:#}");
    }

    #[test]
    fn a_directory_without_a_readable_config_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.toml");
        let err = resume_config(dir.path(), &path, None, RUN_ONLY).unwrap_err();
        assert!(format!("{err:#}").contains(&path.display().to_string()), "{err:#}");
    }
}
