//! Wall and CPU time of the gp-core hot paths at the bench sizes (diagnostic for
//! docs/performance-gp.md): fit, predict_many, one lml+gradient evaluation, ML-II.
use faer::Mat;
use gp_core::{
    fit_ml2, lml_and_grad_at, ExactGp, FitOptions, Kernel, Ml2Options, SeArd, Surrogate,
};
use rand::{Rng, SeedableRng};
use std::time::Instant;

/// Process CPU seconds (all threads), from the project's CPU clock.
fn cpu_time() -> f64 {
    gp_core::cpu_time::process_cpu_seconds().unwrap_or(f64::NAN)
}

fn time<T>(label: &str, reps: usize, mut f: impl FnMut() -> T) -> f64 {
    let (mut t, mut c) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..reps {
        let (s, c0) = (Instant::now(), cpu_time());
        std::hint::black_box(f());
        t = t.min(s.elapsed().as_secs_f64());
        c = c.min(cpu_time() - c0);
    }
    println!("{label:<40} wall {t:8.4}s  cpu {c:8.4}s");
    t
}

fn points(n: usize, d: usize, seed: u64) -> Mat<f64> {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    Mat::from_fn(n, d, |_, _| r.random::<f64>())
}

fn targets(x: &Mat<f64>) -> Vec<f64> {
    (0..x.nrows())
        .map(|i| {
            (0..x.ncols())
                .map(|j| (3.0 * x[(i, j)] + j as f64).sin())
                .sum()
        })
        .collect()
}

/// `−log p(y | X, η)` and its gradient at log-parameters `η` (`+∞` where it fails), the ML-II
/// objective as the optimiser sees it.
fn neg_lml<'a>(
    k: &'a SeArd,
    x: faer::MatRef<'a, f64>,
    y: &'a [f64],
) -> impl FnMut(&[f64], &mut [f64]) -> f64 + 'a {
    move |t, g| match lml_and_grad_at(k, x, y, t, FitOptions::default()) {
        Ok((l, gr)) if l.is_finite() => {
            for (a, b) in g.iter_mut().zip(&gr) {
                *a = -b;
            }
            -l
        }
        _ => f64::INFINITY,
    }
}

/// fit_ml2's box (kernel bounds and log σ² ∈ [log 1e-6, log 10]) and its 6 starts: the
/// kernel's own hyperparameters with σ² = 1e-2, and 5 uniform ones from `seed`.
fn ml2_box_and_starts(k: &SeArd, seed: u64) -> (Vec<(f64, f64)>, Vec<Vec<f64>>) {
    let mut bounds = k.log_param_bounds();
    bounds.push((1e-6f64.ln(), 10f64.ln()));
    let mut x0 = k.log_params();
    x0.push(1e-2f64.ln());
    let mut starts = vec![x0];
    starts.extend(gp_core::optim::random_starts(&bounds, 5, seed).unwrap());
    (bounds, starts)
}

