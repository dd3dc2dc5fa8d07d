//! The ask/tell loop end to end: finding optima, resuming after an interrupt bit for bit, the
//! hyperparameter regimes, the JSONL log and every bad input of issue 3.

use bo_acquisition::bo_loop::{EstTarget, RunFailure};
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
        let budget = if method == Method::Ucb { 40 } else { 30 };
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
