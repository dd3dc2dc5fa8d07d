//! EBO driver: determinism across thread counts, checkpoint/resume, bad input, and that it
//! optimises.

use bo_acquisition::{check_input, EvalError, Objective};
use ebo_ensemble::{BatchOptimizer, EboConfig, EboError, EboOptimizer, FStar, Local};

/// `f(x) = −Σ (x_j − c_j)²` on `[−1, 2]^d` (max 0 at c), optionally failing on a region.
struct Bowl {
    d: usize,
    fail_above: Option<f64>,
    nan_above: Option<f64>,
}

impl Objective for Bowl {
    fn name(&self) -> &str {
        "bowl"
    }
    fn dim(&self) -> usize {
        self.d
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        vec![(-1.0, 2.0); self.d]
    }
    fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
        check_input(self, x)?;
        if self.fail_above.is_some_and(|t| x[0] > t) {
            return Err(EvalError::Failed {
                name: "bowl".into(),
                reason: "simulated crash".into(),
            });
        }
        if self.nan_above.is_some_and(|t| x[0] > t) {
            return Ok(f64::NAN);
        }
        Ok(-x
            .iter()
            .enumerate()
            .map(|(j, v)| (v - 0.3 - 0.1 * j as f64).powi(2))
            .sum::<f64>())
    }
    fn optimum(&self) -> Option<f64> {
        Some(0.0)
    }
}

fn small_cfg(seed: u64) -> EboConfig {
    EboConfig {
        batch_size: 6,
        max_leaves: 8,
        split_threshold: 12,
        leaf_overlap: 0.02,
        noise_sd: 0.05,
        f_star: FStar::Known(0.2),
        opt_n: 60,
        local_max_evals: 15,
        gibbs_sweeps: 2,
        min_candidates_per_leaf: 4,
        seed,
        ..EboConfig::push14()
    }
}

fn seeded(opt: &mut EboOptimizer, obj: &Bowl, n: usize) {
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(77);
    for _ in 0..n {
        let x: Vec<f64> = (0..obj.d)
            .map(|_| -1.0 + 3.0 * rand::Rng::random::<f64>(&mut rng))
            .collect();
        let plain = Bowl {
            d: obj.d,
            fail_above: None,
            nan_above: None,
        };
        let y = plain.eval(&x).unwrap();
        opt.tell(&x, y).unwrap();
    }
}

#[test]
fn batch_is_identical_for_one_and_two_threads() {
    let obj = Bowl {
        d: 3,
        fail_above: None,
        nan_above: None,
    };
    let mut batches = Vec::new();
    for threads in [1, 2] {
        let mut opt = EboOptimizer::for_objective(&obj, small_cfg(1)).unwrap();
        seeded(&mut opt, &obj, 60);
        let exec = Local::with_threads(threads).unwrap();
        let mut all = Vec::new();
        for _ in 0..2 {
            let b = opt.ask_with(6, &exec).unwrap();
            for x in &b {
                opt.tell(x, obj.eval(x).unwrap()).unwrap();
            }
            all.push(b);
        }
        assert!(opt.state().timings.last().unwrap().n_leaves > 1);
        batches.push((all, opt.state().z.clone(), opt.state().k.clone()));
    }
    assert_eq!(batches[0], batches[1]);
}

