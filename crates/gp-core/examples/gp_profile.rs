//! Wall and CPU time of the gp-core hot paths at the bench sizes (diagnostic for
//! docs/performance-gp.md): fit, predict_many, one lml+gradient evaluation, ML-II.
use faer::Mat;
use gp_core::{
    fit_ml2, lml_and_grad_at, ExactGp, FitOptions, Kernel, Ml2Options, SeArd, Surrogate,
};
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn cpu_time() -> f64 {
    let mut ns = 0u64;
    for e in std::fs::read_dir("/proc/self/task").unwrap() {
        let p = e.unwrap().path().join("schedstat");
        if let Ok(s) = std::fs::read_to_string(p) {
            ns += s.split_whitespace().next().unwrap().parse::<u64>().unwrap();
        }
    }
    ns as f64 * 1e-9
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
        use gp_core::optim::{minimize_bounded, random_starts, LbfgsbOptions};
        let d = 6;
        for n in [200usize, 500] {
            let x = points(n, d, 9);
            let y = targets(&x);
            let k = SeArd::isotropic(1.0, 0.5, d).unwrap();
            let mut bounds = k.log_param_bounds();
            bounds.push((1e-6f64.ln(), 10f64.ln()));
            let mut x0 = k.log_params();
            x0.push(1e-2f64.ln());
            let mut starts = vec![x0];
            starts.extend(random_starts(&bounds, 5, 0).unwrap());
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
                    let mut f = |t: &[f64], g: &mut [f64]| match lml_and_grad_at(
                        &k,
                        x.as_ref(),
                        &y,
                        t,
                        FitOptions::default(),
                    ) {
                        Ok((l, gr)) if l.is_finite() => {
                            for (a, b) in g.iter_mut().zip(&gr) {
                                *a = -b;
                            }
                            -l
                        }
                        _ => f64::INFINITY,
                    };
                    let r = minimize_bounded(&mut f, s0, &bounds, &o).unwrap();
                    line += &format!(
                        " [{} it {} ev f={:.9} conv={}]",
                        r.iters, r.evals, r.f, r.converged
                    );
                }
                println!("{line}");
            }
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
