//! E1, E2, E3 and E8 accumulated over several processes through their job stores
//! ([`super::jobs`]): an interrupted run resumed, `--repeats` prefixes extended, and changed
//! settings refused, each compared with one uninterrupted run (smoke-sized profiles).

use super::{e1, e2e3, e8, Prof};
use crate::reproduce::{Profile, ReproduceArgs};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn out_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sp-ch8-acc-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn args(exp: &str, out: &Path) -> ReproduceArgs {
    ReproduceArgs::smoke("ch8", Some(exp), 17, out)
}

/// The lines of `runs.jsonl` without what a loaded job does not reproduce (its timings and
/// whether it was loaded).
fn run_values(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: Value = serde_json::from_str(l).unwrap();
            for k in ["cpu_s", "loaded", "seconds"] {
                v.as_object_mut().unwrap().remove(k);
            }
            v
        })
        .collect()
}

/// A CSV without its columns whose header names a timing (`seconds`).
fn csv_without_timings(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let rows: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    let keep: Vec<usize> = (0..rows[0].len())
        .filter(|&i| !rows[0][i].contains("seconds"))
        .collect();
    rows.iter()
        .map(|r| keep.iter().map(|&i| r[i].clone()).collect())
        .collect()
}

fn jobs_dir(out: &Path, exp: &str) -> PathBuf {
    out.join("ch8").join(exp).join("jobs/smoke-seed17")
}

fn job_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    v.sort();
    v
}

/// Copies `from`'s job files to `to` but every other one (a process killed part-way), with a
/// torn temporary file left behind; returns how many were kept.
fn copy_half(from: &Path, to: &Path) -> usize {
    std::fs::create_dir_all(to).unwrap();
    let files = job_files(from);
    let mut kept = 0;
    for (i, f) in files.iter().enumerate() {
        if i % 2 == 0 {
            std::fs::copy(f, to.join(f.file_name().unwrap())).unwrap();
            kept += 1;
        } else {
            let mut tmp = f.file_name().unwrap().to_os_string();
            tmp.push(".tmp");
            std::fs::write(to.join(tmp), "{\"key\":").unwrap();
        }
    }
    kept
}

fn e1_prof() -> Prof {
    let mut p = Prof::of(Profile::Smoke);
    p.e1_dims = vec![2, 4];
    p.e1_ns = vec![20, 40];
    p.e1_ns_alpha = vec![20];
    p.e1_repeats = 2;
    p.e1_sweeps = 6;
    p.e1_burn_in = 3;
    p
}

