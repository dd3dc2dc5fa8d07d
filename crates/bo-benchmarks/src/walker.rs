//! The planar biped walker, 25-D (thesis ch. 6 §7 "Planar biped walker", Fig. 6-6; the
//! authors' MES code wraps the three-link walker example of Westervelt, Grizzle,
//! Chevallereau, Choi & Morris, *Feedback Control of Dynamic Bipedal Robot Locomotion*, 2007).
//!
//! * Model ([`model`]): the three-link walker (two legs, a torso, point masses), swing-phase
//!   dynamics `D(q)q̈ + C(q, q̇)q̇ + G(q) = Bu` and the rigid impact map with leg relabelling.
//! * Controller ([`control`]): virtual constraints cubic in the stance angle, zeroed by
//!   feedback linearisation with a finite-time stabiliser.
//! * Input `x ∈ [1, 10] × [−2, 2]²⁴`: `x₀ = ω`, the stance-leg velocity just before the
//!   (virtual) impact the walk starts from, and a 3 × 8 matrix `A` of constraint coefficients
//!   filled column-major from `x₁ … x₂₄` (`A[i][j] = x[1 + i + 3j]`). Step `k = 1, 2, …` uses
//!   row `k mod 3` (so rows 1, 2, 0, 1, …); the initial state is the pre-impact state of row 0
//!   at stance velocity `ω` (on its constraint surface at `θ₁ = θ₁ᵈ`), passed through the
//!   impact map.
//! * Simulation ([`Walker25::walk`]): up to 20 steps within 5 s. Each step is an RK45 run
//!   (`rtol = 1e−5`, `atol = 1e−6`, [`ode`]) until the first of two events: the stance angle
//!   reaches the impact angle (`θ₁ᵈ − θ₁` crosses 0 downwards: the swing foot strikes), or
//!   the hip drops below half the leg length (`r cos θ₁ − r/2` crosses 0 downwards: a fall),
//!   or until 5 s. As in the authors' code, every step ends with the impact map, whichever
//!   way it ended (a fall does not stop the walk; the 20-step and 5-s limits do).
//! * Score: the hip's horizontal travel over the walk divided by 5 s. The authors' code
//!   divides by the elapsed time, or by 5 s if the walk ended before 5 s; since a walk ends
//!   either at 5 s or earlier (after 20 steps), that is always 5 s. The travel is the integral
//!   of the hip velocity `r cos θ₁ θ̇₁` of the code, here in closed form per step,
//!   `r(sin θ₁(end) − sin θ₁(start))`; the code integrates it by forward Euler on the
//!   solver's output grid and then adds `r sin θ₁(T)` of the final posture (it places the
//!   stance foot at the integrated hip position when it reads the hip off): both are left out.
//! * Failures: where the simulation cannot go on (the decoupling matrix is singular, the
//!   integrator cannot meet its tolerances or exceeds its step budget, the impact system is
//!   singular) the score is 0, as the thesis' wrapper returns 0 when the MATLAB run errs or
//!   gives NaN. Non-finite or out-of-box inputs are errors.
//!
//! No optimum is known: the thesis reports regret against the best value seen (spec P9).

pub mod control;
pub mod model;
pub mod ode;

use bo_acquisition::objective::{check_input, EvalError, Objective};
use thiserror::Error;

use control::{ControlParams, VirtualConstraints};
use model::ThreeLink;
use ode::{Direction, OdeError, Rk45};

/// Input dimension of [`Walker25`].
pub const WALKER_DIM: usize = 25;
/// Box of the stance velocity `ω`.
pub const WALKER_OMEGA_BOUNDS: (f64, f64) = (1.0, 10.0);
/// Box of each constraint coefficient.
pub const WALKER_COEFF_BOUNDS: (f64, f64) = (-2.0, 2.0);
/// The example's nominal gait (`walker_main`'s commented defaults): `ω = 1.55` and one row of
/// coefficients, used for every step (three of them lie outside the thesis' box `[−2, 2]`, so
/// it is a [`Gait`] for [`Walker25::walk`], not an input of the objective).
pub const WALKER_NOMINAL_OMEGA: f64 = 1.55;
/// See [`WALKER_NOMINAL_OMEGA`].
pub const WALKER_NOMINAL_ROW: [f64; 8] = [0.512, 0.073, 0.035, -0.819, -2.27, 3.26, 3.11, 1.89];

