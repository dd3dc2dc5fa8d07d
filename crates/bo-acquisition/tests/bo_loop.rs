//! The ask/tell loop end to end: finding optima, resuming after an interrupt bit for bit, the
//! hyperparameter regimes, the JSONL log and every bad input of issue 3.

use bo_acquisition::bo_loop::{AdditiveModel, EstTarget, RunFailure, StructureLearning};
use bo_acquisition::{
    run, AcqError, AcqOptimizerConfig, BoConfig, BoOptimizer, BoState, EvalError, HyperRegime,
    Method, Objective, ProblemSpec,
};
use std::sync::atomic::{AtomicUsize, Ordering};

/// `f(x) = −((x₀ − 0.3)² + (x₁ − 1.4)²)/2` on `[−1, 1] × [0, 2]`: maximum 0 at (0.3, 1.4).
/// Optionally fails (NaN or an error) at the `fail_at`-th evaluation.
struct Quadratic {
    calls: AtomicUsize,
    fail_at: Option<(usize, bool)>,
}

impl Quadratic {
    fn new() -> Self {
        Self {
            calls: AtomicUsize::new(0),
            fail_at: None,
        }
    }
}

impl Objective for Quadratic {
    fn name(&self) -> &str {
        "quadratic"
    }
    fn dim(&self) -> usize {
        2
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        vec![(-1.0, 1.0), (0.0, 2.0)]
    }
    fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
        bo_acquisition::check_input(self, x)?;
        let call = self.calls.fetch_add(1, Ordering::SeqCst);
        if let Some((at, nan)) = self.fail_at {
            if call == at {
                return if nan {
                    Ok(f64::NAN)
                } else {
                    Err(EvalError::Failed {
                        name: "quadratic".into(),
                        reason: "simulated crash".into(),
                    })
                };
            }
        }
        Ok(-((x[0] - 0.3).powi(2) + (x[1] - 1.4).powi(2)) / 2.0)
    }
    fn optimum(&self) -> Option<f64> {
        Some(0.0)
    }
}

fn config(method: Method) -> BoConfig {
    let mut c = BoConfig::new(method, 2);
    c.n_init = 3;
    c.seed = 7;
    c.n_candidates = 1000;
    c.optimizer = AcqOptimizerConfig {
        n_random: 1000,
        ..Default::default()
    };
    c.rff.n_features = 300;
    c.rff.optimizer.n_random = 300;
    c
}

#[test]
fn every_method_finds_the_optimum_of_a_quadratic() {
    for method in [
        Method::Ei,
        Method::Pi,
        Method::Ucb,
        Method::Est(EstTarget::Estimate),
        Method::Est(EstTarget::Known(0.0)),
        Method::MesGumbel { k: 10 },
        Method::MesExact { k: 3 },
        Method::MesRff { k: 2 },
    ] {
        // GP-UCB's theoretical λ_t (≈ 5–6 here) explores far more than the target-value
        // methods (ch. 6 §3, "a loose union-bound target"), so it gets a longer budget.
        // MES-R with K = 2 is a noisy target (two random-feature maxima, floored at
        // y_max + 0.1): over seeds 1–12 its best after 30 evaluations reached −5e-3 only 7
        // times (median ≈ −4e-3), after 40 evaluations every time (all ≥ −1.4e-3); so it
        // gets 40 too rather than a budget that passes by the luck of one seed.
        let budget = if matches!(method, Method::Ucb | Method::MesRff { .. }) {
            40
        } else {
            30
        };
        let obj = Quadratic::new();
        let state = run(&obj, config(method), budget).unwrap();
        assert_eq!(state.y.len(), budget);
        let best = state.y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        // Within 0.3% of the objective's range (−1.7..0) on the box.
        assert!(
            best > -5e-3,
            "{method:?}: best {best} after {budget} evaluations"
        );
        // The recommendation (argmax μ) is near the optimiser too.
        let opt = BoOptimizer::from_state(state, &ProblemSpec::of(&obj)).unwrap();
        let rec = opt.recommendation().unwrap();
        assert!(
            obj.eval(&rec).unwrap() > -1e-2,
            "{method:?}: recommendation {rec:?}"
        );
    }
}

