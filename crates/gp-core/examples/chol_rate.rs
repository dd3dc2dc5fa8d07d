//! Cholesky vs GEMM rate on this machine (diagnostic for docs/performance-gp.md).
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{
    cholesky_in_place, cholesky_in_place_scratch, LltParams,
};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{matmul as tri_matmul, BlockStructure};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, Par, Spec};
use std::time::Instant;

fn spd(n: usize) -> Mat<f64> {
    let mut s = 1u64;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let b = Mat::from_fn(n, 64, |_, _| next());
    let mut a = &b * b.transpose();
    for i in 0..n {
        a[(i, i)] += 1.0;
    }
    a
}

/// CPU seconds of all threads of this process (from /proc/self/task/*/schedstat, ns).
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

/// Best (wall, cpu) over `reps` runs.
fn best<F: FnMut()>(reps: usize, mut f: F) -> (f64, f64) {
    let (mut t, mut c) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..reps {
        let (s, c0) = (Instant::now(), cpu_time());
        f();
        t = t.min(s.elapsed().as_secs_f64());
        c = c.min(cpu_time() - c0);
    }
    (t, c)
}

fn faer_llt(a: MatMut<'_, f64>, bs: usize, rt: usize, par: Par) {
    let n = a.nrows();
    let mut p: Spec<LltParams, f64> = Default::default();
    if bs > 0 {
        p.block_size = bs;
        p.recursion_threshold = rt;
    }
    let mut buf = MemBuffer::new(cholesky_in_place_scratch::<f64>(n, par, p));
    cholesky_in_place(a, Default::default(), par, MemStack::new(&mut buf), p).unwrap();
}

fn left_looking(mut a: MatMut<'_, f64>, nb: usize, par: Par) {
    let n = a.nrows();
    let mut j = 0;
    while j < n {
        let b = nb.min(n - j);
        let (left, mut right) = a.rb_mut().split_at_col_mut(j);
        let left = left.rb();
        let lj = left.subrows(j, b);
        let lbelow = left.subrows(j + b, n - j - b);
        let mut col = right.rb_mut().subcols_mut(0, b);
        let (mut diag, mut below) = col.rb_mut().subrows_mut(j, n - j).split_at_row_mut(b);
        if j > 0 {
            tri_matmul(
                diag.rb_mut(),
                BlockStructure::TriangularLower,
                Accum::Add,
                lj,
                BlockStructure::Rectangular,
                lj.transpose(),
                BlockStructure::Rectangular,
                -1.0,
                par,
            );
            matmul(
                below.rb_mut(),
                Accum::Add,
                lbelow,
                lj.transpose(),
                -1.0,
                par,
            );
        }
        faer_llt(diag.rb_mut(), 0, 0, par);
        solve_lower_triangular_in_place(diag.rb(), below.rb_mut().transpose_mut(), par);
        j += b;
    }
}

fn right_looking(mut a: MatMut<'_, f64>, nb: usize, par: Par) {
    let n = a.nrows();
    let mut j = 0;
    while j < n {
        let b = nb.min(n - j);
        let (mut a00, _, mut a10, mut a11) = a
            .rb_mut()
            .subrows_mut(j, n - j)
            .subcols_mut(j, n - j)
            .split_at_mut(b, b);
        faer_llt(a00.rb_mut(), 0, 0, par);
        solve_lower_triangular_in_place(a00.rb(), a10.rb_mut().transpose_mut(), par);
        tri_matmul(
            a11.rb_mut(),
            BlockStructure::TriangularLower,
            Accum::Add,
            a10.rb(),
            BlockStructure::Rectangular,
            a10.rb().transpose(),
            BlockStructure::Rectangular,
            -1.0,
            par,
        );
        j += b;
    }
}

/// Column boundaries splitting the lower triangle of an m×m matrix into `pieces` parts of
/// (about) equal area, multiples of 8.
fn equal_area_cuts(m: usize, pieces: usize) -> Vec<usize> {
    let mut cuts = vec![0];
    for p in 1..pieces {
        // area right of c: (m-c)^2/2 = (1 - p/pieces) m^2/2
        let c = m as f64 * (1.0 - (1.0 - p as f64 / pieces as f64).sqrt());
        let c = ((c / 8.0).round() as usize * 8).min(m);
        if c > *cuts.last().unwrap() {
            cuts.push(c);
        }
    }
    if *cuts.last().unwrap() < m {
        cuts.push(m);
    }
    cuts
}

