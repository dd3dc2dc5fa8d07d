//! Adaptive Dormand–Prince 5(4) integration with dense output and event location, the
//! integrator the walker task of the thesis (ch. 6 §7, "RK45 with event detection") runs on.
//!
//! * Steps: the Dormand–Prince pair (Dormand & Prince 1980), fifth-order solution with local
//!   extrapolation, first-same-as-last; the error estimate is the difference to the embedded
//!   fourth-order solution, measured in the max norm against `atol + rtol·max(|y₀|, |y₁|)`
//!   per component; the step factor is `0.9·err^(−1/5)` clamped to `[0.2, 5]` (no growth
//!   right after a rejection).
//! * Dense output: Shampine's (1986) quartic continuous extension of the pair, exact at both
//!   ends of a step.
//! * Events: a scalar function `g_k(t, y)` with a [`Direction`]; a crossing is a sign change of
//!   `g_k` between the ends of an accepted step in that direction (never at the initial time).
//!   Its time is the root of `g_k(t, y(t))` with `y(t)` the dense output, bracketed and refined
//!   by the Illinois variant of regula falsi to `|Δt| ≤ 4ε·max(1, |t|)`; the first crossing in
//!   time stops the integration there.

use thiserror::Error;

/// Why an integration stopped without a result.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum OdeError {
    /// The step size needed for the tolerances fell below `16 ε |t|`.
    #[error("step size {h:e} below the smallest allowed at t = {t}")]
    StepTooSmall {
        /// Time reached.
        t: f64,
        /// The step size asked for.
        h: f64,
    },
    /// More accepted and rejected steps than [`Rk45::max_steps`].
    #[error("more than {max_steps} steps before t = {t}")]
    TooManySteps {
        /// Time reached.
        t: f64,
        /// The step budget.
        max_steps: usize,
    },
    /// The initial state or the integration interval is not finite, or the interval is empty.
    #[error("bad initial value problem: {0}")]
    BadProblem(String),
}

/// Which sign changes of an event function count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// From `g > 0` to `g ≤ 0`.
    Decreasing,
    /// From `g < 0` to `g ≥ 0`.
    Increasing,
    /// Either.
    Either,
}

impl Direction {
    fn crossed(self, before: f64, after: f64) -> bool {
        let down = before > 0.0 && after <= 0.0;
        let up = before < 0.0 && after >= 0.0;
        match self {
            Direction::Decreasing => down,
            Direction::Increasing => up,
            Direction::Either => down || up,
        }
    }
}

/// Tolerances and limits of the integrator (defaults: the walker's `rtol = 1e−5`,
/// `atol = 1e−6`, MATLAB `ode45`'s largest step of a tenth of the interval).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rk45 {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Largest step as a fraction of the interval length.
    pub max_step_fraction: f64,
    /// Budget of attempted steps (accepted and rejected).
    pub max_steps: usize,
}

impl Default for Rk45 {
    fn default() -> Self {
        Rk45 {
            rtol: 1e-5,
            atol: 1e-6,
            max_step_fraction: 0.1,
            max_steps: 100_000,
        }
    }
}

/// Where an integration ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Endpoint<const N: usize> {
    /// Final time (the event time, or the end of the interval).
    pub t: f64,
    /// State at `t`.
    pub y: [f64; N],
    /// Index of the event that stopped it (`None`: the end of the interval was reached).
    pub event: Option<usize>,
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
}

// Dormand–Prince 5(4) tableau.
const C: [f64; 7] = [0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0];
const A: [[f64; 6]; 7] = [
    [0.0; 6],
    [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
/// Fifth-order weights minus the embedded fourth-order ones.
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];
/// Shampine's continuous extension: `y(t₀ + sh) = y₀ + h Σ_j k_j Σ_p P[j][p] s^{p+1}`.
const P: [[f64; 4]; 7] = [
    [1.0, -183.0 / 64.0, 37.0 / 12.0, -145.0 / 128.0],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 1500.0 / 371.0, -1000.0 / 159.0, 1000.0 / 371.0],
    [0.0, -125.0 / 32.0, 125.0 / 12.0, -375.0 / 64.0],
    [0.0, 9477.0 / 3392.0, -729.0 / 106.0, 25515.0 / 6784.0],
    [0.0, -11.0 / 7.0, 11.0 / 3.0, -55.0 / 28.0],
    [0.0, 3.0 / 2.0, -4.0, 5.0 / 2.0],
];