fn json_round_trip(state: &BoState) -> BoState {
    serde_json::from_str(&serde_json::to_string(state).unwrap()).unwrap()
}

#[test]
fn an_interrupted_run_resumes_bit_for_bit() {
    for method in [Method::MesGumbel { k: 5 }, Method::Est(EstTarget::Estimate)] {
        let mut cfg = config(method);
        cfg.regime = HyperRegime::Slice {
            every: 3,
            n_samples: 2,
        };
        let obj = Quadratic::new();
        let straight = run(&obj, cfg.clone(), 10).unwrap();

        let spec = ProblemSpec::of(&obj);
        let mut opt = BoOptimizer::new(spec.clone(), cfg).unwrap();
        opt.run(&obj, 4).unwrap();
        // "Kill" the process: keep only the serialised state.
        let saved = json_round_trip(opt.state());
        drop(opt);
        let mut opt = BoOptimizer::from_state(saved, &spec).unwrap();
        opt.run(&obj, 2).unwrap();
        // Killed between ask and tell: the pending point survives and is asked again.
        let x = opt.ask().unwrap();
        let saved = json_round_trip(opt.state());
        let mut opt = BoOptimizer::from_state(saved, &spec).unwrap();
        assert_eq!(opt.ask().unwrap(), x);
        opt.tell(&x, obj.eval(&x).unwrap()).unwrap();
        opt.run(&obj, 3).unwrap();
        assert_eq!(opt.state(), &straight, "{method:?}: resumed run differs");
    }
}

#[test]
fn hyperparameter_regimes_refresh_on_schedule() {
    let obj = Quadratic::new();
    let mut cfg = config(Method::Ei);
    cfg.regime = HyperRegime::FitOnce { restarts: 2 };
    let mut opt = BoOptimizer::new(ProblemSpec::of(&obj), cfg.clone()).unwrap();
    opt.run(&obj, 2).unwrap();
    assert_eq!(opt.state().hypers[0].kernel, cfg.kernel);
    opt.run(&obj, 1).unwrap();
    let fitted = opt.state().hypers.clone();
    assert_ne!(
        fitted[0].kernel, cfg.kernel,
        "ML-II after the initial design"
    );
    opt.run(&obj, 3).unwrap();
    assert_eq!(opt.state().hypers, fitted, "H-once keeps them fixed");

    cfg.regime = HyperRegime::Slice {
        every: 2,
        n_samples: 3,
    };
    let dir = std::env::temp_dir().join(format!("bo-acq-log-{}.jsonl", std::process::id()));
    let _ = std::fs::remove_file(&dir);
    let mut opt = BoOptimizer::new(ProblemSpec::of(&obj), cfg)
        .unwrap()
        .with_log(&dir);
    opt.run(&obj, 8).unwrap();
    assert_eq!(opt.state().hypers.len(), 3);
    let text = std::fs::read_to_string(&dir).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 8);
    // Refreshed after the initial design (n = 3) and whenever (n − 3) mod 2 = 0.
    let refreshed: Vec<u64> = lines
        .iter()
        .filter(|l| l["hypers_refreshed"].as_bool().unwrap())
        .map(|l| l["n_obs"].as_u64().unwrap())
        .collect();
    assert_eq!(refreshed, vec![3, 5, 7]);
    assert!(lines[1]["recommendation"].is_null() && lines[5]["recommendation"].is_array());
    assert!(lines
        .iter()
        .all(|l| l["was_asked"].as_bool().unwrap() && l["select_time_s"].as_f64().is_some()));
    let _ = std::fs::remove_file(&dir);
}

