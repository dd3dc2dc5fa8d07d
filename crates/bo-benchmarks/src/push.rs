//! `Objective` adapters for kitchen-sim's pushing tasks (push-3D, push-4D, push-14D).
//!
//! The adapter is thin: `eval` is the task's noise-free reward (bit-for-bit deterministic),
//! `eval_noisy` draws the task's execution noise from the caller's RNG, `optimum` is the
//! task's `f*`. Inputs are in the task's own units; the BO loop maps them from the unit cube
//! (ch. 8 pitfall 12).

use bo_acquisition::objective::{check_input, EvalError, Objective};
use kitchen_sim::prelude::{Push14, Push3, Push4, SimError, Task};
use rand::RngCore;

/// Any kitchen-sim [`Task`] as an [`Objective`].
#[derive(Debug, Clone)]
pub struct PushObjective<T: Task> {
    task: T,
    bounds: Vec<(f64, f64)>,
}

impl<T: Task> PushObjective<T> {
    /// Wraps a task.
    pub fn new(task: T) -> Self {
        let bounds = task.bounds().to_vec();
        PushObjective { task, bounds }
    }

    /// The wrapped task (for rollouts and pictures).
    pub fn task(&self) -> &T {
        &self.task
    }

    fn map_err(&self, err: SimError) -> EvalError {
        let name = self.task.name().to_string();
        match err {
            SimError::DimensionMismatch { expected, got, .. } => EvalError::DimensionMismatch {
                name,
                expected,
                got,
            },
            SimError::NonFiniteInput { index, value, .. } => {
                EvalError::NonFiniteInput { name, index, value }
            }
            SimError::OutOfBounds {
                index,
                value,
                lo,
                hi,
                ..
            } => EvalError::OutOfBounds {
                name,
                index,
                value,
                lo,
                hi,
            },
            other => EvalError::Failed {
                name,
                reason: other.to_string(),
            },
        }
    }
}

/// Push-3D with goal `goal`.
pub fn push3(goal: [f64; 2]) -> Result<PushObjective<Push3>, SimError> {
    Ok(PushObjective::new(Push3::new(goal)?))
}

/// Push-3D with the goal drawn from `seed` (`kitchen_sim::push::random_goal`).
pub fn push3_random_goal(seed: u64) -> PushObjective<Push3> {
    PushObjective::new(Push3::with_random_goal(seed))
}

/// Push-4D with goal `goal`.
pub fn push4(goal: [f64; 2]) -> Result<PushObjective<Push4>, SimError> {
    Ok(PushObjective::new(Push4::new(goal)?))
}

/// Push-4D with the goal drawn from `seed`.
pub fn push4_random_goal(seed: u64) -> PushObjective<Push4> {
    PushObjective::new(Push4::with_random_goal(seed))
}

/// The two-robot 14-D task, `f* = 11.0727`.
pub fn push14() -> PushObjective<Push14> {
    PushObjective::new(Push14::new())
}

impl<T: Task> Objective for PushObjective<T> {
    fn name(&self) -> &str {
        self.task.name()
    }

    fn dim(&self) -> usize {
        self.bounds.len()
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        self.bounds.clone()
    }

    fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
        check_input(self, x)?;
        self.task.reward(x, None).map_err(|e| self.map_err(e))
    }

    fn eval_noisy(&self, x: &[f64], rng: &mut dyn RngCore) -> Result<f64, EvalError> {
        check_input(self, x)?;
        self.task.reward(x, Some(rng)).map_err(|e| self.map_err(e))
    }

    fn optimum(&self) -> Option<f64> {
        self.task.max_reward()
    }
}