/// Limits of one walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WalkConfig {
    /// Most steps (20).
    pub max_steps: usize,
    /// Time limit and score denominator (5 s).
    pub t_final: f64,
    /// The integrator (tolerances and step budget per step).
    pub rk: Rk45,
}

impl Default for WalkConfig {
    fn default() -> Self {
        WalkConfig {
            max_steps: 20,
            t_final: 5.0,
            rk: Rk45 {
                max_steps: 20_000,
                ..Rk45::default()
            },
        }
    }
}

/// A gait: the initial stance velocity and the three coefficient rows used cyclically.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gait {
    /// Stance-leg velocity `ω` of the pre-impact state the walk starts from.
    pub omega: f64,
    /// `rows[k mod 3]` shapes step `k = 1, 2, …`; row 0 also sets the initial state.
    pub rows: [VirtualConstraints; 3],
}

impl Gait {
    /// The gait of the 25 inputs (column-major 3 × 8 coefficient matrix, as MATLAB's
    /// `reshape(x(2:end), [3, 8])`). `x` must have 25 entries.
    pub fn from_inputs(x: &[f64]) -> Self {
        let row = |i: usize| -> [f64; 8] { std::array::from_fn(|j| x[1 + i + 3 * j]) };
        Gait {
            omega: x[0],
            rows: [0, 1, 2].map(|i| VirtualConstraints::from_row(&row(i))),
        }
    }

    /// The example's nominal gait, the same row for every step.
    pub fn nominal() -> Self {
        let c = VirtualConstraints::from_row(&WALKER_NOMINAL_ROW);
        Gait {
            omega: WALKER_NOMINAL_OMEGA,
            rows: [c; 3],
        }
    }

    /// The 25 inputs of this gait (inverse of [`from_inputs`](Self::from_inputs)).
    pub fn to_inputs(&self) -> Vec<f64> {
        let mut x = vec![0.0; WALKER_DIM];
        x[0] = self.omega;
        for (i, r) in self.rows.iter().enumerate() {
            for j in 0..4 {
                x[1 + i + 3 * j] = r.torso[j];
                x[1 + i + 3 * (4 + j)] = r.swing[j];
            }
        }
        x
    }
}

/// How one step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepEnd {
    /// The stance angle reached the impact angle: the swing foot struck the ground.
    Strike,
    /// The hip dropped below half the leg length.
    Fall,
    /// The time limit.
    TimeUp,
}

/// One step of a walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    /// Start time.
    pub t_start: f64,
    /// End time.
    pub t_end: f64,
    /// How it ended.
    pub end: StepEnd,
    /// State `(θ, θ̇)` at the start (after the previous impact).
    pub start: [f64; 6],
    /// State at the end, before the impact map.
    pub end_state: [f64; 6],
    /// Ground impulse `(tangential, normal)` of the impact that ended the step.
    pub impulse: [f64; 2],
    /// Accepted integrator steps.
    pub rk_steps: usize,
}

/// A finished walk.
#[derive(Debug, Clone, PartialEq)]
pub struct Walk {
    /// The steps in order.
    pub steps: Vec<StepRecord>,
    /// Horizontal hip travel (m).
    pub hip_travel: f64,
    /// The score: hip travel / 5 s (m/s).
    pub speed: f64,
}

/// Why a walk could not be simulated to its end (the objective scores it 0).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum WalkError {
    /// The integrator gave up (a singular decoupling matrix shows up as this, too).
    #[error("step {step}: {source}")]
    Integration {
        /// 1-based step index.
        step: usize,
        /// The integrator's error.
        source: OdeError,
    },
    /// The impact map's linear system is singular.
    #[error("step {step}: singular impact map")]
    Impact {
        /// 1-based step index (0: the initial impact).
        step: usize,
    },
}

/// The 25-D walker objective (maximise the walking speed); see the module docs.
#[derive(Debug, Clone, Default)]
pub struct Walker25 {
    /// The mechanical model.
    pub model: ThreeLink,
    /// Controller constants.
    pub control: ControlParams,
    /// Walk limits and integrator settings.
    pub config: WalkConfig,
}