#[test]
fn objective_failures_keep_every_evaluation() {
    for nan in [true, false] {
        let obj = Quadratic {
            calls: AtomicUsize::new(0),
            fail_at: Some((6, nan)),
        };
        let err: RunFailure = run(&obj, config(Method::MesGumbel { k: 3 }), 10).unwrap_err();
        match (&err.error, nan) {
            (AcqError::NonFinite { .. }, true)
            | (AcqError::Eval(EvalError::Failed { .. }), false) => {}
            (e, _) => panic!("unexpected error {e}"),
        }
        assert_eq!(
            err.state.y.len(),
            6,
            "the six evaluations before the failure are kept"
        );
        let pending = err
            .state
            .pending
            .clone()
            .expect("the failed point stays pending");
        // Resume: the same point is asked again and the run completes.
        let mut opt = BoOptimizer::from_state(*err.state, &ProblemSpec::of(&obj)).unwrap();
        let x = opt.ask().unwrap();
        assert_eq!(x, bo_acquisition::from_unit(&obj.bounds(), &pending));
        opt.run(&obj, 4).unwrap();
        assert_eq!(opt.n_obs(), 10);
    }
}

#[test]
fn bad_inputs_are_clear_errors() {
    let obj = Quadratic::new();
    let spec = ProblemSpec::of(&obj);
    let mut opt = BoOptimizer::new(spec.clone(), config(Method::Ei)).unwrap();
    opt.run(&obj, 4).unwrap();
    let before = opt.state().clone();
    // A point outside the box, a wrong length, a NaN observation: errors, nothing changes.
    let e = opt.tell(&[1.5, 1.0], 0.0).unwrap_err();
    assert!(matches!(e, AcqError::OutOfBounds { index: 0, .. }), "{e}");
    assert!(e.to_string().contains("x[0] = 1.5"), "{e}");
    assert!(matches!(
        opt.tell(&[0.5], 0.0),
        Err(AcqError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        opt.tell(&[0.5, 1.0], f64::NAN),
        Err(AcqError::NonFinite { .. })
    ));
    assert_eq!(opt.state(), &before);
    // A told point that was not asked is accepted (ask/tell allows user evaluations).
    opt.tell(&[0.0, 1.0], obj.eval(&[0.0, 1.0]).unwrap())
        .unwrap();
    assert_eq!(opt.n_obs(), 5);

    // Zero-width dimension.
    let flat = ProblemSpec {
        name: "flat".into(),
        bounds: vec![(0.0, 1.0), (2.0, 2.0)],
    };
    let e = BoOptimizer::new(flat, config(Method::Ei)).unwrap_err();
    assert!(e.to_string().contains("dimension 1 has zero width"), "{e}");
    // K = 0.
    for method in [
        Method::MesGumbel { k: 0 },
        Method::MesRff { k: 0 },
        Method::MesExact { k: 0 },
    ] {
        let e = BoOptimizer::new(spec.clone(), config(method)).unwrap_err();
        assert!(e.to_string().contains("K = 0"), "{e}");
    }
    // A state resumed on a different problem.
    let other = ProblemSpec {
        name: "quadratic".into(),
        bounds: vec![(-1.0, 1.0), (0.0, 3.0)],
    };
    let e = BoOptimizer::from_state(opt.state().clone(), &other).unwrap_err();
    assert!(matches!(e, AcqError::WrongProblem { .. }), "{e}");
    let renamed = ProblemSpec {
        name: "branin".into(),
        ..spec.clone()
    };
    assert!(BoOptimizer::from_state(opt.state().clone(), &renamed).is_err());
    // A kernel of the wrong dimension; non-positive noise.
    let mut c = config(Method::Ei);
    c.kernel = gp_core::SeArd::isotropic(1.0, 0.3, 3).unwrap();
    assert!(matches!(
        BoOptimizer::new(spec.clone(), c),
        Err(AcqError::DimensionMismatch { .. })
    ));
    let mut c = config(Method::Ei);
    c.noise_var = 0.0;
    assert!(BoOptimizer::new(spec, c).is_err());
}

/// `f(x) = g(x₀, x₁) + g(x₂ − 0.1, x₃ + 0.2)` on `[0, 1]⁴` with the non-separable
/// `g(a, b) = −((a − 0.4)² + (b − 0.5)² + (a − 0.4)(b − 0.5))`: additive over {0, 1}, {2, 3},
/// maximum 0 at (0.4, 0.5, 0.5, 0.3).
struct AdditiveQuad;

impl Objective for AdditiveQuad {
    fn name(&self) -> &str {
        "additive-quad"
    }
    fn dim(&self) -> usize {
        4
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 1.0); 4]
    }
    fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
        bo_acquisition::check_input(self, x)?;
        let g = |a: f64, b: f64| {
            let (u, v) = (a - 0.4, b - 0.5);
            -(u * u + v * v + u * v)
        };
        Ok(g(x[0], x[1]) + g(x[2] - 0.1, x[3] + 0.2))
    }
}