/// E1: a run that lost half of its chains (killed) and is run again loads the others, reruns
/// the lost ones and writes the tables of one uninterrupted run, which are also those of a
/// run without the store on one thread; a changed sampler setting in the same folder is an error naming the
/// job file and the field; `--repeats 1` marks its cells and leaves its claims NOT RUN.
#[test]
fn e1_interrupted_run_resumes_to_the_uninterrupted_tables() {
    let prof = e1_prof();
    let whole = out_dir("e1-whole");
    let claims_whole = e1::run_with(&args("e1", &whole), &prof, true).unwrap();
    let n_jobs = job_files(&jobs_dir(&whole, "e1")).len();
    // 2 D × 2 N × 2 repeats + 5 α × 1 N × 2 repeats.
    assert_eq!(n_jobs, 18);
    let resumed = out_dir("e1-resumed");
    let kept = copy_half(&jobs_dir(&whole, "e1"), &jobs_dir(&resumed, "e1"));
    let claims_resumed = e1::run_with(&args("e1", &resumed), &prof, true).unwrap();
    // Without the store, on one thread instead of the default pool's.
    let plain = out_dir("e1-plain");
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| e1::run_with(&args("e1", &plain), &prof, false))
        .unwrap();
    assert!(!jobs_dir(&plain, "e1").exists());
    for f in ["table8_1.csv", "table8_2.csv", "table8_3.csv"] {
        let w = std::fs::read_to_string(whole.join("ch8/e1").join(f)).unwrap();
        assert_eq!(
            std::fs::read_to_string(resumed.join("ch8/e1").join(f)).unwrap(),
            w,
            "{f}"
        );
        assert_eq!(
            std::fs::read_to_string(plain.join("ch8/e1").join(f)).unwrap(),
            w
        );
    }
    let w = run_values(&whole.join("ch8/e1"));
    assert_eq!(run_values(&resumed.join("ch8/e1")), w);
    assert_eq!(run_values(&plain.join("ch8/e1")), w);
    let ours = |c: &[crate::reproduce::Claim]| c.iter().map(|c| c.ours.clone()).collect::<Vec<_>>();
    assert_eq!(ours(&claims_resumed), ours(&claims_whole));
    let report = std::fs::read_to_string(resumed.join("ch8/e1/report.md")).unwrap();
    assert!(
        report.contains(&format!("{kept} loaded from"))
            && report.contains(&format!("{} run by this process", n_jobs - kept)),
        "{report}"
    );
    // Every lost chain was stored again.
    assert_eq!(job_files(&jobs_dir(&resumed, "e1")).len(), n_jobs);
    // A changed sampler setting: refused, naming a job file and the field.
    let mut more = prof.clone();
    more.e1_sweeps = 7;
    let e = format!(
        "{:#}",
        e1::run_with(&args("e1", &whole), &more, true).unwrap_err()
    );
    assert!(
        e.contains("jobs/smoke-seed17/") && e.contains(".json"),
        "{e}"
    );
    assert!(
        e.contains("gibbs.sweeps") && e.contains("file has 6, this run has 7"),
        "{e}"
    );
    // A variant flag has its own folder and runs.
    let sm = ReproduceArgs {
        split_merge: 1,
        repeats: Some(1),
        ..args("e1", &whole)
    };
    let checked = e1::run_with(&sm, &prof, true).unwrap();
    assert!(whole.join("ch8/e1/jobs/smoke-seed17-sm1").is_dir());
    // Only 1 of the 2 repeats: every cell says so, every claim is NOT RUN.
    assert!(checked.is_empty());
    let report = std::fs::read_to_string(whole.join("ch8/e1/report.md")).unwrap();
    assert_eq!(report.matches("| NOT RUN |").count(), 3, "{report}");
    assert!(
        report.contains("needs all 2 repeats of the profile (1 ran"),
        "{report}"
    );
    let t81 = std::fs::read_to_string(whole.join("ch8/e1/table8_1.csv")).unwrap();
    assert_eq!(t81.matches("(1 of 2 repeats)").count(), 4, "{t81}");
    for d in [whole, resumed, plain] {
        std::fs::remove_dir_all(d).ok();
    }
}

fn e2_prof() -> Prof {
    let mut p = Prof::of(Profile::Smoke);
    p.e2_dims = vec![4];
    p.e2_repeats = 2;
    p.e2_iterations = 6;
    p.e2_relearn = 3;
    p.e2_sweeps = 2;
    p.e2_acq_random = 40;
    p.e2_support = 40;
    p.e2_grid = [21, 5, 3, 3];
    p.e8_dims = vec![4];
    p.e8_functions = 2;
    p.e8_iterations = 4;
    p.e8_opt_n = 30;
    p.e8_local_evals = 4;
    p.e8_candidates = 50;
    p.e8_rff_features = 50;
    p.e3_repeats = 2;
    p.e3_iterations = 3;
    p.e3_sweeps = 2;
    p.e3_ml2_random = 5;
    p
}

