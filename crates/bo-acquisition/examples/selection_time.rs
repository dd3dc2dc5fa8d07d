//! Times one BO selection (MES-G with K = 100 and EI) on a 6-D problem with 50 observations
//! and 10 000 candidates: `cargo run --release -p bo-acquisition --example selection_time`.
//! (The criterion version is `benches/benches/acquisition.rs`.)

use bo_acquisition::{BoConfig, BoOptimizer, Method, ProblemSpec};
use rand::{Rng, SeedableRng};

fn main() {
    let d = 6;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let pts: Vec<Vec<f64>> = (0..50)
        .map(|_| (0..d).map(|_| rng.random()).collect())
        .collect();
    for method in [
        Method::MesGumbel { k: 100 },
        Method::MesGumbel { k: 1 },
        Method::Ei,
    ] {
        let spec = ProblemSpec {
            name: "smooth-6d".into(),
            bounds: vec![(0.0, 1.0); d],
        };
        let mut cfg = BoConfig::new(method, d);
        cfg.n_init = 50;
        cfg.noise_var = 1e-3;
        let mut opt = BoOptimizer::new(spec, cfg).expect("config");
        for p in &pts {
            let y = p
                .iter()
                .enumerate()
                .map(|(j, &v)| (3.0 * v + j as f64).sin())
                .sum();
            opt.tell(p, y).expect("tell");
        }
        let reps = 5;
        let start = std::time::Instant::now();
        for _ in 0..reps {
            let mut o = opt.clone();
            std::hint::black_box(o.ask().expect("ask"));
        }
        let ms = start.elapsed().as_secs_f64() * 1e3 / reps as f64;
        println!("{method:?}: {ms:.1} ms per selection");
    }
}