/// A leaf above the parallel-candidate threshold (`PAR_CANDIDATES_MIN_N`: one partition cell
/// of 300 points): one thread scores the Gibbs candidates sequentially, two in parallel
/// (ch. 8 §3.11), and the batch, the synchronised `(z, k)` and the recorded Cholesky work are
/// the same. The work is a whole number of `n³/3` factorisations per leaf, at least the final
/// fit and at most one per candidate the chain scored; an old checkpoint without the fields
/// still loads.
#[test]
fn large_leaf_batch_and_cholesky_work_are_identical_for_one_and_two_threads() {
    use ebo_ensemble::gibbs::{chol_flops, PAR_CANDIDATES_MIN_N};
    let obj = Bowl {
        d: 3,
        fail_above: None,
        nan_above: None,
    };
    let n = 300;
    assert!(n >= PAR_CANDIDATES_MIN_N);
    let cfg = EboConfig {
        max_leaves: 2,
        split_threshold: 10_000,
        ..small_cfg(5)
    };
    let mut runs = Vec::new();
    for threads in [1, 2] {
        let mut opt = EboOptimizer::for_objective(&obj, cfg.clone()).unwrap();
        seeded(&mut opt, &obj, n);
        let b = opt
            .ask_with(6, &Local::with_threads(threads).unwrap())
            .unwrap();
        let t = opt.state().timings.last().unwrap().clone();
        assert_eq!(t.leaf_sizes, vec![n]);
        runs.push((
            b,
            opt.state().z.clone(),
            opt.state().k.clone(),
            t.leaf_chol_flops.clone(),
        ));
        assert_eq!(t.gibbs_chol_flops, t.leaf_chol_flops.iter().sum::<f64>());
        let count = t.leaf_chol_flops[0] / chol_flops(n);
        assert_eq!(count, count.round(), "whole factorisations");
        // Candidates per sweep and dimension: at most d labels + one empty, and 2W + 1 rates.
        let max_count = cfg.gibbs_sweeps * obj.d * (obj.d + 1 + 2 * cfg.k_window as usize + 1) + 1;
        assert!(
            count >= 1.0 && count <= max_count as f64,
            "{count} factorisations"
        );
        // The checkpoint of a build without the Cholesky counters still loads.
        let mut json = serde_json::to_value(opt.state()).unwrap();
        for t in json["timings"].as_array_mut().unwrap() {
            let t = t.as_object_mut().unwrap();
            assert!(
                t.remove("gibbs_chol_flops").is_some() && t.remove("leaf_chol_flops").is_some()
            );
        }
        let old: ebo_ensemble::EboState = serde_json::from_value(json).unwrap();
        let last = old.timings.last().unwrap();
        assert_eq!(
            (last.gibbs_chol_flops, last.leaf_chol_flops.len()),
            (0.0, 0)
        );
        assert_eq!(old.x, opt.state().x);
    }
    assert_eq!(runs[0], runs[1]);
}