/// E2 and E8: `--repeats 1` then a run of all repeats into the same `--out` (which loads the
/// first) give the tables and runs of one run of all repeats; the partial run marks its
/// repeat counts and leaves its claims NOT RUN.
#[test]
fn e2_e8_repeat_prefixes_accumulate_to_the_full_run() {
    let prof = e2_prof();
    type Runner = fn(&ReproduceArgs, &Prof, bool) -> anyhow::Result<Vec<crate::reproduce::Claim>>;
    for (exp, runner, arms) in [
        ("e2", e2e3::e2_with as Runner, 6usize),
        ("e8", e8::run_with as Runner, 4),
    ] {
        let parts = out_dir(&format!("{exp}-parts"));
        let first = ReproduceArgs {
            repeats: Some(1),
            ..args(exp, &parts)
        };
        let checked = runner(&first, &prof, true).unwrap();
        assert!(checked.is_empty(), "{exp}: {checked:?}");
        let dir = parts.join("ch8").join(exp);
        let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(
            report.contains("| NOT RUN |") && !report.contains("| PASS |"),
            "{report}"
        );
        assert!(!report.contains("| FAIL |"), "{report}");
        let summary = std::fs::read_to_string(dir.join("summary.csv")).unwrap();
        assert_eq!(summary.matches(",1 of 2,").count(), arms, "{summary}");
        assert_eq!(job_files(&jobs_dir(&parts, exp)).len(), arms);
        let claims_parts = runner(&args(exp, &parts), &prof, true).unwrap();
        let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(
            report.contains(&format!("{arms} loaded from"))
                && report.contains(&format!("{arms} run by this process")),
            "{report}"
        );
        let whole = out_dir(&format!("{exp}-whole"));
        let claims_whole = runner(&args(exp, &whole), &prof, true).unwrap();
        let wdir = whole.join("ch8").join(exp);
        assert_eq!(run_values(&dir), run_values(&wdir), "{exp}");
        assert_eq!(
            csv_without_timings(&dir.join("summary.csv")),
            csv_without_timings(&wdir.join("summary.csv"))
        );
        assert_eq!(
            std::fs::read_to_string(dir.join("curves.csv")).unwrap(),
            std::fs::read_to_string(wdir.join("curves.csv")).unwrap()
        );
        let ours = |c: &[crate::reproduce::Claim]| {
            c.iter()
                .map(|c| (c.claim.clone(), c.ours.clone()))
                .collect::<Vec<_>>()
        };
        assert!(!claims_whole.is_empty());
        assert_eq!(ours(&claims_parts), ours(&claims_whole), "{exp}");
        // More repeats than the profile has: an error before anything runs.
        let never = out_dir(&format!("{exp}-never"));
        let more = ReproduceArgs {
            repeats: Some(3),
            ..args(exp, &never)
        };
        let e = runner(&more, &prof, true).unwrap_err().to_string();
        assert!(e.contains("--repeats 3"), "{e}");
        assert!(!never.exists());
        std::fs::remove_dir_all(parts).ok();
        std::fs::remove_dir_all(whole).ok();
    }
}

/// E3: half of the runs lost and rerun give the uninterrupted run's results; the store off
/// gives them too.
#[test]
fn e3_interrupted_run_resumes_to_the_uninterrupted_results() {
    let prof = e2_prof();
    let whole = out_dir("e3-whole");
    e2e3::e3_with(&args("e3", &whole), &prof, true).unwrap();
    assert_eq!(job_files(&jobs_dir(&whole, "e3")).len(), 10);
    let resumed = out_dir("e3-resumed");
    copy_half(&jobs_dir(&whole, "e3"), &jobs_dir(&resumed, "e3"));
    e2e3::e3_with(&args("e3", &resumed), &prof, true).unwrap();
    let plain = out_dir("e3-plain");
    e2e3::e3_with(&args("e3", &plain), &prof, false).unwrap();
    let w = run_values(&whole.join("ch8/e3"));
    assert_eq!(w.len(), 10);
    assert_eq!(run_values(&resumed.join("ch8/e3")), w);
    assert_eq!(run_values(&plain.join("ch8/e3")), w);
    let curves = std::fs::read_to_string(whole.join("ch8/e3/curves.csv")).unwrap();
    assert_eq!(
        std::fs::read_to_string(resumed.join("ch8/e3/curves.csv")).unwrap(),
        curves
    );
    for d in [whole, resumed, plain] {
        std::fs::remove_dir_all(d).ok();
    }
}
