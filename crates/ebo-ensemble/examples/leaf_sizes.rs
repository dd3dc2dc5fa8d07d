//! Leaf sizes of the Mondrian partition (ch. 8 §3.2) on `n` uniform points in `d` dims, with
//! and without the overlap `ε`, and the implied Gibbs cost `Σ n_leaf³ × sweeps × candidates`
//! (ch. 8 §3.4: one Cholesky of `n_leaf³/3` flops per candidate):
//! `cargo run --release --example leaf_sizes -p ebo-ensemble -- [n d N_p S eps seeds]`.

use ebo_ensemble::mondrian::mondrian_partition;
use rand::{Rng, SeedableRng};

fn main() {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let get = |i: usize, def: f64| a.get(i).and_then(|s| s.parse().ok()).unwrap_or(def);
    let (n, d) = (get(0, 30000.0) as usize, get(1, 14.0) as usize);
    let (np, s, eps) = (get(2, 200.0) as usize, get(3, 150.0) as usize, get(4, 0.05));
    let seeds = get(5, 3.0) as u64;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let xs: Vec<Vec<f64>> = (0..n)
        .map(|_| (0..d).map(|_| rng.random()).collect())
        .collect();
    // Candidates per dimension and sweep: z step ≈ (#groups with room + 1), k step 2W+1 = 11.
    // Use 14 + 11 = 25 (upper end for D = 14) and 10 sweeps.
    let (sweeps, cands_per_dim) = (10.0, 25.0);
    for e in [0.0, eps] {
        for seed in 0..seeds {
            let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(100 + seed);
            let t0 = std::time::Instant::now();
            let leaves = mondrian_partition(&xs, d, np, s, e, &mut r);
            let secs = t0.elapsed().as_secs_f64();
            let mut sizes: Vec<usize> = leaves.iter().map(|l| l.points.len()).collect();
            sizes.sort_unstable();
            let tot: usize = sizes.iter().sum();
            let q = |p: f64| sizes[((sizes.len() - 1) as f64 * p) as usize];
            let cube: f64 = sizes.iter().map(|&m| (m as f64).powi(3)).sum();
            let flops = cube / 3.0 * sweeps * cands_per_dim * d as f64;
            let cut_dims: Vec<usize> = leaves
                .iter()
                .map(|l| {
                    l.lo.iter()
                        .zip(&l.hi)
                        .filter(|(a, b)| *b - *a < 1.0)
                        .count()
                })
                .collect();
            let min_w: Vec<f64> = leaves
                .iter()
                .map(|l| {
                    l.lo.iter()
                        .zip(&l.hi)
                        .map(|(a, b)| b - a)
                        .fold(1.0, f64::min)
                })
                .collect();
            println!(
                "eps={e} seed={seed}: {} leaves ({secs:.2}s) | size min {} p10 {} p50 {} p90 {} max {} mean {:.1} | Σn {} ({:.2}× n) | Σn³ {:.3e} → Gibbs ≈ {:.0} GFLOP | mean cut dims {:.1}, median min width {:.3}",
                leaves.len(), sizes[0], q(0.1), q(0.5), q(0.9), sizes[sizes.len() - 1],
                tot as f64 / sizes.len() as f64, tot, tot as f64 / n as f64, cube, flops / 1e9,
                cut_dims.iter().sum::<usize>() as f64 / leaves.len() as f64,
                { let mut m = min_w.clone(); m.sort_by(f64::total_cmp); m[m.len() / 2] }
            );
            if seed == 0 {
                let edges = [
                    0,
                    50,
                    100,
                    150,
                    200,
                    300,
                    400,
                    600,
                    800,
                    1200,
                    2000,
                    usize::MAX,
                ];
                let mut line = String::from("    histogram:");
                for w in edges.windows(2) {
                    let c = sizes.iter().filter(|&&m| m >= w[0] && m < w[1]).count();
                    if w[1] == usize::MAX {
                        line += &format!(" [{}+):{c}", w[0]);
                    } else {
                        line += &format!(" [{},{}):{c}", w[0], w[1]);
                    }
                }
                println!("{line}");
            }
        }
    }
}
