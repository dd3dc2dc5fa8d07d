//! `mpirun -n 2 ebo-mpi-check`: rank 0 proposes EBO batches with the MPI executor and with the
//! rayon executor for the same seed and state and exits non-zero unless they are identical.

use bo_acquisition::{check_input, EvalError, Objective};
use ebo_ensemble::mpi_exec::{stop_workers, worker_loop, MpiExecutor};
use ebo_ensemble::{BatchOptimizer, EboConfig, EboOptimizer, FStar, Local};
use mpi::traits::*;
use rand::{Rng, SeedableRng};

struct Bowl;
impl Objective for Bowl {
    fn name(&self) -> &str {
        "bowl"
    }
    fn dim(&self) -> usize {
        4
    }
    fn bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 1.0); 4]
    }
    fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
        check_input(self, x)?;
        Ok(-x.iter().map(|v| (v - 0.4) * (v - 0.4)).sum::<f64>())
    }
}

fn main() {
    let universe = mpi::initialize().expect("MPI initialises");
    let world = universe.world();
    if world.rank() != 0 {
        worker_loop(&world).expect("worker loop");
        return;
    }
    let cfg = EboConfig {
        batch_size: 8,
        max_leaves: 9,
        split_threshold: 15,
        leaf_overlap: 0.02,
        noise_sd: 0.05,
        f_star: FStar::Known(0.2),
        opt_n: 80,
        local_max_evals: 20,
        gibbs_sweeps: 2,
        min_candidates_per_leaf: 4,
        seed: 11,
        ..EboConfig::push14()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut base = EboOptimizer::for_objective(&Bowl, cfg).expect("config");
    for _ in 0..80 {
        let x: Vec<f64> = (0..4).map(|_| rng.random()).collect();
        base.tell(&x, Bowl.eval(&x).unwrap()).unwrap();
    }
    let mut a = base.clone();
    let mut b = base;
    let mpi_exec = MpiExecutor::new(&world);
    let local = Local::new();
    let mut ok = true;
    for it in 0..2 {
        let ba = a.ask_with(8, &mpi_exec).expect("MPI batch");
        let bb = b.ask_with(8, &local).expect("rayon batch");
        let leaves = a.state().timings.last().map(|t| t.n_leaves).unwrap_or(0);
        println!(
            "iteration {}: {leaves} leaves over {} ranks, batches equal: {}",
            it + 1,
            world.size(),
            ba == bb
        );
        ok &= ba == bb && a.state().z == b.state().z && a.state().k == b.state().k;
        for x in &ba {
            let y = Bowl.eval(x).unwrap();
            a.tell(x, y).unwrap();
            b.tell(x, y).unwrap();
        }
    }
    stop_workers(&world);
    if ok {
        println!("MPI batch == rayon batch");
    } else {
        eprintln!("MPI and rayon batches differ");
        std::process::exit(1);
    }
}
