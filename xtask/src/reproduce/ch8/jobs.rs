//! Per-job result store of the ch. 8 experiments that have no per-iteration checkpoints: E1
//! (one Gibbs chain per job, Tables 8.1–8.3), E2/E3 (one Add-GP-UCB run per job, Figs
//! 8-8/8-10/8-11) and E8 (one run per (function, arm), Fig. 8-17), spec ch. 8 §6. Their full
//! profiles are hours to tens of hours on a small machine, so they are accumulated over several
//! processes: every job that finishes is written at once to
//! `<out>/ch8/<exp>/jobs/<profile>-seed<seed>[<variant>]/<job>.json` (atomically, through a
//! temporary file and a rename), and a later process loads it instead of rerunning it.
//!
//! A job file holds the job's *key* (everything its result depends on: the experiment, the
//! profile's sizes it uses, the master seed, the variant flags and the job's own indices and
//! configuration) and its result. A file whose key differs from the job's is an error naming
//! the file and the differing fields, never silently rerun or overwritten: it holds hours of
//! work, and a changed setting inside one folder means changed code defaults or a typo, which
//! the user should decide about (delete the file, or use another `--out`). Variants that are
//! meant to coexist (`--split-merge`, `--noise-free-support`, another profile or seed) have
//! their own folders.
//!
//! Jobs run on `rayon::current_num_threads()` worker threads, each with its own one-thread
//! rayon pool, so the whole of a job (its inner parallel loops included) runs on one thread
//! and that thread's CPU clock ([`gp_core::cpu_time::thread_cpu_seconds`]) is the job's
//! CPU cost, whatever else runs at the same time. Results do not depend on the number of
//! threads (every job has its own seeds), so they are those of the former one-process runs.

use crate::reproduce::keys::{diff_paths, short, value_at};
use crate::reproduce::lock::JobLock;
use crate::reproduce::table::write_atomic;
use crate::reproduce::{write_report_rows, Claim, Profile, ReproduceArgs};
use anyhow::Context;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One job of an experiment: its file name (without `.json`) and its key.
#[derive(Debug, Clone)]
pub struct JobId {
    /// File stem, unique within the experiment (ASCII letters, digits, `-`, `_`, `.`).
    pub stem: String,
    /// Everything the job's result depends on.
    pub key: Value,
}

/// A finished job: its result and what it cost when it ran.
#[derive(Debug, Clone)]
pub struct Done<R> {
    /// The job's result.
    pub result: R,
    /// CPU seconds of the job's thread (`None` where that clock does not exist).
    pub cpu_s: Option<f64>,
    /// Loaded from a job file written by an earlier process (not run by this one).
    pub loaded: bool,
}

/// The content of a job file.
#[derive(Debug, Serialize, Deserialize)]
struct JobFile {
    key: Value,
    result: Value,
    #[serde(with = "nan_opt")]
    cpu_s: Option<f64>,
    wall_s: f64,
    /// The build that ran the job (recorded, not checked).
    build: String,
}

/// The job store of one experiment run (see the module docs); `dir` is `None` when results
/// are not stored (profiles other than `full`), in which case every job runs.
pub struct Store {
    dir: Option<PathBuf>,
    _lock: Option<JobLock>,
    build: String,
}

impl Store {
    /// The store of `exp` under `args.out` for `args.profile`/`args.seed` and `variant` (a
    /// folder-name suffix for flags whose runs coexist, `""` for none). `enabled = false`
    /// stores nothing. Takes the folder's lock (one process at a time, held while the store
    /// lives) and errors if another live process holds it.
    pub fn open(
        args: &ReproduceArgs,
        exp: &str,
        variant: &str,
        enabled: bool,
    ) -> anyhow::Result<Self> {
        let build = crate::reproduce::doc::build_id();
        if !enabled {
            return Ok(Self {
                dir: None,
                _lock: None,
                build,
            });
        }
        let dir = args.out.join("ch8").join(exp).join("jobs").join(format!(
            "{}-seed{}{variant}",
            profile_name(args.profile),
            args.seed
        ));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let lock = JobLock::acquire(&dir)?;
        Ok(Self {
            dir: Some(dir),
            _lock: Some(lock),
            build,
        })
    }

