//! Micro-benchmark: faer's in-place Cholesky vs a plain left-looking one at leaf sizes.
use faer::Mat;
use std::time::Instant;

fn naive(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let (left, right) = a.split_at_mut(j * n);
        let colj = &mut right[..n];
        for k in 0..j {
            let colk = &left[k * n..(k + 1) * n];
            let ljk = colk[j];
            if ljk != 0.0 {
                for i in j..n {
                    colj[i] -= ljk * colk[i];
                }
            }
        }
        let d = colj[j];
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let s = d.sqrt();
        colj[j] = s;
        let inv = 1.0 / s;
        for v in &mut colj[j + 1..] {
            *v *= inv;
        }
    }
    true
}

fn main() {
    for n in [30usize, 50, 100, 150] {
        let m = Mat::<f64>::from_fn(n, n, |i, j| {
            (-((i as f64 - j as f64).abs()) * 0.1).exp() + if i == j { 0.01 } else { 0.0 }
        });
        let reps = 200_000 / n;
        let t = Instant::now();
        let mut acc = 0.0;
        let mut buf = faer::dyn_stack::MemBuffer::new(
            faer::linalg::cholesky::llt::factor::cholesky_in_place_scratch::<f64>(
                n,
                faer::Par::Seq,
                Default::default(),
            ),
        );
        for _ in 0..reps {
            let mut a = m.clone();
            faer::linalg::cholesky::llt::factor::cholesky_in_place(
                a.as_mut(),
                Default::default(),
                faer::Par::Seq,
                faer::dyn_stack::MemStack::new(&mut buf),
                Default::default(),
            )
            .unwrap();
            acc += a[(n - 1, n - 1)];
        }
        let tf = t.elapsed().as_secs_f64() / reps as f64;
        let flat: Vec<f64> = (0..n * n).map(|k| m[(k % n, k / n)]).collect();
        let t = Instant::now();
        for _ in 0..reps {
            let mut a = flat.clone();
            naive(&mut a, n);
            acc += a[n * n - 1];
        }
        let tn = t.elapsed().as_secs_f64() / reps as f64;
        println!(
            "n={n}: faer {:.1} us, naive {:.1} us ({acc:.1})",
            tf * 1e6,
            tn * 1e6
        );
    }
}