/// A 2-D bowl that never fails, a fresh temporary folder named after `tag` and the checkpoint
/// path inside it.
fn checkpoint_case(tag: &str) -> (Bowl, std::path::PathBuf, std::path::PathBuf) {
    let obj = Bowl {
        d: 2,
        fail_above: None,
        nan_above: None,
    };
    let dir = std::env::temp_dir().join(format!("{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ckpt = dir.join("state.json");
    (obj, dir, ckpt)
}

#[test]
fn resume_continues_identically_and_keeps_every_observation() {
    let (obj, dir, ckpt) = checkpoint_case("ebo-ckpt");
    let cfg = small_cfg(2);
    // Uninterrupted: 4 iterations.
    let mut a = EboOptimizer::for_objective(&obj, cfg.clone()).unwrap();
    seeded(&mut a, &obj, 30);
    a.run(&obj, 4, 6, None, &mut |_| {}).unwrap();
    // Interrupted after 2 iterations and again in the middle of the 3rd batch.
    let mut b = EboOptimizer::for_objective(&obj, cfg.clone()).unwrap();
    seeded(&mut b, &obj, 30);
    let mut seen = Vec::new();
    b.run(&obj, 2, 6, Some(&ckpt), &mut |s| seen.push(s.iteration))
        .unwrap();
    assert_eq!(seen, vec![1, 2]);
    drop(b);
    let mut c = EboOptimizer::resume(&ckpt, &cfg, &obj.bounds()).unwrap();
    assert_eq!(c.state().iteration, 2);
    let batch = c.ask(6).unwrap();
    for x in &batch[..3] {
        c.tell(x, obj.eval(x).unwrap()).unwrap();
    }
    c.save(&ckpt).unwrap();
    drop(c);
    let mut d = EboOptimizer::resume(&ckpt, &cfg, &obj.bounds()).unwrap();
    let rest = d.ask(6).unwrap();
    assert_eq!(
        rest,
        batch[3..].to_vec(),
        "asking again returns the outstanding points"
    );
    assert_eq!(d.n_obs(), 30 + 12 + 3);
    d.run(&obj, 2, 6, Some(&ckpt), &mut |_| {}).unwrap();
    assert_eq!(d.state().iteration, 4);
    assert_eq!(d.state().x, a.state().x);
    assert_eq!(d.state().y, a.state().y);
    assert_eq!(d.n_obs(), 30 + 24);
    // A checkpoint from another configuration is refused, naming the field.
    let other = EboConfig {
        split_threshold: 13,
        ..cfg.clone()
    };
    let err = EboOptimizer::resume(&ckpt, &other, &obj.bounds()).unwrap_err();
    assert!(
        matches!(&err, EboError::CheckpointMismatch { field, .. } if field == "config.split_threshold"),
        "{err}"
    );
    let err = EboOptimizer::resume(&ckpt, &cfg, &[(0.0, 1.0); 2]).unwrap_err();
    assert!(matches!(err, EboError::CheckpointMismatch { .. }));
    std::fs::remove_dir_all(&dir).ok();
}

/// An optimiser that keeps the trait's default (no checkpoint format).
struct NoFormat(Vec<(Vec<f64>, f64)>);

impl BatchOptimizer for NoFormat {
    fn ask(&mut self, n: usize) -> ebo_ensemble::Result<Vec<Vec<f64>>> {
        Ok(vec![vec![0.5, 0.5]; n])
    }
    fn tell(&mut self, x: &[f64], y: f64) -> ebo_ensemble::Result<()> {
        self.0.push((x.to_vec(), y));
        Ok(())
    }
    fn tell_failure(&mut self, _: &[f64], _: &str) -> ebo_ensemble::Result<()> {
        Ok(())
    }
    fn n_obs(&self) -> usize {
        self.0.len()
    }
    fn best(&self) -> Option<(Vec<f64>, f64)> {
        self.0.iter().cloned().max_by(|a, b| a.1.total_cmp(&b.1))
    }
}

/// The same checkpoint through the object-safe [`BatchOptimizer`] interface (what the xtask
/// runner uses): a fresh EBO restored from an iteration-2 checkpoint finishes with the
/// uninterrupted run's observations; a differently configured one refuses it; an optimiser
/// without a checkpoint format (the trait's defaults) says so and is left unchanged.
#[test]
fn trait_checkpoint_and_restore_continue_the_run() {
    let (obj, dir, ckpt) = checkpoint_case("ebo-trait-ckpt");
    let cfg = small_cfg(5);
    let step = |opt: &mut dyn BatchOptimizer| {
        for x in opt.ask(6).unwrap() {
            opt.tell(&x, obj.eval(&x).unwrap()).unwrap();
        }
    };
    let mut a = EboOptimizer::for_objective(&obj, cfg.clone()).unwrap();
    seeded(&mut a, &obj, 30);
    for _ in 0..4 {
        step(&mut a);
    }
    let mut b = EboOptimizer::for_objective(&obj, cfg.clone()).unwrap();
    seeded(&mut b, &obj, 30);
    step(&mut b);
    step(&mut b);
    assert!(BatchOptimizer::checkpoint(&b, &ckpt).unwrap());
    drop(b);
    let mut c: Box<dyn BatchOptimizer> =
        Box::new(EboOptimizer::for_objective(&obj, cfg.clone()).unwrap());
    assert_eq!(c.n_obs(), 0);
    assert!(c.restore(&ckpt).unwrap());
    assert_eq!(c.n_obs(), 30 + 12);
    step(c.as_mut());
    step(c.as_mut());
    assert_eq!(c.n_obs(), a.n_obs());
    assert_eq!(c.best(), a.best());
    let other = EboConfig {
        split_threshold: 13,
        ..cfg.clone()
    };
    let mut d = EboOptimizer::for_objective(&obj, other).unwrap();
    let err = d.restore(&ckpt).unwrap_err();
    assert!(
        matches!(&err, EboError::CheckpointMismatch { field, .. } if field == "config.split_threshold"),
        "{err}"
    );
    assert_eq!(
        d.n_obs(),
        0,
        "a refused checkpoint leaves the optimiser unchanged"
    );
    let mut plain = NoFormat(Vec::new());
    plain.tell(&[0.5, 0.5], 1.0).unwrap();
    assert!(!plain.checkpoint(&dir.join("plain.json")).unwrap());
    assert!(!dir.join("plain.json").exists());
    assert!(!plain.restore(&ckpt).unwrap());
    assert_eq!(plain.n_obs(), 1);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_is_an_error_or_a_documented_recovery() {
    let obj = Bowl {
        d: 2,
        fail_above: Some(1.2),
        nan_above: None,
    };
    // Batch size 0.
    let mut opt = EboOptimizer::for_objective(&obj, small_cfg(3)).unwrap();
    let e = opt.ask(0).unwrap_err();
    assert!(e.to_string().contains("batch size"), "{e}");
    let e = EboOptimizer::for_objective(
        &obj,
        EboConfig {
            batch_size: 0,
            ..small_cfg(3)
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("batch_size"), "{e}");
    // More leaves than points: the tree stops early (no leaf above S), every candidate is fine.
    let mut opt = EboOptimizer::for_objective(
        &obj,
        EboConfig {
            max_leaves: 500,
            split_threshold: 2,
            ..small_cfg(3)
        },
    )
    .unwrap();
    seeded(&mut opt, &obj, 10);
    let b = opt.ask(6).unwrap();
    assert_eq!(b.len(), 6);
    assert!(opt.state().timings[0].n_leaves <= 10);
    // PBO with more leaves than points: empty leaves propose uniform candidates.
    let mut pbo = EboOptimizer::for_objective(
        &obj,
        EboConfig {
            max_leaves: 40,
            ..small_cfg(3)
        }
        .pbo(),
    )
    .unwrap();
    seeded(&mut pbo, &obj, 10);
    let b = pbo.ask(6).unwrap();
    assert_eq!(b.len(), 6);
    assert_eq!(pbo.state().timings[0].n_leaves, 40);
    assert!(pbo.state().timings[0].leaf_sizes.contains(&0));
    let boxes = pbo.state().fixed_boxes.clone().unwrap();
    for x in &b {
        pbo.tell(x, 0.0).unwrap();
    }
    pbo.ask(6).unwrap();
    assert_eq!(
        pbo.state().fixed_boxes.as_ref(),
        Some(&boxes),
        "PBO keeps its partition"
    );
    // An objective that fails on part of the batch: the rest is kept, failures recorded.
    let mut opt = EboOptimizer::for_objective(&obj, small_cfg(4)).unwrap();
    seeded(&mut opt, &obj, 20);
    opt.run(&obj, 3, 6, None, &mut |_| {}).unwrap();
    let st = opt.state();
    assert_eq!(st.iteration, 3);
    assert_eq!(
        st.y.len() + st.failures.len(),
        20 + 18,
        "no evaluation lost"
    );
    assert!(st
        .failures
        .iter()
        .all(|f| f.x[0] > 1.2 && f.reason.contains("simulated crash")));
    // NaN rewards: tell refuses them (nothing recorded), run records them as failures.
    let nan_obj = Bowl {
        d: 2,
        fail_above: None,
        nan_above: Some(0.5),
    };
    let mut opt = EboOptimizer::for_objective(&nan_obj, small_cfg(5)).unwrap();
    let e = opt.tell(&[0.0, 0.0], f64::NAN).unwrap_err();
    assert!(matches!(e, EboError::NonFinite { .. }), "{e}");
    assert_eq!(opt.n_obs(), 0);
    let e = opt.tell(&[0.0], 1.0).unwrap_err();
    assert!(matches!(e, EboError::DimensionMismatch { .. }));
    seeded(&mut opt, &obj, 20);
    opt.run(&nan_obj, 2, 6, None, &mut |_| {}).unwrap();
    let st = opt.state();
    assert!(st.y.iter().all(|v| v.is_finite()));
    assert_eq!(st.y.len() + st.failures.len(), 20 + 12);
    // Invalid settings name themselves.
    for (cfg, name) in [
        (
            EboConfig {
                leaf_overlap: -0.1,
                ..small_cfg(0)
            },
            "leaf_overlap",
        ),
        (
            EboConfig {
                noise_sd: f64::NAN,
                ..small_cfg(0)
            },
            "noise_sd",
        ),
        (
            EboConfig {
                initial_z: Some(vec![0, 0, 0]),
                ..small_cfg(0)
            },
            "z",
        ),
        (
            EboConfig {
                gibbs_sweeps: 0,
                ..small_cfg(0)
            },
            "gibbs_sweeps",
        ),
    ] {
        let e = EboOptimizer::for_objective(&obj, cfg).unwrap_err();
        assert!(e.to_string().contains(name), "{e}");
    }
    let e = EboOptimizer::new(vec![(0.0, 0.0)], small_cfg(0)).unwrap_err();
    assert!(e.to_string().contains("dimension 0"), "{e}");
}

#[test]
fn parity_flags_run_and_known_structure_is_kept_without_gibbs() {
    let obj = Bowl {
        d: 3,
        fail_above: None,
        nan_above: None,
    };
    for cfg in [
        EboConfig {
            warm_start: false,
            ..small_cfg(8)
        },
        EboConfig {
            filter: ebo_ensemble::FilterKind::Heuristic,
            ..small_cfg(8)
        },
        EboConfig {
            new_group_prior: ebo_ensemble::NewGroupPrior::Single,
            standardize_y: true,
            ..small_cfg(8)
        },
        EboConfig {
            gibbs_sweeps: 0,
            initial_z: Some(vec![0, 1, 1]),
            initial_k: Some(vec![4, 6, 8]),
            ..small_cfg(8)
        },
    ] {
        let mut opt = EboOptimizer::for_objective(&obj, cfg.clone()).unwrap();
        seeded(&mut opt, &obj, 40);
        opt.run(&obj, 2, 6, None, &mut |_| {}).unwrap();
        assert_eq!(opt.n_obs(), 52);
        if cfg.gibbs_sweeps == 0 {
            assert_eq!(opt.state().z.as_deref(), Some(&[0, 1, 1][..]));
            assert_eq!(opt.state().k.as_deref(), Some(&[4, 6, 8][..]));
        }
    }
}

#[test]
fn ebo_beats_random_search_on_a_bowl() {
    let obj = Bowl {
        d: 3,
        fail_above: None,
        nan_above: None,
    };
    let mut opt = EboOptimizer::for_objective(&obj, small_cfg(6)).unwrap();
    seeded(&mut opt, &obj, 40);
    let init_best = opt.best().unwrap().1;
    opt.run(&obj, 6, 6, None, &mut |_| {}).unwrap();
    let ebo_best = opt.best().unwrap().1;
    // Random search with the same 36 extra evaluations, averaged over 20 seeds.
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(5);
    let mut rs = 0.0;
    for _ in 0..20 {
        let mut b = f64::NEG_INFINITY;
        for _ in 0..36 {
            let x: Vec<f64> = (0..3)
                .map(|_| -1.0 + 3.0 * rand::Rng::random::<f64>(&mut rng))
                .collect();
            b = b.max(obj.eval(&x).unwrap());
        }
        rs += b.max(init_best) / 20.0;
    }
    assert!(
        ebo_best > rs,
        "EBO {ebo_best} vs random {rs} (init {init_best})"
    );
    assert!(ebo_best > -0.1, "EBO best {ebo_best}");
}

#[test]
fn run_logged_writes_one_history_line_per_iteration() {
    let obj = Bowl {
        d: 2,
        fail_above: Some(1.5),
        nan_above: None,
    };
    let dir = std::env::temp_dir().join(format!("ebo-hist-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let hist = dir.join("history.jsonl");
    std::fs::remove_file(&hist).ok();
    let mut opt = EboOptimizer::for_objective(&obj, small_cfg(5)).unwrap();
    seeded(&mut opt, &obj, 30);
    opt.run_logged(&obj, 3, 6, None, Some(&hist), &mut |_| {})
        .unwrap();
    let lines: Vec<ebo_ensemble::HistoryRecord> = std::fs::read_to_string(&hist)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    let st = opt.state();
    let mut prev_best = f64::NEG_INFINITY;
    for (i, r) in lines.iter().enumerate() {
        assert_eq!(r.iteration, i as u64 + 1);
        // Every point of a batch is either an observation or a logged failure.
        assert_eq!(r.n_obs + r.n_failures, 30 + 6 * (i + 1));
        let best = r.best.unwrap();
        assert!(best >= prev_best, "best must not decrease");
        prev_best = best;
        assert_eq!(r.n_leaves, st.timings[i].n_leaves);
        assert!(r.leaves_wall_s >= 0.0 && r.gibbs_cpu_s >= 0.0 && r.filter_s >= 0.0);
        // The leaf phase fitted non-empty leaves: the process CPU clock (Linux) saw that work.
        if cfg!(target_os = "linux") {
            assert!(r.leaves_cpu_s > 0.0, "leaf phase CPU {}", r.leaves_cpu_s);
        }
        assert!(r.max_leaf_size > 0);
    }
    let true_best = st.y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(lines[2].best, Some(true_best));
    // The batch best of the last iteration is the max of its observations.
    let n_before = st.timings[2].n_obs;
    let bb = st.y[n_before..]
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(lines[2].batch_best, Some(bb));
    std::fs::remove_dir_all(&dir).ok();
}