    /// The job folder, when results are stored.
    pub fn dir(&self) -> Option<&Path> {
        self.dir.as_deref()
    }

    fn path(&self, job: &JobId) -> Option<PathBuf> {
        self.dir
            .as_ref()
            .map(|d| d.join(format!("{}.json", job.stem)))
    }

    /// The finished job `job` if its file exists (`Ok(None)`: run it). Errors: an unreadable
    /// file, and a key that differs from `job.key` (naming the file and the fields).
    pub fn load<R: DeserializeOwned>(&self, job: &JobId) -> anyhow::Result<Option<Done<R>>> {
        let Some(path) = self.path(job) else {
            return Ok(None);
        };
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let not_a_job = || {
            format!(
                "{} is not a ch8 job file (delete it to rerun the job)",
                path.display()
            )
        };
        let file: JobFile = serde_json::from_str(&text).with_context(not_a_job)?;
        let expected = normalise(&job.key)?;
        let mut fields = Vec::new();
        diff_paths(&expected, &file.key, &[], &mut fields, 6);
        if !fields.is_empty() {
            let first = &fields[0];
            anyhow::bail!(
                "{} was written for another job: its key differs from this run's in {} (first: \
                 file has {}, this run has {}). Delete that file to rerun the job with these \
                 settings, or use another --out",
                path.display(),
                fields.join(", "),
                short(value_at(&file.key, first)),
                short(value_at(&expected, first)),
            );
        }
        let result = serde_json::from_value(file.result).with_context(not_a_job)?;
        Ok(Some(Done {
            result,
            cpu_s: file.cpu_s,
            loaded: true,
        }))
    }

    /// Loads every job of `jobs` that has a file and runs the others: `prepare(pending)` once
    /// with the indices (into `jobs`) of the jobs to run (e.g. to draw only the functions they
    /// need), then `work(&prepared, i)` for each, in the order of `order` (cheapest first
    /// suits runs that may be killed), on `rayon::current_num_threads()` threads, storing each
    /// as it finishes; `tick` is called once per job (loaded or run). Returns every job's
    /// outcome in `jobs` order; the first failed job (in `jobs` order) is the error, after all
    /// the others ran and were stored.
    pub fn run_all<R, P, W, T>(
        &self,
        jobs: &[JobId],
        order: &[usize],
        prepare: impl FnOnce(&[usize]) -> anyhow::Result<P>,
        work: W,
        tick: T,
    ) -> anyhow::Result<Vec<Done<R>>>
    where
        R: Serialize + DeserializeOwned + Send,
        P: Sync,
        W: Fn(&P, usize) -> anyhow::Result<R> + Sync,
        T: Fn() + Sync,
    {
        anyhow::ensure!(
            order.len() == jobs.len() && (0..jobs.len()).all(|i| order.contains(&i)),
            "the job order is not a permutation of the {} jobs",
            jobs.len()
        );
        let mut out: Vec<Option<anyhow::Result<Done<R>>>> = Vec::with_capacity(jobs.len());
        for job in jobs {
            let loaded = self.load(job)?;
            if loaded.is_some() {
                tick();
            }
            out.push(loaded.map(Ok));
        }
        let pending: Vec<usize> = order
            .iter()
            .copied()
            .filter(|&i| out[i].is_none())
            .collect();
        let prepared = prepare(&pending)?;
        let ran = run_on_own_threads(&pending, |i| {
            let r = self.run_one(&jobs[i], || work(&prepared, i));
            tick();
            r
        });
        for (i, r) in pending.into_iter().zip(ran) {
            out[i] = Some(r);
        }
        out.into_iter()
            .enumerate()
            .map(|(i, o)| {
                o.with_context(|| format!("job {} was not scheduled", jobs[i].stem))?
                    .with_context(|| format!("ch8 job {}", jobs[i].stem))
            })
            .collect()
    }

