//! Per-job checkpoints of the ch. 6 runner (spec ch. 6 §6.1, §8; project standard: long runs
//! checkpoint their state so an interrupted run resumes and loses nothing).
//!
//! A job `(problem, method label, repeat)` of an experiment keeps two files in
//! `<out>/ch6/<exp>/jobs/<profile>-seed<seed>/`, both rewritten after every BO iteration through a temporary file
//! and a rename:
//!
//! * `<slug>.optimizer.json`: the optimiser's [`BoState`] (data, hyperparameter ensemble,
//!   recommendations, random-stream counter), from which [`BoOptimizer::from_state`] continues
//!   bit for bit;
//! * `<slug>.run.json`: a [`JobRecord`]: the job's [`Fingerprint`], the partial [`Trace`], its
//!   JSONL lines, the observation count, whether the job is complete, and the builds that ran
//!   its iterations.
//!
//! A complete job is kept (never deleted) and loaded instead of rerun by any later process
//! with the same settings; an incomplete one is resumed after its last iteration; a job file
//! whose fingerprint differs from the job's is an error naming the file and the field.

use super::common::Trace;
use crate::reproduce::table::write_atomic;
use anyhow::Context;
use bo_acquisition::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::PathBuf;

/// Everything that defines one job; a job file written for another fingerprint is refused.
/// (The build id is not part of it: any build may resume a job, and the record lists them.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fingerprint {
    /// `"e1"` … `"e6"`.
    pub experiment: String,
    /// `--seed`.
    pub master_seed: u64,
    /// `--profile` (smoke, quick, full).
    pub profile: String,
    /// Problem (table column) name.
    pub problem: String,
    /// Method (table row) label.
    pub method: String,
    /// Repeat index.
    pub repeat: usize,
    /// BO iterations `T`.
    pub iterations: usize,
    /// `|X̂|` and the random candidates of the optimisers.
    pub candidates: usize,
    /// Recommendation period.
    pub rec_every: usize,
    /// `--latent-variance`.
    pub latent_variance: bool,
    /// Observed without noise.
    pub noise_free: bool,
    /// Seed of the observation-noise stream.
    pub noise_seed: u64,
    /// The objective's known optimum, when it has one (tells apart objectives of one name,
    /// e.g. GP draws of another size).
    pub f_star: Option<f64>,
    /// The shared initial design (objective units).
    pub init: Vec<Vec<f64>>,
    /// The job's full configuration (method, kernel, regime, seed, optimisers, …).
    pub config: BoConfig,
    /// The code's [`results_revision`] of the job's experiment when the job ran. Absent in files written before it
    /// existed, which read as 0 (today's code), so they still match.
    #[serde(default)]
    pub results_revision: u32,
}

/// The revision of the code that computes the results of experiment `experiment`'s jobs,
/// kept in every job's [`Fingerprint`]: the settings alone do not tell a job run by older
/// code from one run by today's, so a finished job would otherwise be reused silently after a
/// change to its method. **Bump** an experiment's number in the commit that changes what any
/// of its jobs computes, i.e. the `x`, `y`, regret or recommendation sequence of some job for
/// the same settings: an acquisition or its sampling, the GP posterior or hyperparameter code,
/// an inner optimiser, an objective, the runner's seeds or noise streams (a change shared by
/// every experiment bumps every number). Do not bump it for changes that only move the
/// measured times, the reports or the file layout. Every job file of another revision is then
/// refused with an error naming it and both revisions. Per experiment, so that a change to one
/// objective keeps the finished jobs of the others.
///
/// History: 0 is the code of the records written before the field existed (up to session
/// 12). E3 1 (session 13): the NN objectives' Levenberg–Marquardt solve by Cholesky first and
/// on the Gram's lower triangle ([`bo_benchmarks::nn_tuning`]): the same steps to round-off,
/// so the trainings, scores and hence BO sequences may differ in the last bits. E3 2 (session
/// 14): the Jacobian written in closed form into faer's storage instead of candle tensors
/// (`Mlp::jacobian_into`; the softmax sums may round differently).
pub fn results_revision(experiment: &str) -> u32 {
    match experiment {
        "e3" => 2,
        _ => 0,
    }
}