/// One accepted step with its stages: enough to evaluate the dense output inside it.
#[derive(Debug, Clone, Copy)]
pub struct Step<const N: usize> {
    /// Start time.
    pub t0: f64,
    /// Step size.
    pub h: f64,
    /// State at `t0`.
    pub y0: [f64; N],
    /// The seven stage derivatives.
    pub k: [[f64; N]; 7],
}

impl<const N: usize> Step<N> {
    /// The dense-output state at `t ∈ [t0, t0 + h]` (Shampine's quartic extension).
    pub fn interpolate(&self, t: f64) -> [f64; N] {
        let s = (t - self.t0) / self.h;
        let powers = [s, s * s, s * s * s, s * s * s * s];
        let mut y = self.y0;
        for (kj, pj) in self.k.iter().zip(&P) {
            let w: f64 = pj.iter().zip(&powers).map(|(p, q)| p * q).sum::<f64>() * self.h;
            if w != 0.0 {
                for (yi, ki) in y.iter_mut().zip(kj) {
                    *yi += w * ki;
                }
            }
        }
        y
    }
}

fn all_finite<const N: usize>(y: &[f64; N]) -> bool {
    y.iter().all(|v| v.is_finite())
}

impl Rk45 {
    /// Integrates `y' = f(t, y)` from `(t0, y0)` to `t_end > t0`, stopping at the first
    /// crossing of any of the `M` event functions `events(t, y)[k]` in `directions[k]`.
    /// `observe` sees every accepted step (for trajectories and diagnostics).
    ///
    /// A right-hand side that returns a non-finite value at a trial stage rejects that step
    /// (the step is halved), so a singularity ends as [`OdeError::StepTooSmall`].
    #[allow(clippy::too_many_arguments)]
    pub fn integrate<const N: usize, const M: usize>(
        &self,
        mut f: impl FnMut(f64, &[f64; N]) -> [f64; N],
        mut events: impl FnMut(f64, &[f64; N]) -> [f64; M],
        directions: [Direction; M],
        t0: f64,
        y0: [f64; N],
        t_end: f64,
        mut observe: impl FnMut(&Step<N>),
    ) -> Result<Endpoint<N>, OdeError> {
        if !(t0.is_finite() && t_end.is_finite() && t_end > t0) {
            return Err(OdeError::BadProblem(format!(
                "interval [{t0}, {t_end}] is not a finite, non-empty interval"
            )));
        }
        if !all_finite(&y0) {
            return Err(OdeError::BadProblem(format!("y0 = {y0:?} is not finite")));
        }
        let scale = |y: &[f64; N], i: usize| self.atol + self.rtol * y[i].abs();
        let h_max = self.max_step_fraction * (t_end - t0);
        let mut t = t0;
        let mut y = y0;
        let mut k1 = f(t, &y);
        if !all_finite(&k1) {
            return Err(OdeError::StepTooSmall { t, h: 0.0 });
        }
        let mut g = events(t, &y);
        // Initial step (Hairer, Nørsett & Wanner, §II.4).
        let d0 = (0..N)
            .map(|i| (y[i] / scale(&y, i)).abs())
            .fold(0.0, f64::max);
        let d1 = (0..N)
            .map(|i| (k1[i] / scale(&y, i)).abs())
            .fold(0.0, f64::max);
        let h0 = if d0 < 1e-5 || d1 < 1e-5 {
            1e-6
        } else {
            0.01 * d0 / d1
        };
        let h0 = h0.min(h_max);
        let mut y_trial = [0.0; N];
        for i in 0..N {
            y_trial[i] = y[i] + h0 * k1[i];
        }
        let k_trial = f(t + h0, &y_trial);
        let d2 = if all_finite(&k_trial) {
            (0..N)
                .map(|i| ((k_trial[i] - k1[i]) / scale(&y, i)).abs())
                .fold(0.0, f64::max)
                / h0
        } else {
            f64::INFINITY
        };
        let h1 = if d1.max(d2) <= 1e-15 {
            (h0 * 1e-3).max(1e-6)
        } else {
            (0.01 / d1.max(d2)).powf(0.2)
        };
        let mut h = (100.0 * h0).min(h1).min(h_max);
        let (mut accepted, mut rejected) = (0usize, 0usize);
        let mut just_rejected = false;
        loop {
            if accepted + rejected >= self.max_steps {
                return Err(OdeError::TooManySteps {
                    t,
                    max_steps: self.max_steps,
                });
            }
            let h_min = 16.0 * f64::EPSILON * t.abs().max(1e-300);
            if h < h_min {
                return Err(OdeError::StepTooSmall { t, h });
            }
            let last = t + h >= t_end || t + 1.01 * h >= t_end;
            if last {
                h = t_end - t;
            }
            // Stages.
            let mut k = [[0.0; N]; 7];
            k[0] = k1;
            let mut finite = true;
            for s in 1..7 {
                let mut ys = y;
                for (j, kj) in k.iter().enumerate().take(s) {
                    let a = A[s][j];
                    if a != 0.0 {
                        for i in 0..N {
                            ys[i] += h * a * kj[i];
                        }
                    }
                }
                if s == 6 {
                    y_trial = ys;
                }
                k[s] = f(t + C[s] * h, &ys);
                if !all_finite(&k[s]) {
                    finite = false;
                    break;
                }
            }
            let t_new = if last { t_end } else { t + h };
            let err = if finite {
                (0..N)
                    .map(|i| {
                        let e: f64 = (0..7).map(|j| E[j] * k[j][i]).sum::<f64>() * h;
                        let sc = self.atol + self.rtol * y[i].abs().max(y_trial[i].abs());
                        (e / sc).abs()
                    })
                    .fold(0.0, f64::max)
            } else {
                f64::INFINITY
            };
            if err.is_nan() || err > 1.0 {
                rejected += 1;
                let factor = if err.is_finite() {
                    (0.9 * err.powf(-0.2)).clamp(0.2, 1.0)
                } else {
                    0.5
                };
                h *= factor;
                just_rejected = true;
                continue;
            }
            accepted += 1;
            let step = Step {
                t0: t,
                h: t_new - t,
                y0: y,
                k,
            };
            observe(&step);
            let g_new = events(t_new, &y_trial);
            // The earliest crossing inside the step, if any.
            let mut first: Option<(f64, usize)> = None;
            for kk in 0..M {
                if directions[kk].crossed(g[kk], g_new[kk]) {
                    let te = locate(&step, &mut events, kk, g[kk], g_new[kk]);
                    if first.is_none_or(|(tf, _)| te < tf) {
                        first = Some((te, kk));
                    }
                }
            }
            if let Some((te, kk)) = first {
                return Ok(Endpoint {
                    t: te,
                    y: if te == t_new {
                        y_trial
                    } else {
                        step.interpolate(te)
                    },
                    event: Some(kk),
                    accepted,
                    rejected,
                });
            }
            t = t_new;
            y = y_trial;
            k1 = k[6];
            g = g_new;
            if last {
                return Ok(Endpoint {
                    t,
                    y,
                    event: None,
                    accepted,
                    rejected,
                });
            }
            let mut factor = if err == 0.0 {
                5.0
            } else {
                (0.9 * err.powf(-0.2)).clamp(0.2, 5.0)
            };
            if just_rejected {
                factor = factor.min(1.0);
            }
            just_rejected = false;
            h = (h * factor).min(h_max);
        }
    }
}

