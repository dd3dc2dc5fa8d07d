//! Leaf workers across MPI ranks (feature `mpi`; ch. 8 §3.11 and §8 "Distributed"), on the
//! `mpi` crate (rsmpi) over OpenMPI.
//!
//! Rank 0 runs the EBO driver: it grows the partition, sends every rank its share of the leaf
//! tasks (leaf `j` goes to rank `j mod size`, serialised [`LeafTask`]s), runs its own share on
//! its rayon pool, gathers the [`LeafResult`]s, and ends the iteration with one barrier; then it
//! synchronises and filters as on one machine. Each worker seeds itself from
//! `(seed, iteration, leaf)`, so the batch is the same as the rayon run's for any number of
//! ranks. Other ranks sit in [`worker_loop`] until rank 0 calls [`stop_workers`].

use crate::config::EboConfig;
use crate::error::{EboError, Result};
use crate::executor::{Executor, Local};
use crate::leaf::{LeafResult, LeafTask};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use serde::{Deserialize, Serialize};

#[derive(Serialize, Deserialize)]
enum Message {
    Work {
        config: Box<EboConfig>,
        d: usize,
        tasks: Vec<LeafTask>,
    },
    Stop,
}

type Reply = Vec<std::result::Result<LeafResult, String>>;

/// The MPI executor of rank 0.
pub struct MpiExecutor<'a> {
    world: &'a SimpleCommunicator,
    local: Local,
}

impl<'a> MpiExecutor<'a> {
    /// An executor over `world` (call on rank 0 only).
    pub fn new(world: &'a SimpleCommunicator) -> Self {
        Self {
            world,
            local: Local::new(),
        }
    }
}

fn encode<T: Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).expect("EBO messages serialise")
}

impl Executor for MpiExecutor<'_> {
    fn run_leaves(&self, tasks: &[LeafTask], cfg: &EboConfig, d: usize) -> Vec<Result<LeafResult>> {
        let size = self.world.size() as usize;
        let share = |r: usize| -> Vec<LeafTask> {
            tasks
                .iter()
                .enumerate()
                .filter(|(j, _)| j % size == r)
                .map(|(_, t)| t.clone())
                .collect()
        };
        for r in 1..size {
            let msg = Message::Work {
                config: Box::new(cfg.clone()),
                d,
                tasks: share(r),
            };
            self.world.process_at_rank(r as i32).send(&encode(&msg)[..]);
        }
        let mut out: Vec<Option<Result<LeafResult>>> = (0..tasks.len()).map(|_| None).collect();
        for (i, res) in self
            .local
            .run_leaves(&share(0), cfg, d)
            .into_iter()
            .enumerate()
        {
            out[i * size] = Some(res);
        }
        for r in 1..size {
            let (bytes, _) = self.world.process_at_rank(r as i32).receive_vec::<u8>();
            let reply: Reply = match serde_json::from_slice(&bytes) {
                Ok(v) => v,
                Err(e) => {
                    let n = share(r).len();
                    (0..n)
                        .map(|_| Err(format!("undecodable reply of rank {r}: {e}")))
                        .collect()
                }
            };
            for (i, res) in reply.into_iter().enumerate() {
                out[r + i * size] = Some(res.map_err(|reason| EboError::Numerical {
                    what: "MPI leaf worker",
                    reason,
                }));
            }
        }
        self.world.barrier();
        out.into_iter()
            .enumerate()
            .map(|(j, r)| {
                r.unwrap_or_else(|| {
                    Err(EboError::Numerical {
                        what: "MPI leaf worker",
                        reason: format!("no result for leaf {j}"),
                    })
                })
            })
            .collect()
    }
}

/// The loop of ranks ≥ 1: receive leaf tasks from rank 0, run them (rayon inside the rank),
/// send the results back, wait at the iteration's barrier; return on [`stop_workers`].
pub fn worker_loop(world: &SimpleCommunicator) -> Result<()> {
    let local = Local::new();
    loop {
        let (bytes, _) = world.process_at_rank(0).receive_vec::<u8>();
        let msg: Message = serde_json::from_slice(&bytes).map_err(|e| EboError::Io {
            path: "MPI message from rank 0".into(),
            reason: e.to_string(),
        })?;
        match msg {
            Message::Stop => return Ok(()),
            Message::Work { config, d, tasks } => {
                let reply: Reply = local
                    .run_leaves(&tasks, &config, d)
                    .into_iter()
                    .map(|r| r.map_err(|e| e.to_string()))
                    .collect();
                world.process_at_rank(0).send(&encode(&reply)[..]);
                world.barrier();
            }
        }
    }
}

/// Tells every worker rank to leave [`worker_loop`] (rank 0, at the end of the run).
pub fn stop_workers(world: &SimpleCommunicator) {
    for r in 1..world.size() {
        world.process_at_rank(r).send(&encode(&Message::Stop)[..]);
    }
}