/// The run file of a job (`<slug>.run.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JobRecord {
    /// What defines the job.
    pub fingerprint: Fingerprint,
    /// Whether every iteration ran (the job is loaded, not rerun).
    pub complete: bool,
    /// Observations the optimiser held when this record was written (checked against the
    /// optimiser file on resume).
    pub n_obs: usize,
    /// The trace of the iterations done, with the times measured by the process that ran each.
    pub trace: Trace,
    /// The `runs.jsonl` lines of the iterations done.
    pub log: Vec<Value>,
    /// Build ids of the processes that ran iterations of the job.
    pub builds: Vec<String>,
}

impl JobRecord {
    /// A job not started yet.
    pub fn fresh(fingerprint: Fingerprint) -> Self {
        Self {
            fingerprint,
            complete: false,
            n_obs: 0,
            trace: Trace::default(),
            log: Vec::new(),
            builds: Vec::new(),
        }
    }
}

/// Where a job came from in this process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// A complete job file, loaded.
    Loaded,
    /// An incomplete job file, continued after its last iteration.
    Resumed,
    /// No job file: run from the initial design.
    Fresh,
}

/// How many jobs of a suite were loaded, resumed and run from scratch.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct JobCounts {
    /// Loaded finished.
    pub loaded: usize,
    /// Resumed from a checkpoint.
    pub resumed: usize,
    /// Run from scratch.
    pub fresh: usize,
}

impl JobCounts {
    /// Counts one job.
    pub fn add(&mut self, o: Origin) {
        match o {
            Origin::Loaded => self.loaded += 1,
            Origin::Resumed => self.resumed += 1,
            Origin::Fresh => self.fresh += 1,
        }
    }
}

/// The job folder of an experiment and what all of its jobs share.
#[derive(Debug, Clone)]
pub struct JobStore {
    /// `<out>/ch6/<exp>/`.
    pub exp_dir: PathBuf,
    /// `"e1"` … `"e6"`.
    pub experiment: String,
    /// `--seed`.
    pub master_seed: u64,
    /// `--profile`, lower case.
    pub profile: String,
    /// `--latent-variance`.
    pub latent_variance: bool,
    /// This build's id (recorded, not checked).
    pub build: String,
    /// Test hook: stop every job once it has this many iterations, leaving it checkpointed
    /// and incomplete (as a killed process would); `None` in the experiments.
    pub stop_after: Option<usize>,
}

/// The two files of a job.
#[derive(Debug, Clone)]
pub struct JobFiles {
    /// `<slug>.optimizer.json`.
    pub optimizer: PathBuf,
    /// `<slug>.run.json`.
    pub run: PathBuf,
}

/// A file name for `(problem, method, repeat)`: ASCII letters, digits, `-` and `.` kept, every
/// other character `_` (the record's fingerprint names the job exactly).
pub fn slug(problem: &str, method: &str, repeat: usize) -> String {
    let clean = |s: &str| -> String {
        s.chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                    c
                } else {
                    '_'
                }
            })
            .collect()
    };
    format!("{}__{}__r{repeat}", clean(problem), clean(method))
}

/// The top-level fields of a [`Fingerprint`] in the order an error names them.
const FIELD_ORDER: &[&str] = &[
    "experiment",
    "master_seed",
    "profile",
    "problem",
    "method",
    "repeat",
    "iterations",
    "candidates",
    "rec_every",
    "latent_variance",
    "noise_free",
    "noise_seed",
    "f_star",
    "init",
    "config",
    "results_revision",
];

pub(super) use crate::reproduce::keys::{short, value_at};