fn additive_config(method: Method, learning: StructureLearning, z: Vec<usize>) -> BoConfig {
    let mut c = BoConfig::new(method, 4);
    c.n_init = 4;
    c.seed = 3;
    c.n_candidates = 500;
    c.optimizer = AcqOptimizerConfig {
        n_random: 500,
        ..Default::default()
    };
    let mut add = AdditiveModel::known(z).unwrap();
    // Unit-cube quadratics: a long lengthscale (1/ℓ² = 2) and signal variance 1.
    add.hypers = gp_core::StructureHypers::shared(4, 4, 2.0, 1.0, 1e-6).unwrap();
    add.learning = learning;
    add.rff.n_features_total = 400;
    add.rff.optimizer.n_random = 300;
    c.additive = Some(add);
    c
}

#[test]
fn add_gp_variants_optimise_an_additive_function_per_group() {
    for method in [
        Method::Ucb,
        Method::Est(EstTarget::Estimate),
        Method::MesGumbel { k: 1 },
        Method::MesExact { k: 1 },
        Method::MesRff { k: 1 },
    ] {
        let cfg = additive_config(method, StructureLearning::Known, vec![0, 0, 1, 1]);
        let state = run(&AdditiveQuad, cfg, 25).unwrap();
        let best = state.y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!(best > -0.01, "{method:?}: best {best}");
        let opt = BoOptimizer::from_state(state, &ProblemSpec::of(&AdditiveQuad)).unwrap();
        let rec = opt.recommendation().unwrap();
        assert!(
            AdditiveQuad.eval(&rec).unwrap() > -0.02,
            "{method:?}: recommendation {rec:?}"
        );
    }
}

#[test]
fn structure_learning_runs_on_schedule_and_resumes_bit_for_bit() {
    let gibbs = StructureLearning::Gibbs {
        every: 4,
        rounds: 1,
        gibbs: gp_core::GibbsOptions {
            sweeps: 4,
            burn_in: 1,
            max_group_size: None,
            size_cap_from_sweep: 0,
            ..Default::default()
        },
    };
    let cfg = additive_config(Method::MesGumbel { k: 1 }, gibbs, vec![0, 1, 2, 3]);
    let spec = ProblemSpec::of(&AdditiveQuad);
    let dir = std::env::temp_dir().join(format!("bo-acq-add-log-{}.jsonl", std::process::id()));
    let _ = std::fs::remove_file(&dir);
    let mut opt = BoOptimizer::new(spec.clone(), cfg.clone())
        .unwrap()
        .with_log(&dir);
    opt.run(&AdditiveQuad, 6).unwrap();
    let saved = json_round_trip(opt.state());
    let mut opt = BoOptimizer::from_state(saved, &spec)
        .unwrap()
        .with_log(&dir);
    opt.run(&AdditiveQuad, 10).unwrap();
    let straight = run(&AdditiveQuad, cfg, 16).unwrap();
    assert_eq!(opt.state(), &straight, "resumed additive run differs");
    let text = std::fs::read_to_string(&dir).unwrap();
    let refreshed: Vec<u64> = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|l| l["hypers_refreshed"].as_bool().unwrap())
        .map(|l| l["n_obs"].as_u64().unwrap())
        .collect();
    assert_eq!(refreshed, vec![4, 8, 12, 16]);
    let s = opt.structure().unwrap();
    assert_eq!(s.z.len(), 4);
    assert!(opt.state().structure.is_some());
    let _ = std::fs::remove_file(&dir);

    // S-random: learnt once, at the end of the initial design, then fixed.
    let cfg = additive_config(
        Method::Ucb,
        StructureLearning::Random { n_candidates: 200 },
        vec![0, 1, 2, 3],
    );
    let mut opt = BoOptimizer::new(spec.clone(), cfg).unwrap();
    opt.run(&AdditiveQuad, 4).unwrap();
    let learnt = opt.state().structure.clone().expect("learnt after n_init");
    opt.run(&AdditiveQuad, 4).unwrap();
    assert_eq!(opt.state().structure.as_ref(), Some(&learnt));
}