    /// Runs one job on the calling thread, timing it, and stores it when it succeeds.
    fn run_one<R: Serialize>(
        &self,
        job: &JobId,
        work: impl FnOnce() -> anyhow::Result<R>,
    ) -> anyhow::Result<Done<R>> {
        let cpu0 = gp_core::cpu_time::thread_cpu_seconds();
        let t0 = Instant::now();
        let result = work()?;
        let wall_s = t0.elapsed().as_secs_f64();
        let cpu_s = gp_core::cpu_time::thread_cpu_seconds()
            .zip(cpu0)
            .map(|(b, a)| b - a);
        if let Some(path) = self.path(job) {
            let file = JobFile {
                key: normalise(&job.key)?,
                result: serde_json::to_value(&result)?,
                cpu_s,
                wall_s,
                build: self.build.clone(),
            };
            write_atomic(&path, &serde_json::to_string(&file)?)?;
        }
        Ok(Done {
            result,
            cpu_s,
            loaded: false,
        })
    }
}

/// `--profile` as written in folder names.
pub fn profile_name(p: Profile) -> String {
    format!("{p:?}").to_lowercase()
}

/// `v` as it reads back from its JSON text (so keys compare the same before and after a
/// round trip through a file).
fn normalise(v: &Value) -> anyhow::Result<Value> {
    Ok(serde_json::from_str(&serde_json::to_string(v)?)?)
}

/// Runs `f(i)` for every `i` of `items`, in that order of starting, on
/// `rayon::current_num_threads()` workers that each run their jobs in a one-thread rayon pool
/// of their own ([`crate::reproduce::workers`]), so a job's nested parallel loops stay on its
/// thread and its thread CPU clock is its cost. Results come back in `items` order.
fn run_on_own_threads<R: Send>(
    items: &[usize],
    f: impl Fn(usize) -> anyhow::Result<R> + Sync,
) -> Vec<anyhow::Result<R>> {
    // The workers start jobs in decreasing cost: rank the items so that `items[0]` goes first.
    let costs: Vec<f64> = (0..items.len()).map(|k| (items.len() - k) as f64).collect();
    match crate::reproduce::workers::largest_first_isolated(
        &costs,
        rayon::current_num_threads(),
        |k| f(items[k]),
    ) {
        Ok(results) => results,
        Err(e) => items
            .iter()
            .map(|_| Err(anyhow::anyhow!("{e:#}")))
            .collect(),
    }
}

/// A file-name-safe stem: ASCII letters, digits, `-`, `.` kept, every other character `_`.
pub fn stem(parts: &[&str]) -> String {
    parts
        .iter()
        .map(|p| {
            p.chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("__")
}

/// How a number goes into a job file: finite values as JSON numbers (read back bit for bit,
/// serde_json's `float_roundtrip`), `NaN`, `inf` and `-inf` as those strings (JSON has no
/// such numbers, and serde_json would write them as `null`).
fn encode(v: f64) -> Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else if v.is_nan() {
        Value::String("NaN".into())
    } else if v > 0.0 {
        Value::String("inf".into())
    } else {
        Value::String("-inf".into())
    }
}

fn decode<E: serde::de::Error>(v: &Value) -> Result<f64, E> {
    match v {
        Value::Number(n) => n
            .as_f64()
            .ok_or_else(|| E::custom(format!("{n} is not an f64"))),
        Value::String(s) => match s.as_str() {
            "NaN" => Ok(f64::NAN),
            "inf" => Ok(f64::INFINITY),
            "-inf" => Ok(f64::NEG_INFINITY),
            other => Err(E::custom(format!("{other:?} is not a number"))),
        },
        other => Err(E::custom(format!("{other} is not a number"))),
    }
}

/// `#[serde(with = "nan_f64")]` for an `f64` that may be non-finite (see [`encode`]).
pub mod nan_f64 {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        super::encode(*v).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        super::decode(&serde_json::Value::deserialize(d)?)
    }
}