/// The root of `events(t, y(t))[k]` inside `step`, where `g` changes sign from `g_a` (at
/// the start) to `g_b` (at the end), by the Illinois variant of regula falsi on the dense
/// output.
fn locate<const N: usize, const M: usize>(
    step: &Step<N>,
    events: &mut impl FnMut(f64, &[f64; N]) -> [f64; M],
    k: usize,
    g_a: f64,
    g_b: f64,
) -> f64 {
    let (mut a, mut b) = (step.t0, step.t0 + step.h);
    let (mut fa, mut fb) = (g_a, g_b);
    if fb == 0.0 {
        return b;
    }
    let tol = 4.0 * f64::EPSILON * b.abs().max(1.0);
    let mut side = 0i8;
    for _ in 0..200 {
        if b - a <= tol {
            break;
        }
        let mut m = (a * fb - b * fa) / (fb - fa);
        if !(m > a && m < b) {
            m = 0.5 * (a + b);
        }
        let fm = events(m, &step.interpolate(m))[k];
        if fm == 0.0 {
            return m;
        }
        if (fm > 0.0) == (fa > 0.0) {
            a = m;
            fa = fm;
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            b = m;
            fb = fm;
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
    }
    // The crossing lies in [a, b]; b is on the crossed side.
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_events<const N: usize>(_: f64, _: &[f64; N]) -> [f64; 0] {
        []
    }

    /// The harmonic oscillator `x'' = −x` over three periods against `cos t, −sin t`; the
    /// global error tracks the tolerance (and shrinks with it).
    #[test]
    fn harmonic_oscillator_matches_the_closed_form() {
        let run = |tol: f64| {
            let rk = Rk45 {
                rtol: tol,
                atol: tol,
                ..Rk45::default()
            };
            let t_end = 6.0 * std::f64::consts::PI;
            let end = rk
                .integrate(
                    |_, y: &[f64; 2]| [y[1], -y[0]],
                    no_events,
                    [],
                    0.0,
                    [1.0, 0.0],
                    t_end,
                    |_| {},
                )
                .unwrap();
            assert_eq!(end.t, t_end);
            assert_eq!(end.event, None);
            let err = (end.y[0] - t_end.cos())
                .abs()
                .max((end.y[1] + t_end.sin()).abs());
            (err, end.accepted)
        };
        let (e5, n5) = run(1e-5);
        let (e8, n8) = run(1e-8);
        // ~20 steps per period at 1e-5: the accumulated error stays within tens of tolerances.
        assert!(e5 < 50.0 * 1e-5, "error {e5} at tol 1e-5");
        assert!(e8 < 50.0 * 1e-8, "error {e8} at tol 1e-8");
        assert!(e8 < e5 / 100.0, "error {e8} (1e-8) vs {e5} (1e-5)");
        // Fifth order: 1000x tighter costs about 1000^(1/5) ≈ 4x the steps.
        assert!(n8 > 2 * n5 && n8 < 8 * n5, "steps {n5} -> {n8}");
    }

    /// A linear system with exponential solutions, at the walker's tolerances: the final
    /// state and the dense output in the middle of every step against the closed form.
    #[test]
    fn linear_ode_matches_the_closed_form_at_the_walker_tolerances() {
        let rk = Rk45::default();
        // y1' = −2 y1 + e^{−t}, y1(0) = 2  ⇒  y1 = e^{−t} + e^{−2t};  y2' = y2, y2(0) = 1.
        let mut worst: f64 = 0.0;
        let end = rk
            .integrate(
                |t, y: &[f64; 2]| [-2.0 * y[0] + (-t).exp(), y[1]],
                no_events,
                [],
                0.0,
                [2.0, 1.0],
                3.0,
                |s| {
                    // Dense output in the middle of every step, against the closed form.
                    let tm = s.t0 + 0.5 * s.h;
                    let ym = s.interpolate(tm);
                    let e0 = (ym[0] - ((-tm).exp() + (-2.0 * tm).exp())).abs();
                    let e1 = (ym[1] - tm.exp()).abs() / tm.exp();
                    worst = worst.max(e0).max(e1);
                },
            )
            .unwrap();
        let y1 = (-3.0f64).exp() + (-6.0f64).exp();
        assert!((end.y[0] - y1).abs() < 10.0 * (1e-6 + 1e-5 * y1));
        assert!((end.y[1] - 3.0f64.exp()).abs() / 3.0f64.exp() < 10.0 * 1e-5);
        assert!(worst < 10.0 * 1e-5, "dense output error {worst}");
    }

    /// The continuous extension is exact at both ends of a step and reproduces a cubic
    /// solution exactly (it is a quartic in `s` built from a fourth-order-accurate pair).
    #[test]
    fn dense_output_is_exact_for_polynomials_and_at_step_ends() {
        let rk = Rk45::default();
        let mut checked = 0;
        rk.integrate(
            |t, _: &[f64; 1]| [3.0 * t * t - 2.0 * t + 1.0],
            no_events,
            [],
            0.0,
            [0.5],
            4.0,
            |s| {
                for frac in [0.0, 0.13, 0.5, 0.77, 1.0] {
                    let t = s.t0 + frac * s.h;
                    let exact = t * t * t - t * t + t + 0.5;
                    assert!((s.interpolate(t)[0] - exact).abs() < 1e-12 * (1.0 + exact.abs()));
                }
                checked += 1;
            },
        )
        .unwrap();
        assert!(checked > 0);
    }

    /// Free fall from height 2: the event `height = 0` (decreasing) is located at the
    /// analytic `t* = √(2·2/g)`; a quadratic solution is integrated and interpolated exactly,
    /// so the root is exact to rounding.
    #[test]
    fn event_time_matches_the_analytic_root() {
        let g = 9.8;
        let rk = Rk45::default();
        let end = rk
            .integrate(
                |_, y: &[f64; 2]| [y[1], -g],
                |_, y| [y[0]],
                [Direction::Decreasing],
                0.0,
                [2.0, 0.0],
                10.0,
                |_| {},
            )
            .unwrap();
        let t_star = (2.0 * 2.0 / g).sqrt();
        assert_eq!(end.event, Some(0));
        assert!((end.t - t_star).abs() < 1e-12, "{} vs {t_star}", end.t);
        assert!(end.y[0].abs() < 1e-12);
        assert!((end.y[1] + g * t_star).abs() < 1e-11);
    }

    /// On the oscillator, `x = cos t` crosses 1/2 downwards at π/3 and upwards at 5π/3; the
    /// direction picks which, to the accuracy of the solution (≈ tolerance / |x'|).
    #[test]
    fn event_direction_selects_the_crossing() {
        let rk = Rk45::default();
        let run = |dir: Direction| {
            rk.integrate(
                |_, y: &[f64; 2]| [y[1], -y[0]],
                |_, y| [y[0] - 0.5],
                [dir],
                0.0,
                [1.0, 0.0],
                10.0,
                |_| {},
            )
            .unwrap()
        };
        let pi = std::f64::consts::PI;
        let down = run(Direction::Decreasing);
        let up = run(Direction::Increasing);
        let either = run(Direction::Either);
        assert!((down.t - pi / 3.0).abs() < 1e-4, "{}", down.t);
        assert!((up.t - 5.0 * pi / 3.0).abs() < 1e-4, "{}", up.t);
        assert_eq!(either.t, down.t);
        // The earliest of two events wins: x = 0 (t = π/2) before x = −1/2 (t = 2π/3).
        let two = rk
            .integrate(
                |_, y: &[f64; 2]| [y[1], -y[0]],
                |_, y| [y[0] + 0.5, y[0]],
                [Direction::Decreasing; 2],
                0.0,
                [1.0, 0.0],
                10.0,
                |_| {},
            )
            .unwrap();
        assert_eq!(two.event, Some(1));
        assert!((two.t - pi / 2.0).abs() < 1e-4);
        // No event in the interval: the integration reaches its end.
        let none = rk
            .integrate(
                |_, y: &[f64; 2]| [y[1], -y[0]],
                |_, y| [y[0] + 2.0],
                [Direction::Either],
                0.0,
                [1.0, 0.0],
                1.0,
                |_| {},
            )
            .unwrap();
        assert_eq!(none.event, None);
        assert_eq!(none.t, 1.0);
    }

    /// A finite-time blow-up (`y' = y²`, `y(0) = 1`, pole at `t = 1`) ends in an error near
    /// the pole (the numerical solution's pole moves by its error), not a panic or a
    /// non-finite state; so do bad problems.
    #[test]
    fn blow_up_and_bad_problems_are_errors() {
        let rk = Rk45::default();
        let r = rk.integrate(
            |_, y: &[f64; 1]| [y[0] * y[0]],
            no_events,
            [],
            0.0,
            [1.0],
            2.0,
            |_| {},
        );
        assert!(
            matches!(
                r,
                Err(OdeError::StepTooSmall { t, .. } | OdeError::TooManySteps { t, .. })
                    if (t - 1.0).abs() < 1e-3
            ),
            "{r:?}"
        );
        let f = |_: f64, y: &[f64; 1]| [y[0]];
        assert!(matches!(
            rk.integrate(f, no_events, [], 0.0, [f64::NAN], 1.0, |_| {}),
            Err(OdeError::BadProblem(_))
        ));
        assert!(matches!(
            rk.integrate(f, no_events, [], 1.0, [1.0], 1.0, |_| {}),
            Err(OdeError::BadProblem(_))
        ));
    }
}