fn split(y: &[f64; 6]) -> ([f64; 3], [f64; 3]) {
    ([y[0], y[1], y[2]], [y[3], y[4], y[5]])
}

fn join(q: &[f64; 3], dq: &[f64; 3]) -> [f64; 6] {
    [q[0], q[1], q[2], dq[0], dq[1], dq[2]]
}

impl Walker25 {
    /// The walker with the example's model and controller constants and the thesis' limits.
    pub fn new() -> Self {
        Self::default()
    }

    /// Simulates the walk of `gait` (see the module docs for the protocol).
    pub fn walk(&self, gait: &Gait) -> Result<Walk, WalkError> {
        let w = &self.model;
        let td = self.control.theta1_impact;
        let (q0, dq0) = gait.rows[0].pre_impact_state(gait.omega, td);
        let first = w.impact(&q0, &dq0).ok_or(WalkError::Impact { step: 0 })?;
        let mut y = join(&first.q, &first.dq);
        let mut t = 0.0;
        let mut steps = Vec::new();
        let mut travel = 0.0;
        for k in 1..=self.config.max_steps {
            let c = gait.rows[k % 3];
            let rhs = |_: f64, s: &[f64; 6]| -> [f64; 6] {
                let (q, dq) = split(s);
                match self.control.closed_loop(w, &c, &q, &dq) {
                    Some((ddq, _)) => [dq[0], dq[1], dq[2], ddq[0], ddq[1], ddq[2]],
                    None => [f64::NAN; 6],
                }
            };
            let events = |_: f64, s: &[f64; 6]| [td - s[0], w.r * s[0].cos() - 0.5 * w.r];
            let end = self
                .config
                .rk
                .integrate(
                    rhs,
                    events,
                    [Direction::Decreasing; 2],
                    t,
                    y,
                    self.config.t_final,
                    |_| {},
                )
                .map_err(|source| WalkError::Integration { step: k, source })?;
            travel += w.r * (end.y[0].sin() - y[0].sin());
            let (q, dq) = split(&end.y);
            let imp = w.impact(&q, &dq).ok_or(WalkError::Impact { step: k })?;
            steps.push(StepRecord {
                t_start: t,
                t_end: end.t,
                end: match end.event {
                    Some(0) => StepEnd::Strike,
                    Some(_) => StepEnd::Fall,
                    None => StepEnd::TimeUp,
                },
                start: y,
                end_state: end.y,
                impulse: imp.impulse,
                rk_steps: end.accepted,
            });
            y = join(&imp.q, &imp.dq);
            t = end.t;
            if t >= self.config.t_final {
                break;
            }
        }
        Ok(Walk {
            steps,
            hip_travel: travel,
            speed: travel / self.config.t_final,
        })
    }
}

impl Objective for Walker25 {
    fn name(&self) -> &str {
        "walker25"
    }

    fn dim(&self) -> usize {
        WALKER_DIM
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        std::iter::once(WALKER_OMEGA_BOUNDS)
            .chain(std::iter::repeat_n(WALKER_COEFF_BOUNDS, WALKER_DIM - 1))
            .collect()
    }