/// `#[serde(with = "nan_vec")]` for a `Vec<f64>` whose values may be non-finite.
pub mod nan_vec {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        v.iter()
            .map(|&x| super::encode(x))
            .collect::<Vec<_>>()
            .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Vec::<serde_json::Value>::deserialize(d)?
            .iter()
            .map(super::decode)
            .collect()
    }
}

/// `#[serde(with = "nan_opt")]` for an `Option<f64>` whose value may be non-finite.
mod nan_opt {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        v.map(super::encode).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        Option::<serde_json::Value>::deserialize(d)?
            .as_ref()
            .map(super::decode)
            .transpose()
    }
}

/// How many of an experiment's jobs were loaded and run, and their CPU seconds, for reports.
#[derive(Debug, Clone, Default)]
pub struct Tally {
    /// Jobs loaded from job files.
    pub loaded: usize,
    /// Jobs run by this process.
    pub ran: usize,
    /// `(group label, CPU seconds of its jobs, jobs)` in first-seen order.
    pub cpu: Vec<(String, f64, usize)>,
}

impl Tally {
    /// Counts `done` under `group` (e.g. `D = 20`).
    pub fn add<R>(&mut self, group: &str, done: &Done<R>) {
        if done.loaded {
            self.loaded += 1;
        } else {
            self.ran += 1;
        }
        let cpu = done.cpu_s.unwrap_or(f64::NAN);
        match self.cpu.iter_mut().find(|(g, _, _)| g == group) {
            Some(e) => {
                e.1 += cpu;
                e.2 += 1;
            }
            None => self.cpu.push((group.to_string(), cpu, 1)),
        }
    }

    /// One paragraph for a report: where the jobs came from and their CPU cost by group.
    pub fn note(&self, store: &Store) -> String {
        let total: f64 = self.cpu.iter().map(|c| c.1).sum();
        let where_ = match store.dir() {
            Some(d) => format!(
                "{} loaded from `{}`, {} run by this process (every finished job is stored \
                 there; a later run with the same settings loads it)",
                self.loaded,
                d.display(),
                self.ran
            ),
            None => format!(
                "{} run by this process (job results are stored at `--profile full` only)",
                self.ran
            ),
        };
        let groups = self
            .cpu
            .iter()
            .map(|(g, s, n)| format!("{g}: {s:.1} s over {n} jobs"))
            .collect::<Vec<_>>()
            .join("; ");
        format!(
            "Jobs: {where_}. CPU time of the jobs (each job's thread, measured when it ran): \
             {total:.1} s in all; {groups}.\n\n"
        )
    }
}

/// `"k of n"` when `k < n`, else `k`, for a repeats column.
pub fn of_n(k: usize, n: usize) -> String {
    if k < n {
        format!("{k} of {n}")
    } else {
        k.to_string()
    }
}

/// The repeats (or functions) a run of `exp` uses: the profile's `n`, or `--repeats k ≤ n` (a
/// prefix of them; more is an error, since the cells and claims are those of `n`).
pub fn prefix_repeats(args: &ReproduceArgs, exp: &str, n: usize) -> anyhow::Result<usize> {
    match args.repeats {
        None => Ok(n),
        Some(0) => anyhow::bail!("--repeats must be at least 1"),
        Some(k) if k > n => anyhow::bail!(
            "--repeats {k} is more than the {n} of ch8 {exp} at --profile {}: --repeats runs a \
             prefix of the profile's repeats there",
            profile_name(args.profile)
        ),
        Some(k) => Ok(k),
    }
}