fn main() {
    let what: Vec<String> = std::env::args().skip(1).collect();
    let has = |w: &str| what.is_empty() || what.iter().any(|a| a == w);
    if has("parts") {
        use faer::dyn_stack::{MemBuffer, MemStack};
        use faer::linalg::cholesky::llt::inverse::{inverse, inverse_scratch};
        use faer::Par;
        let d = 6;
        for n in [200usize, 500] {
            let x = points(n, d, 9);
            let y = targets(&x);
            let k = SeArd::isotropic(1.0, 0.5, d).unwrap();
            let gp = ExactGp::fit(k.clone(), x.as_ref(), &y, 1e-2, FitOptions::default()).unwrap();
            let l = gp.chol().to_owned();
            let mut w = Mat::<f64>::zeros(n, n);
            for par in [Par::Seq, faer::get_global_parallelism()] {
                let mut buf = MemBuffer::new(inverse_scratch::<f64>(n, par));
                time(&format!("inverse n={n} {par:?}"), 20, || {
                    inverse(w.as_mut(), l.as_ref(), par, MemStack::new(&mut buf))
                });
            }
            time(&format!("symmetrise naive n={n}"), 20, || {
                for j in 0..n {
                    for i in j + 1..n {
                        w[(j, i)] = w[(i, j)];
                    }
                }
            });
            time(&format!("contract n={n}"), 20, || {
                k.gram_grad_contract(x.as_ref(), w.as_ref())
            });
            time(&format!("gram n={n}"), 20, || k.gram(x.as_ref()));
            time(&format!("cholesky_with_jitter n={n}"), 20, || {
                gp_core::cholesky_with_jitter(w.clone(), Default::default())
            });
        }
    }
    if has("evals") {
        use gp_core::optim::{minimize_bounded, LbfgsbOptions};
        let d = 6;
        for n in [200usize, 500] {
            let x = points(n, d, 9);
            let y = targets(&x);
            let k = SeArd::isotropic(1.0, 0.5, d).unwrap();
            let (bounds, starts) = ml2_box_and_starts(&k, 0);
            for (pg, ft) in [
                (1e-5, 1e7 * f64::EPSILON),
                (1e-5, 1e-8),
                (1e-4, 1e7 * f64::EPSILON),
            ] {
                let o = LbfgsbOptions {
                    memory: 10,
                    max_iters: 100,
                    max_evals: 220,
                    pgtol: pg,
                    ftol: ft,
                };
                let mut line = format!("n={n} pgtol {pg:e} ftol {ft:e}:");
                for s0 in &starts {
                    let mut f = neg_lml(&k, x.as_ref(), &y);
                    let r = minimize_bounded(&mut f, s0, &bounds, &o).unwrap();
                    line += &format!(
                        " [{} it {} ev f={:.9} conv={}]",
                        r.iters, r.evals, r.f, r.converged
                    );
                    // The same start with the value-first line search (as fit_ml2 runs it).
                    let mut g_full = vec![0.0; s0.len()];
                    let mut f2 = |t: &[f64], g: Option<&mut [f64]>| {
                        let v = f(t, &mut g_full);
                        if let Some(g) = g {
                            g.copy_from_slice(&g_full);
                        }
                        v
                    };
                    let r = gp_core::optim::minimize_bounded_value_first(&mut f2, s0, &bounds, &o)
                        .unwrap();
                    line += &format!(
                        " vf[{} it {} ev {} grad f={:.9}]",
                        r.iters, r.evals, r.grad_evals, r.f
                    );
                }
                println!("{line}");
            }
        }
    }
    if what.iter().any(|a| a == "one") {
        // Five lml+gradient evaluations at the ML-II n = 500 size, for callgrind.
        let (d, n) = (6, 500);
        let x = points(n, d, 9);
        let y = targets(&x);
        let k = SeArd::isotropic(1.0, 0.5, d).unwrap();
        let mut p = k.log_params();
        p.push(1e-2f64.ln());
        for _ in 0..5 {
            std::hint::black_box(
                lml_and_grad_at(&k, x.as_ref(), &y, &p, FitOptions::default()).unwrap(),
            );
        }
    }
    if what.iter().any(|a| a == "vf") {
        // Eager vs value-first line search over several data sets: total value and gradient
        // evaluations of the 6 ML-II starts, and the best -lml each finds.
        use gp_core::optim::{minimize_bounded, minimize_bounded_value_first};
        let d = 6;
        for n in [200usize, 500] {
            let (mut e_tot, mut v_val, mut v_grad) = (0, 0, 0);
            for seed in 0..8u64 {
                let x = points(n, d, 100 + seed);
                let y: Vec<f64> = (0..n)
                    .map(|i| {
                        (0..d)
                            .map(|j| ((2.0 + seed as f64) * x[(i, j)] + j as f64).sin())
                            .sum::<f64>()
                            + 0.1 * (i as f64 * 0.7).cos()
                    })
                    .collect();
                let k = SeArd::isotropic(1.0, 0.5, d).unwrap();
                let (bounds, starts) = ml2_box_and_starts(&k, seed);
                let o = gp_core::optim::LbfgsbOptions {
                    memory: 10,
                    max_iters: 100,
                    max_evals: 220,
                    pgtol: 1e-5,
                    ftol: 1e7 * f64::EPSILON,
                };
                let mut f = neg_lml(&k, x.as_ref(), &y);
                let (mut best_e, mut best_v) = (f64::INFINITY, f64::INFINITY);
                for s0 in &starts {
                    let r = minimize_bounded(&mut f, s0, &bounds, &o).unwrap();
                    e_tot += r.evals;
                    best_e = best_e.min(r.f);
                    let mut g_full = vec![0.0; s0.len()];
                    let mut f2 = |t: &[f64], g: Option<&mut [f64]>| {
                        let v = f(t, &mut g_full);
                        if let Some(g) = g {
                            g.copy_from_slice(&g_full);
                        }
                        v
                    };
                    let r = minimize_bounded_value_first(&mut f2, s0, &bounds, &o).unwrap();
                    v_val += r.evals;
                    v_grad += r.grad_evals;
                    best_v = best_v.min(r.f);
                }
                println!("n={n} seed {seed}: best -lml eager {best_e:.6} value-first {best_v:.6}");
            }
            println!(
                "n={n}: eager {e_tot} full evaluations; value-first {v_val} values, {v_grad} gradients"
            );
        }
    }
    if has("ml2") {
        let d = 6;
        for n in [200usize, 500] {
            let x = points(n, d, 9);
            let y = targets(&x);
            let k = SeArd::isotropic(1.0, 0.5, d).unwrap();
            let mut p = k.log_params();
            p.push(1e-2f64.ln());
            time(&format!("lml_and_grad n={n}"), 20, || {
                lml_and_grad_at(&k, x.as_ref(), &y, &p, FitOptions::default()).unwrap()
            });
            time(&format!("fit n={n}"), 20, || {
                ExactGp::fit(k.clone(), x.as_ref(), &y, 1e-2, FitOptions::default()).unwrap()
            });
            let opts = Ml2Options {
                restarts: 5,
                ..Default::default()
            };
            time(&format!("fit_ml2 n={n} 5 restarts"), 3, || {
                fit_ml2(
                    k.clone(),
                    x.as_ref(),
                    &y,
                    1e-2,
                    FitOptions::default(),
                    &opts,
                )
                .unwrap()
            });
        }
    }
    if has("fp") {
        let d = 10;
        let cand = points(10_000, d, 6);
        for n in [1000usize, 2000, 4000] {
            let x = points(n, d, 7);
            let y = targets(&x);
            let k = SeArd::isotropic(1.0, 0.5, d).unwrap();
            let reps = if n == 4000 { 2 } else { 4 };
            time(&format!("gram n={n}"), reps, || k.gram(x.as_ref()));
            time(&format!("fit n={n}"), reps, || {
                ExactGp::fit(k.clone(), x.as_ref(), &y, 1e-2, FitOptions::default()).unwrap()
            });
            let gp = ExactGp::fit(k.clone(), x.as_ref(), &y, 1e-2, FitOptions::default()).unwrap();
            let mut out = Mat::zeros(n, 10_000);
            time(&format!("cross {n}x10000"), reps, || {
                k.cross(x.as_ref(), cand.as_ref(), out.as_mut())
            });
            time(&format!("predict_many n={n} m=10000"), reps, || {
                gp.predict_many(cand.as_ref()).unwrap()
            });
            if n == 2000 {
                let new_x = vec![0.37; d];
                time("append n=2000 (incl. clone)", 10, || {
                    let mut g = gp.clone();
                    g.append(&new_x, 0.5).unwrap();
                    g
                });
                time("clone n=2000", 10, || gp.clone());
                use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
                for par in [faer::Par::Seq, faer::get_global_parallelism()] {
                    let mut v = Mat::from_fn(n, 1, |i, _| (i as f64).sin());
                    time(&format!("one-column solve n=2000 {par:?}"), 20, || {
                        solve_lower_triangular_in_place(gp.chol(), v.as_mut(), par)
                    });
                }
            }
        }
    }
}