/// The differing fields of two fingerprints (or set-up keys), top-level ones in
/// [`FIELD_ORDER`] ([`crate::reproduce::keys::diff_paths`]).
pub(super) fn diff_paths(expected: &Value, found: &Value, out: &mut Vec<String>, cap: usize) {
    crate::reproduce::keys::diff_paths(expected, found, FIELD_ORDER, out, cap);
}

impl JobStore {
    /// `<exp_dir>/jobs/<profile>-seed<seed>[-latent]/`: runs with another profile, master
    /// seed or variance mode keep their own jobs side by side (so switching `--profile` in one
    /// `--out` is not an error); a mismatch inside one folder means changed settings or code
    /// defaults.
    pub fn dir(&self) -> PathBuf {
        let latent = if self.latent_variance { "-latent" } else { "" };
        self.exp_dir
            .join("jobs")
            .join(format!("{}-seed{}{latent}", self.profile, self.master_seed))
    }

    /// The files of `(problem, method, repeat)`.
    pub fn files(&self, problem: &str, method: &str, repeat: usize) -> JobFiles {
        let s = slug(problem, method, repeat);
        let dir = self.dir();
        JobFiles {
            optimizer: dir.join(format!("{s}.optimizer.json")),
            run: dir.join(format!("{s}.run.json")),
        }
    }

    /// The job's record if its run file exists (`Ok(None)`: start from scratch). Errors: an
    /// unreadable file, and a fingerprint that differs from `fp` (naming the file, the fields
    /// and the fix).
    pub fn load(&self, files: &JobFiles, fp: &Fingerprint) -> anyhow::Result<Option<JobRecord>> {
        if !files.run.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&files.run)
            .with_context(|| format!("reading {}", files.run.display()))?;
        let raw: Value = serde_json::from_str(&text).with_context(|| {
            format!(
                "{} is not a ch6 job file (delete it to rerun the job)",
                files.run.display()
            )
        })?;
        let expected = serde_json::to_value(fp)?;
        let mut found = raw.get("fingerprint").cloned().unwrap_or(Value::Null);
        // A file from before the revision field reads as revision 0 (as `serde(default)`
        // loads it).
        if let Value::Object(o) = &mut found {
            o.entry("results_revision").or_insert(Value::from(0u32));
        }
        let file_revision = found.get("results_revision").and_then(Value::as_u64);
        if found.is_object() && file_revision != Some(u64::from(fp.results_revision)) {
            anyhow::bail!(
                "{} was computed by code of results revision {} but this build is at revision \
                 {} (results_revision(): a method's code changed since, so its results may \
                 differ). Delete that file (and its .optimizer.json) to rerun the job with this \
                 code, or use another --out",
                files.run.display(),
                short(found.get("results_revision")),
                fp.results_revision,
            );
        }
        let mut fields = Vec::new();
        diff_paths(&expected, &found, &mut fields, 6);
        if !fields.is_empty() {
            let first = &fields[0];
            anyhow::bail!(
                "{} was written for another job: its fingerprint differs from this run's in {} \
                 (first: file has {}, this run has {}). Delete that file (and its \
                 .optimizer.json) to rerun the job with these settings, or use another --out",
                files.run.display(),
                fields.join(", "),
                short(value_at(&found, first)),
                short(value_at(&expected, first)),
            );
        }
        let record: JobRecord = serde_json::from_value(raw).with_context(|| {
            format!(
                "{} is not a ch6 job file (delete it to rerun the job)",
                files.run.display()
            )
        })?;
        Ok(Some(record))
    }

    /// The optimiser state of a resumed job, checked against its record: the observation count
    /// must match (else a write was interrupted between the two files).
    pub fn load_state(&self, files: &JobFiles, record: &JobRecord) -> anyhow::Result<BoState> {
        let text = std::fs::read_to_string(&files.optimizer).with_context(|| {
            format!(
                "reading {} (the optimiser state of {}; delete both to rerun the job)",
                files.optimizer.display(),
                files.run.display()
            )
        })?;
        let state: BoState = serde_json::from_str(&text).with_context(|| {
            format!(
                "{} is not a BO state (delete it and {} to rerun the job)",
                files.optimizer.display(),
                files.run.display()
            )
        })?;
        anyhow::ensure!(
            state.y.len() == record.n_obs,
            "{} holds {} observations but {} says {} (a write was interrupted between the two \
             files): delete both to rerun this job from the start",
            files.optimizer.display(),
            state.y.len(),
            files.run.display(),
            record.n_obs
        );
        Ok(state)
    }

    /// Writes both files of a job (optimiser first, then the record; each atomically).
    pub fn save(
        &self,
        files: &JobFiles,
        state: &BoState,
        record: &JobRecord,
    ) -> anyhow::Result<()> {
        std::fs::create_dir_all(self.dir())
            .with_context(|| format!("creating {}", self.dir().display()))?;
        write_atomic(&files.optimizer, &serde_json::to_string(state)?)?;
        write_atomic(&files.run, &serde_json::to_string(record)?)
    }
}