/// Writes `report.md` with `claims`, each NOT RUN when only `k` of the profile's `n` repeats
/// ran (`(k, n)` = `repeats`): a claim about the whole protocol is not checked on part of it.
/// Returns the checked claims (those that go into `claims.json` and the outcome).
pub fn finish_gated(
    dir: &Path,
    title: &str,
    args: &ReproduceArgs,
    body: &str,
    claims: Vec<Claim>,
    (k, n): (usize, usize),
    seconds: f64,
) -> anyhow::Result<Vec<Claim>> {
    let why = (k < n).then(|| {
        format!("not run: needs all {n} repeats of the profile ({k} ran, `--repeats {k}`)")
    });
    let rows: Vec<(Claim, Option<String>)> = claims.into_iter().map(|c| (c, why.clone())).collect();
    write_report_rows(dir, title, args, body, &rows, seconds)?;
    Ok(rows
        .into_iter()
        .filter(|(_, w)| w.is_none())
        .map(|(c, _)| c)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct R {
        #[serde(with = "nan_f64")]
        a: f64,
        #[serde(with = "nan_vec")]
        v: Vec<f64>,
    }

    /// Non-finite values survive a job file (serde_json alone would write `null`), finite ones
    /// come back bit for bit.
    #[test]
    fn numbers_round_trip_through_a_job_file_bit_for_bit() {
        let vals = [
            0.1 + 0.2,
            -0.0,
            f64::MIN_POSITIVE / 3.0,
            1e300,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        let r = R {
            a: f64::NAN,
            v: vals.to_vec(),
        };
        let text = serde_json::to_string(&r).unwrap();
        let back: R = serde_json::from_str(&text).unwrap();
        assert!(back.a.is_nan());
        for (x, y) in vals.iter().zip(&back.v) {
            assert!(
                x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
                "{x} {y}"
            );
        }
        assert!(serde_json::from_str::<R>(r#"{"a":"nan","v":[]}"#).is_err());
    }

    /// The store loads a job whose key matches, refuses one whose key differs (naming the
    /// file and the field), and a disabled store runs every job.
    #[test]
    fn store_loads_matching_jobs_and_refuses_changed_keys() {
        let out = std::env::temp_dir().join(format!("sp-ch8-jobs-{}", std::process::id()));
        let args = ReproduceArgs::smoke("ch8", Some("e1"), 5, &out);
        let jobs: Vec<JobId> = (0..5)
            .map(|i| JobId {
                stem: stem(&["j", &i.to_string()]),
                key: serde_json::json!({"i": i, "size": 3}),
            })
            .collect();
        let order: Vec<usize> = (0..5).rev().collect();
        let runs = AtomicUsize::new(0);
        let work = |i: usize| -> anyhow::Result<f64> {
            runs.fetch_add(1, Ordering::SeqCst);
            Ok((i as f64).sqrt() / 3.0)
        };
        {
            let store = Store::open(&args, "t", "", true).unwrap();
            let done = store
                .run_all(&jobs, &order, |_| Ok(()), |_, i| work(i), || {})
                .unwrap();
            assert_eq!(runs.load(Ordering::SeqCst), 5);
            assert!(done.iter().all(|d| !d.loaded && d.cpu_s.is_some()));
            let vals: Vec<f64> = done.iter().map(|d| d.result).collect();
            assert_eq!(
                vals,
                (0..5).map(|i| (i as f64).sqrt() / 3.0).collect::<Vec<_>>()
            );
        }
        let dir = out.join("ch8/t/jobs/smoke-seed5");
        // Job 2 lost (a killed process), a stray temporary file left behind.
        std::fs::remove_file(dir.join("j__2.json")).unwrap();
        std::fs::write(dir.join("j__2.json.tmp"), "{").unwrap();
        // Job 3's stored result changed by hand: loading (not rerunning) shows it.
        let p3 = dir.join("j__3.json");
        let mut f: Value = serde_json::from_str(&std::fs::read_to_string(&p3).unwrap()).unwrap();
        f["result"] = serde_json::json!(42.5);
        std::fs::write(&p3, f.to_string()).unwrap();
        {
            let store = Store::open(&args, "t", "", true).unwrap();
            let done = store
                .run_all(&jobs, &order, |_| Ok(()), |_, i| work(i), || {})
                .unwrap();
            assert_eq!(runs.load(Ordering::SeqCst), 6, "only job 2 reran");
            assert_eq!(done[3].result, 42.5);
            assert!(done[3].loaded && !done[2].loaded);
            assert_eq!(done[2].result, 2f64.sqrt() / 3.0);
        }
        // A changed setting in the key is an error naming the file and the field.
        let mut changed = jobs.clone();
        changed[1].key["size"] = serde_json::json!(4);
        let store = Store::open(&args, "t", "", true).unwrap();
        let e = format!(
            "{:#}",
            store
                .run_all(&changed, &order, |_| Ok(()), |_, i| work(i), || {})
                .unwrap_err()
        );
        assert!(e.contains("j__1.json") && e.contains("size"), "{e}");
        assert!(e.contains("file has 3, this run has 4"), "{e}");
        drop(store);
        // Disabled: nothing loaded, everything runs.
        let off = Store::open(&args, "t", "", false).unwrap();
        let before = runs.load(Ordering::SeqCst);
        off.run_all(&changed, &order, |_| Ok(()), |_, i| work(i), || {})
            .unwrap();
        assert_eq!(runs.load(Ordering::SeqCst), before + 5);
        std::fs::remove_dir_all(&out).ok();
    }

    /// A job's nested rayon loops run on the job's own thread (so that thread's CPU clock is
    /// the job's cost), even with several jobs side by side; results come back in job order.
    #[test]
    fn nested_parallel_work_stays_on_the_jobs_thread() {
        use rayon::prelude::*;
        let out = std::env::temp_dir().join(format!("sp-ch8-jobs-cpu-{}", std::process::id()));
        let args = ReproduceArgs::smoke("ch8", Some("e1"), 5, &out);
        let store = Store::open(&args, "t", "", false).unwrap();
        let jobs: Vec<JobId> = (0..4)
            .map(|i| JobId {
                stem: format!("j{i}"),
                key: Value::Null,
            })
            .collect();
        let done = store
            .run_all(
                &jobs,
                &[3, 1, 0, 2],
                |_| Ok(()),
                |_, i| {
                    let me = format!("{:?}", std::thread::current().id());
                    let seen: std::collections::BTreeSet<String> = (0..10_000u64)
                        .into_par_iter()
                        .map(|_| format!("{:?}", std::thread::current().id()))
                        .collect();
                    anyhow::ensure!(seen.len() == 1 && seen.contains(&me), "{me} {seen:?}");
                    Ok(i)
                },
                || {},
            )
            .unwrap();
        assert_eq!(
            done.iter().map(|d| d.result).collect::<Vec<_>>(),
            [0, 1, 2, 3]
        );
        assert!(done.iter().all(|d| d.cpu_s.is_none_or(|c| c >= 0.0)));
    }

    #[test]
    fn prefix_repeats_refuses_more_than_the_profile() {
        let out = std::env::temp_dir();
        let mut args = ReproduceArgs::smoke("ch8", Some("e2"), 5, &out);
        assert_eq!(prefix_repeats(&args, "e2", 3).unwrap(), 3);
        args.repeats = Some(2);
        assert_eq!(prefix_repeats(&args, "e2", 3).unwrap(), 2);
        args.repeats = Some(4);
        let e = prefix_repeats(&args, "e2", 3).unwrap_err().to_string();
        assert!(
            e.contains("--repeats 4") && e.contains("3 of ch8 e2"),
            "{e}"
        );
        assert_eq!(of_n(2, 3), "2 of 3");
        assert_eq!(of_n(3, 3), "3");
    }
}
