//! The set-up cache of a ch. 6 job folder (spec ch. 6 §8; project standard: long runs lose
//! nothing on a restart): what an experiment computes before its jobs start, e.g. E2's H-once
//! ML-II fits (§1.4), is written once beside the job files and loaded by later processes
//! instead of being recomputed.
//!
//! An entry `<slug>.setup.json` holds a `kind`, a `key` (everything the value was computed
//! from: seeds, sizes, options, bounds, a hash of the input data) and the `value`. It is used
//! only when its kind and key equal the ones this process would compute with; otherwise the
//! value is recomputed and the file overwritten, with a line on stderr naming the fields that
//! differ. Values are written with serde_json's `float_roundtrip`, so a loaded value is bit for
//! bit the computed one (and the job fingerprints that contain it still match).

use super::jobs::{diff_paths, short, slug, value_at};
use crate::reproduce::table::write_atomic;
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// How many set-up entries a process loaded from its job folder and how many it computed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SetupCounts {
    /// Loaded from a matching entry.
    pub loaded: usize,
    /// Computed (no entry, or one written for other inputs) and written.
    pub computed: usize,
}

/// The file layout of an entry.
#[derive(Serialize, Deserialize)]
struct Entry<K, V> {
    kind: String,
    key: K,
    value: V,
}

/// The set-up entries of one job folder, with this process's counts.
#[derive(Debug)]
pub struct SetupCache {
    dir: PathBuf,
    loaded: AtomicUsize,
    computed: AtomicUsize,
}

impl SetupCache {
    /// The cache of job folder `dir` (created when the first entry is written).
    pub fn new(dir: PathBuf) -> Self {
        Self {
            dir,
            loaded: AtomicUsize::new(0),
            computed: AtomicUsize::new(0),
        }
    }

    /// The entry file of `(kind, problem, index)`: `<dir>/<problem>__<kind>__r<index>.setup.json`.
    pub fn file(&self, kind: &str, problem: &str, index: usize) -> PathBuf {
        self.dir
            .join(format!("{}.setup.json", slug(problem, kind, index)))
    }

    /// This process's counts so far.
    pub fn counts(&self) -> SetupCounts {
        SetupCounts {
            loaded: self.loaded.load(Ordering::Relaxed),
            computed: self.computed.load(Ordering::Relaxed),
        }
    }

    /// The value of entry `(kind, problem, index)` if its file holds exactly `kind` and `key`;
    /// otherwise `compute()`, written to the file (atomically) before it is returned. Errors:
    /// `compute`'s, and a file that can't be written.
    pub fn get_or_compute<K, V>(
        &self,
        kind: &str,
        problem: &str,
        index: usize,
        key: &K,
        compute: impl FnOnce() -> anyhow::Result<V>,
    ) -> anyhow::Result<V>
    where
        K: Serialize,
        V: Serialize + DeserializeOwned,
    {
        let path = self.file(kind, problem, index);
        let want = serde_json::to_value(key)?;
        match self.lookup(&path, kind, &want) {
            Ok(Some(v)) => {
                self.loaded.fetch_add(1, Ordering::Relaxed);
                return Ok(v);
            }
            Ok(None) => {}
            Err(why) => eprintln!("recomputing the set-up entry {}: {why}", path.display()),
        }
        let value = compute()?;
        std::fs::create_dir_all(&self.dir)?;
        let entry = Entry {
            kind: kind.to_string(),
            key: &want,
            value: &value,
        };
        write_atomic(&path, &serde_json::to_string(&entry)?)?;
        self.computed.fetch_add(1, Ordering::Relaxed);
        Ok(value)
    }

    /// `Ok(Some(value))` for a matching entry, `Ok(None)` for none, `Err(why)` for one that
    /// can't be used.
    fn lookup<V: DeserializeOwned>(
        &self,
        path: &Path,
        kind: &str,
        want: &Value,
    ) -> Result<Option<V>, String> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("unreadable ({e})")),
        };
        let raw: Entry<Value, Value> =
            serde_json::from_str(&text).map_err(|e| format!("not a set-up entry ({e})"))?;
        if raw.kind != kind {
            return Err(format!("it is a {:?} entry, not {kind:?}", raw.kind));
        }
        let mut fields = Vec::new();
        diff_paths(want, &raw.key, &mut fields, 6);
        if let Some(first) = fields.first() {
            return Err(format!(
                "it was computed from other inputs: {} differ (first: file has {}, this run has {})",
                fields.join(", "),
                short(value_at(&raw.key, first)),
                short(value_at(want, first)),
            ));
        }
        serde_json::from_value(raw.value)
            .map(Some)
            .map_err(|e| format!("its value is unreadable ({e})"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A computed value is written and loaded back bit for bit (floats with no short decimal
    /// form included); a key that differs in one field recomputes and overwrites; an entry of
    /// another kind or a torn file recomputes too; nothing else is computed.
    #[test]
    fn entries_load_only_when_the_key_matches() {
        let dir = std::env::temp_dir().join(format!("sp-ch6setup-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cache = SetupCache::new(dir.clone());
        let value = vec![0.1 + 0.2, std::f64::consts::PI / 3.0, 1e-300 / 7.0];
        let key = (5u64, "x".to_string(), vec![0.7f64]);
        let got = |k: &(u64, String, Vec<f64>), v: f64| {
            cache
                .get_or_compute("fit", "P 1", 2, k, || Ok(vec![v]))
                .expect("entry")
        };
        let first = cache
            .get_or_compute("fit", "P 1", 2, &key, || Ok(value.clone()))
            .expect("computed");
        assert_eq!(first, value);
        let again: Vec<f64> = cache
            .get_or_compute("fit", "P 1", 2, &key, || anyhow::bail!("must load"))
            .expect("loaded");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&again), bits(&value));
        assert_eq!(
            cache.counts(),
            SetupCounts {
                loaded: 1,
                computed: 1
            }
        );
        // One differing key field: recomputed and overwritten, then loaded.
        let other = (
            5u64,
            "x".to_string(),
            vec![f64::from_bits(0.7f64.to_bits() + 1)],
        );
        assert_eq!(got(&other, 9.0), vec![9.0]);
        assert_eq!(got(&other, 10.0), vec![9.0]);
        assert_eq!(got(&key, 11.0), vec![11.0]);
        // Another kind of the same file name, and a torn file.
        let path = cache.file("fit", "P 1", 2);
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, text.replace("\"fit\"", "\"draw\"")).unwrap();
        assert_eq!(got(&key, 12.0), vec![12.0]);
        std::fs::write(&path, &text[..text.len() / 2]).unwrap();
        assert_eq!(got(&key, 13.0), vec![13.0]);
        assert_eq!(
            cache.counts(),
            SetupCounts {
                loaded: 2,
                computed: 5
            }
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