    /// The walking speed of the gait `x` (m/s), 0 when the simulation fails.
    fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
        check_input(self, x)?;
        Ok(match self.walk(&Gait::from_inputs(x)) {
            Ok(walk) if walk.speed.is_finite() => walk.speed,
            _ => 0.0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn inputs_fill_the_coefficient_matrix_column_major() {
        let x: Vec<f64> = (0..25).map(|i| i as f64).collect();
        let g = Gait::from_inputs(&x);
        assert_eq!(g.omega, 0.0);
        // MATLAB reshape(1:24, [3, 8]): row 1 is 1, 4, 7, …, 22.
        assert_eq!(g.rows[0].torso, [1.0, 4.0, 7.0, 10.0]);
        assert_eq!(g.rows[0].swing, [13.0, 16.0, 19.0, 22.0]);
        assert_eq!(g.rows[2].torso, [3.0, 6.0, 9.0, 12.0]);
        assert_eq!(g.rows[2].swing, [15.0, 18.0, 21.0, 24.0]);
        assert_eq!(g.to_inputs(), x);
    }

    /// The example's nominal gait walks: every step but the last ends in a foot strike (no
    /// fall) for the full 5 s, the ground pushes up at every impact, the gait settles into a
    /// period-one cycle (successive post-impact states agree), and its speed is the step
    /// length over the step period, a plausible walking pace.
    #[test]
    fn nominal_gait_walks_for_five_seconds() {
        let walker = Walker25::new();
        let walk = walker.walk(&Gait::nominal()).unwrap();
        let n = walk.steps.len();
        assert!(n >= 4, "{n} steps");
        let last = walk.steps.last().unwrap();
        assert_eq!(last.end, StepEnd::TimeUp);
        assert_eq!(last.t_end, 5.0);
        for s in &walk.steps[..n - 1] {
            assert_eq!(s.end, StepEnd::Strike, "{s:?}");
            assert!((s.end_state[0] - walker.control.theta1_impact).abs() < 1e-6);
            assert!(s.impulse[1] > 0.0, "ground pulls the foot: {s:?}");
        }
        // Period-one cycle: the last two full steps start from the same state.
        let (a, b) = (&walk.steps[n - 3], &walk.steps[n - 2]);
        for i in 0..6 {
            assert!((a.start[i] - b.start[i]).abs() < 1e-3, "{a:?} vs {b:?}");
        }
        let period = b.t_end - b.t_start;
        let step_length = 2.0 * walker.model.r * walker.control.theta1_impact.sin();
        let cycle_speed = step_length / period;
        // The walk's speed: the cycle speed, less the start-up and the unfinished last step.
        assert!(walk.speed > 0.2 && walk.speed < 2.0, "speed {}", walk.speed);
        assert!(
            (walk.speed - cycle_speed).abs() < 0.25 * cycle_speed,
            "speed {} vs cycle {cycle_speed}",
            walk.speed
        );
        // Three of its coefficients lie outside the thesis' box [−2, 2].
        let x = Gait::nominal().to_inputs();
        assert!(matches!(
            walker.eval(&x),
            Err(EvalError::OutOfBounds { .. })
        ));
    }

    /// Step `k` uses row `k mod 3` and the initial state comes from row 0: changing row 2
    /// leaves step 1 as it was and changes step 2; changing row 1 changes step 1; changing
    /// row 0 changes the start.
    #[test]
    fn steps_cycle_through_the_rows() {
        let walker = Walker25::new();
        let nominal = Gait::nominal();
        let mut other = nominal.rows[0];
        other.torso[0] += 0.05;
        let with = |row: usize| {
            let mut g = nominal;
            g.rows[row] = other;
            walker.walk(&g).unwrap()
        };
        let base = walker.walk(&nominal).unwrap();
        let (r0, r1, r2) = (with(0), with(1), with(2));
        assert_eq!(r2.steps[0], base.steps[0]);
        assert_ne!(r2.steps[1].end_state, base.steps[1].end_state);
        assert_eq!(r1.steps[0].start, base.steps[0].start);
        assert_ne!(r1.steps[0].end_state, base.steps[0].end_state);
        assert_ne!(r0.steps[0].start, base.steps[0].start);
    }

    /// Random gaits (most of which fall or fail) score finite values; failures score 0.
    #[test]
    fn random_gaits_score_finite_values() {
        let walker = Walker25::new();
        let bounds = walker.bounds();
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..5 {
            let x: Vec<f64> = bounds
                .iter()
                .map(|&(lo, hi)| rng.random_range(lo..hi))
                .collect();
            let v = walker.eval(&x).unwrap();
            assert!(v.is_finite());
            if walker.walk(&Gait::from_inputs(&x)).is_err() {
                assert_eq!(v, 0.0);
            }
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let walker = Walker25::new();
        let mut x = Gait::nominal().to_inputs();
        x[3] = f64::NAN;
        assert!(matches!(
            walker.eval(&x),
            Err(EvalError::NonFiniteInput { index: 3, .. })
        ));
        x[3] = 0.0;
        x[0] = 0.5;
        assert!(matches!(
            walker.eval(&x),
            Err(EvalError::OutOfBounds { index: 0, .. })
        ));
        assert!(matches!(
            walker.eval(&x[..24]),
            Err(EvalError::DimensionMismatch { .. })
        ));
        assert_eq!(walker.dim(), 25);
        assert_eq!(walker.optimum(), None);
    }
}