fn balanced(mut a: MatMut<'_, f64>, nb: usize, pieces: usize, tcopy: bool) {
    use rayon::prelude::*;
    let n = a.nrows();
    let mut j = 0;
    while j < n {
        let b = nb.min(n - j);
        let (mut a00, _, mut a10, mut a11) = a
            .rb_mut()
            .subrows_mut(j, n - j)
            .subcols_mut(j, n - j)
            .split_at_mut(b, b);
        faer_llt(a00.rb_mut(), 0, 0, Par::Seq);
        let m = n - j - b;
        if m == 0 {
            break;
        }
        // panel: rows of a10 in fixed chunks
        let l00 = a00.rb();
        let rows_per = 128usize;
        let mut chunks = Vec::new();
        let mut rest = a10.rb_mut();
        while rest.nrows() > rows_per {
            let (h, t) = rest.split_at_row_mut(rows_per);
            chunks.push(h);
            rest = t;
        }
        chunks.push(rest);
        chunks
            .into_par_iter()
            .for_each(|c| solve_lower_triangular_in_place(l00, c.transpose_mut(), Par::Seq));
        let a10 = a10.rb();
        let a10t = if tcopy {
            Some(a10.transpose().to_owned())
        } else {
            None
        };
        let a10t = a10t.as_ref().map(|t| t.as_ref()).unwrap_or(a10.transpose());
        let cuts = equal_area_cuts(m, pieces);
        let mut cols = Vec::new();
        let mut rest = a11.rb_mut();
        let mut start = 0;
        for w in cuts.windows(2) {
            let (h, t) = rest.split_at_col_mut(w[1] - w[0]);
            cols.push((start, h));
            start = w[1];
            rest = t;
        }
        cols.into_par_iter().for_each(|(c0, blk)| {
            let w = blk.ncols();
            let (_, rest) = blk.split_at_row_mut(c0);
            let (diag, below) = rest.split_at_row_mut(w);
            let lc = a10.subrows(c0, w);
            let lct = a10t.subcols(c0, w);
            tri_matmul(
                diag,
                BlockStructure::TriangularLower,
                Accum::Add,
                lc,
                BlockStructure::Rectangular,
                lct,
                BlockStructure::Rectangular,
                -1.0,
                Par::Seq,
            );
            matmul(
                below,
                Accum::Add,
                a10.subrows(c0 + w, m - c0 - w),
                lct,
                -1.0,
                Par::Seq,
            );
        });
        j += b;
    }
}

fn main() {
    let par = match std::env::var("SEQ") {
        Ok(_) => Par::Seq,
        Err(_) => faer::get_global_parallelism(),
    };
    println!("par {par:?}");
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let sizes = if sizes.is_empty() {
        vec![2000, 4000]
    } else {
        sizes
    };
    for &n in &sizes {
        let a = spd(n);
        let reps = if n > 3000 { 3 } else { 5 };
        let mut out = Mat::<f64>::zeros(n, n);
        let gf = 2.0 * (n as f64).powi(3) / 1e9;
        let (t, c) = best(reps, || {
            matmul(
                out.as_mut(),
                Accum::Replace,
                a.as_ref(),
                a.as_ref().transpose(),
                1.0,
                par,
            )
        });
        println!(
            "n={n} gemm ABt wall {t:.3}s {:.1} GF/s cpu {c:.3}s {:.1} GF/cpu-s",
            gf / t,
            gf / c
        );
        let b = a.clone();
        let (t, c) = best(reps, || {
            matmul(
                out.as_mut(),
                Accum::Replace,
                a.as_ref(),
                b.as_ref(),
                1.0,
                par,
            )
        });
        println!(
            "n={n} gemm AB  wall {t:.3}s {:.1} GF/s cpu {c:.3}s {:.1} GF/cpu-s",
            gf / t,
            gf / c
        );
        let cf = (n as f64).powi(3) / 3.0;
        let mut reference = a.clone();
        faer_llt(reference.as_mut(), 0, 0, par);
        let mut w = a.clone();
        let (t, _) = best(reps, || {
            w.copy_from(&a);
        });
        println!("n={n} copy {:.4}s", t);
        let mut run = |name: &str, f: &dyn Fn(MatMut<'_, f64>)| {
            let (t, c) = best(reps, || {
                w.copy_from(&a);
                f(w.as_mut());
            });
            let mut err: f64 = 0.0;
            for c in 0..n {
                for r in c..n {
                    err = err.max((w[(r, c)] - reference[(r, c)]).abs());
                }
            }
            println!("n={n} {name:<22} wall {t:.3}s {:.1} GF/s cpu {c:.3}s {:.1} GF/cpu-s (incl. copy) maxdiff {err:.1e}", cf / t / 1e9, cf / c / 1e9);
        };
        run("faer default", &|m| faer_llt(m, 0, 0, par));
        run("gp-core llt_in_place", &|mut m| {
            let (l, _) =
                gp_core::cholesky_with_jitter(m.to_owned(), gp_core::JitterPolicy::none()).unwrap();
            m.copy_from(&l);
        });
        if std::env::var("ALL").is_ok() {
            for (nb, pc) in [(128, 4), (256, 4), (256, 8), (384, 4)] {
                run(&format!("balanced nb={nb} p={pc}"), &|m| {
                    balanced(m, nb, pc, false)
                });
                run(&format!("balanced nb={nb} p={pc} T"), &|m| {
                    balanced(m, nb, pc, true)
                });
            }
        }
        if std::env::var("ALL").is_ok() {
            for bs in [256, 512] {
                run(&format!("faer bs={bs} rt=64"), &|m| {
                    faer_llt(m, bs, 64, par)
                });
            }
            for nb in [256, 512] {
                run(&format!("left nb={nb}"), &|m| left_looking(m, nb, par));
                run(&format!("right nb={nb}"), &|m| right_looking(m, nb, par));
            }
        }
        run("faer default Seq", &|m| faer_llt(m, 0, 0, Par::Seq));
    }
}