#[test]
fn additive_bad_inputs_are_clear_errors() {
    let spec = ProblemSpec::of(&AdditiveQuad);
    let ok = additive_config(Method::Ucb, StructureLearning::Known, vec![0, 0, 1, 1]);
    let mut c = ok.clone();
    c.additive.as_mut().unwrap().z = vec![0, 0, 1];
    let e = BoOptimizer::new(spec.clone(), c).unwrap_err();
    assert!(matches!(e, AcqError::DimensionMismatch { .. }), "{e}");
    let mut c = ok.clone();
    c.additive.as_mut().unwrap().z = vec![0, 0, 1, 9];
    let e = BoOptimizer::new(spec.clone(), c).unwrap_err();
    assert!(e.to_string().contains("z[3] = 9"), "{e}");
    for method in [Method::Ei, Method::Pi, Method::Est(EstTarget::Known(1.0))] {
        let mut c = ok.clone();
        c.method = method;
        let e = BoOptimizer::new(spec.clone(), c).unwrap_err();
        assert!(e.to_string().contains("no Add-GP variant"), "{e}");
    }
    let mut c = ok.clone();
    c.method = Method::MesRff { k: 0 };
    assert!(BoOptimizer::new(spec.clone(), c)
        .unwrap_err()
        .to_string()
        .contains("K = 0"));
    let mut c = ok.clone();
    c.regime = HyperRegime::FitOnce { restarts: 1 };
    assert!(BoOptimizer::new(spec.clone(), c).is_err());
    let mut c = ok;
    c.additive.as_mut().unwrap().learning = StructureLearning::Random { n_candidates: 0 };
    assert!(BoOptimizer::new(spec, c).is_err());
}

#[test]
fn entropy_baselines_are_behind_their_feature() {
    let obj = Quadratic::new();
    let spec = ProblemSpec::of(&obj);
    if cfg!(feature = "entropy-baselines") {
        let e = BoOptimizer::new(spec.clone(), config(Method::Pes { k: 0 })).unwrap_err();
        assert!(e.to_string().contains("K = 0"), "{e}");
        for method in [Method::Pes { k: 3 }, Method::Es] {
            let mut cfg = config(method);
            cfg.entropy.pes_features = 300;
            cfg.entropy.es_samples = 300;
            cfg.entropy.es_pool = 300;
            cfg.entropy.es_representers = 30;
            cfg.entropy.es_y_nodes = 6;
            // Small candidate stages keep this dev-profile test fast.
            cfg.optimizer.n_random = 300;
            cfg.optimizer.max_evals = 30;
            cfg.rff.optimizer.n_random = 200;
            let state = run(&obj, cfg, 30).unwrap();
            let best = state.y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            // From −0.25 after the initial design; both explore corners now and then.
            assert!(best > -0.03, "{method:?}: best {best}");
        }
    } else {
        for method in [Method::Pes { k: 3 }, Method::Es] {
            let e = BoOptimizer::new(spec.clone(), config(method)).unwrap_err();
            assert!(e.to_string().contains("entropy-baselines"), "{e}");
        }
    }
}