/// A static cost rank of a method for the runner's schedule (longest jobs first,
/// [`crate::reproduce::workers::largest_first_isolated`]): its seconds per
/// selection in thesis Table 6.1 (ES 8.07, PES 100 15.24, MES-R 100 5.85, the others ≈ 0.1),
/// linear in `K` for PES and MES-R/MES-exact. Only the order matters, never the results.
pub fn cost_rank(m: &Method) -> f64 {
    match *m {
        Method::Es => 8.07,
        Method::Pes { k } => 0.05 + 0.152 * k as f64,
        Method::MesRff { k } => 0.07 + 0.058 * k as f64,
        Method::MesExact { k } => 0.1 + 0.01 * k as f64,
        Method::Est(_) => 0.15,
        Method::MesGumbel { .. } => 0.12,
        Method::Ucb | Method::Pi | Method::Ei => 0.08,
    }
}

/// The runner's schedule rank of a job (highest first): repeat-major, so that a run stopped
/// part-way (a session ends, the machine goes) leaves whole repeats, i.e. every row of the
/// table with the same number of repeats, instead of all repeats of the first rows and none
/// of the last; within a repeat the slow rows first ([`cost_rank`], at most ≈ 31 for PES 200,
/// far below the spacing of repeats). Only the order matters, never the results.
pub fn schedule_rank(m: &Method, repeat: usize) -> f64 {
    cost_rank(m) - 1e3 * repeat as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every job of repeat r runs before any of repeat r + 1; inside a repeat, the slow rows
    /// first.
    #[test]
    fn schedule_is_repeat_major_and_slow_rows_first_within_a_repeat() {
        let methods = [
            Method::Ei,
            Method::Pes { k: 200 },
            Method::MesGumbel { k: 100 },
        ];
        let mut jobs: Vec<(usize, usize)> =
            (0..3).flat_map(|m| (0..4).map(move |r| (m, r))).collect();
        jobs.sort_by(|a, b| {
            schedule_rank(&methods[b.0], b.1).total_cmp(&schedule_rank(&methods[a.0], a.1))
        });
        let repeats: Vec<usize> = jobs.iter().map(|j| j.1).collect();
        assert_eq!(repeats, [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3]);
        let first: Vec<usize> = jobs[..3].iter().map(|j| j.0).collect();
        assert_eq!(first, [1, 2, 0]);
    }

    /// Table 6.1's slow rows start first (PES 100, ES, MES-R 100, then PES 10 …), the cheap
    /// ones last in table order.
    #[test]
    fn schedule_starts_the_slow_rows_first() {
        let labels: Vec<String> = super::super::e1::methods()
            .iter()
            .map(|m| m.label().to_string())
            .collect();
        let methods: Vec<Method> = labels
            .iter()
            .map(|l| match l.as_str() {
                "UCB" => Method::Ucb,
                "PI" => Method::Pi,
                "EI" => Method::Ei,
                "EST" => Method::Est(EstTarget::Estimate),
                "ES" => Method::Es,
                l => {
                    let (name, k) = l.split_once(' ').expect("label with K");
                    let k = k.parse().expect("K");
                    match name {
                        "PES" => Method::Pes { k },
                        "MES-R" => Method::MesRff { k },
                        "MES-G" => Method::MesGumbel { k },
                        other => panic!("{other}"),
                    }
                }
            })
            .collect();
        // The runner's order: highest rank first, ties in table order (a stable sort).
        let mut idx: Vec<usize> = (0..methods.len()).collect();
        idx.sort_by(|&a, &b| cost_rank(&methods[b]).total_cmp(&cost_rank(&methods[a])));
        let order: Vec<&str> = idx.into_iter().map(|i| labels[i].as_str()).collect();
        assert_eq!(&order[..3], ["PES 100", "ES", "MES-R 100"]);
        assert_eq!(&order[3..5], ["PES 10", "MES-R 10"]);
        assert_eq!(order.last(), Some(&"EI"));
        assert_eq!(order.len(), labels.len());
    }

    #[test]
    fn diff_names_nested_fields_and_array_slots() {
        let a = serde_json::json!({"master_seed": 1, "config": {"n": 2, "k": [1.0, 2.0],
            "h": [{"a": 1}, {"a": 2}]}, "init": [[0.5]], "x": 3});
        let b = serde_json::json!({"master_seed": 2, "config": {"n": 2, "k": [1.0, 2.5],
            "h": [{"a": 1}, {"a": 3}]}, "init": [[0.5]], "y": 3});
        let mut out = Vec::new();
        diff_paths(&a, &b, &mut out, 10);
        // Top level in FIELD_ORDER (master_seed before config), then the rest by name.
        assert_eq!(out, ["master_seed", "config.h[1].a", "config.k", "x", "y"]);
        assert_eq!(value_at(&b, "config.h[1].a"), Some(&serde_json::json!(3)));
        assert_eq!(
            value_at(&b, "config.k"),
            Some(&serde_json::json!([1.0, 2.5]))
        );
        let mut none = Vec::new();
        diff_paths(&a, &a, &mut none, 10);
        assert!(none.is_empty());
    }

    /// A job store in a fresh temporary folder, with one job's fingerprint and files.
    fn store_with_job(name: &str) -> (JobStore, Fingerprint, JobFiles) {
        let dir = std::env::temp_dir().join(format!("sp-ch6j-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let store = JobStore {
            exp_dir: dir,
            experiment: "e1".into(),
            master_seed: 3,
            profile: "smoke".into(),
            latent_variance: false,
            build: "test".into(),
            stop_after: None,
        };
        let fp = Fingerprint {
            experiment: "e1".into(),
            master_seed: 3,
            profile: "smoke".into(),
            problem: "GP 3-D".into(),
            method: "EI".into(),
            repeat: 0,
            iterations: 2,
            candidates: 40,
            rec_every: 1,
            latent_variance: false,
            noise_free: false,
            noise_seed: 9,
            f_star: Some(1.5),
            init: vec![vec![0.25, 0.5, 0.75]],
            config: BoConfig::new(Method::Ei, 3),
            results_revision: results_revision("e1"),
        };
        let files = store.files("GP 3-D", "EI", 0);
        std::fs::create_dir_all(store.dir()).expect("job folder");
        (store, fp, files)
    }

    /// A complete record of `fp` with two iterations, as JSON.
    fn record_json(fp: &Fingerprint) -> Value {
        let mut rec = JobRecord::fresh(fp.clone());
        rec.complete = true;
        rec.n_obs = 3;
        rec.trace = Trace {
            best_init: 0.5,
            f_x: vec![0.75, 1.0],
            f_rec: vec![Some(0.75), Some(1.0)],
            select_s: vec![0.25, 0.5],
            update_s: vec![0.125, 0.0625],
            select_cpu_s: vec![Some(0.2), Some(0.4)],
            update_cpu_s: vec![Some(0.1), Some(0.05)],
            eval_cpu_s: vec![Some(0.01), Some(0.02)],
        };
        serde_json::to_value(&rec).expect("record")
    }

    /// A record written before `results_revision` and the CPU times existed (those fields
    /// removed from the JSON) still matches today's fingerprint and loads with no CPU times;
    /// one written with them round-trips them.
    #[test]
    fn records_without_revision_or_cpu_times_still_load() {
        let (store, fp, files) = store_with_job("old");
        let new = record_json(&fp);
        std::fs::write(&files.run, new.to_string()).unwrap();
        let rec = store.load(&files, &fp).expect("loads").expect("exists");
        assert_eq!(rec.trace.select_cpu_s, [Some(0.2), Some(0.4)]);
        assert_eq!(rec.trace.update_cpu_s, [Some(0.1), Some(0.05)]);
        assert_eq!(rec.trace.eval_cpu_s, [Some(0.01), Some(0.02)]);
        let mut old = new.clone();
        old["fingerprint"]
            .as_object_mut()
            .unwrap()
            .remove("results_revision")
            .expect("field written");
        for f in ["select_cpu_s", "update_cpu_s", "eval_cpu_s"] {
            old["trace"].as_object_mut().unwrap().remove(f).expect(f);
        }
        std::fs::write(&files.run, old.to_string()).unwrap();
        let rec = store.load(&files, &fp).expect("loads").expect("exists");
        assert_eq!(rec.fingerprint, fp);
        assert_eq!(rec.trace.select_s, [0.25, 0.5]);
        assert!(rec.trace.select_cpu_s.is_empty() && rec.trace.update_cpu_s.is_empty());
        assert!(rec.trace.eval_cpu_s.is_empty());
        std::fs::remove_dir_all(&store.exp_dir).ok();
    }

    /// A job file of another results revision is refused with an error naming the file and
    /// both revisions, whether the file says its revision (1 here, 0 in this build) or is an
    /// older file without the field, read as 0, met by a bumped build (1); the file is left
    /// as it was.
    #[test]
    fn another_results_revision_is_refused_naming_file_and_revisions() {
        let (store, fp, files) = store_with_job("revision");
        let current = fp.results_revision;
        let bumped = current + 1;
        let mut v = record_json(&fp);
        v["fingerprint"]["results_revision"] = bumped.into();
        std::fs::write(&files.run, v.to_string()).unwrap();
        let e = store.load(&files, &fp).unwrap_err().to_string();
        let name = files.run.display().to_string();
        assert!(e.contains(&name), "{e}");
        assert!(
            e.contains(&format!("results revision {bumped} "))
                && e.contains(&format!("at revision {current} ")),
            "{e}"
        );
        assert_eq!(
            std::fs::read_to_string(&files.run).unwrap(),
            v.to_string(),
            "file untouched"
        );
        // An old file (no field) met by a build whose revision was bumped.
        let mut old = record_json(&fp);
        old["fingerprint"]
            .as_object_mut()
            .unwrap()
            .remove("results_revision");
        std::fs::write(&files.run, old.to_string()).unwrap();
        let later = Fingerprint {
            results_revision: bumped,
            ..fp.clone()
        };
        let e = store.load(&files, &later).unwrap_err().to_string();
        assert!(e.contains(&name), "{e}");
        assert!(
            e.contains(&format!("results revision {current} "))
                && e.contains(&format!("at revision {bumped} ")),
            "{e}"
        );
        // The same file matches the build of its own revision.
        assert!(store.load(&files, &fp).expect("matches").is_some());
        std::fs::remove_dir_all(&store.exp_dir).ok();
    }

    #[test]
    fn slug_keeps_labels_apart_and_file_safe() {
        assert_eq!(slug("GP 3-D", "MES-G 100", 7), "GP_3-D__MES-G_100__r7");
        assert_ne!(slug("a", "PES 10", 0), slug("a", "PES 100", 0));
        assert!(!slug("x/y", "a\\b", 0).contains(['/', '\\']));
    }
}
