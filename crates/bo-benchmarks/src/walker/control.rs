//! The walker's controller (Westervelt et al. 2007 §6.4 example; Grizzle, Abba & Plestan
//! 2001): virtual constraints `y = h(q)` that are polynomial in the stance angle `θ₁`, zeroed
//! by input–output feedback linearisation with the finite-time stabiliser of Bhat & Bernstein.
//!
//! With coefficients `a = (a₀₁, a₁₁, a₂₁, a₃₁, a₀₂, a₁₂, a₂₂, a₃₂)` and the impact angle `θ₁ᵈ`,
//! `p₁(θ) = Σₖ aₖ₁ θᵏ`, `p₂(θ) = Σₖ aₖ₂ θᵏ`, `h₂(θ) = p₂(θ)(θ² − θ₁ᵈ²)`, the outputs are
//!
//! `y₁ = θ₃ − p₁(θ₁)` (torso angle), `y₂ = θ₂ + θ₁ − h₂(θ₁)` (swing leg mirrors the stance
//! leg, exactly so at `θ₁ = ±θ₁ᵈ`, where both feet touch the ground).
//!
//! Feedback linearisation: `ÿ = L_f²h + L_gL_fh · u`, `u = (L_gL_fh)⁻¹(v − L_f²h)`, and `v` is
//! the finite-time controller `v = ψ_α(y, εẏ)/ε²` with
//! `ψ_α(x₁, x₂) = −sgn(x₂)|x₂|^α − sgn(φ)|φ|^{α/(2−α)}`, `φ = x₁ + sgn(x₂)|x₂|^{2−α}/(2−α)`.

use super::model::ThreeLink;

/// Controller constants (the example's `control_params`: `θ₁ᵈ = π/8`, `α = 0.9`, `ε = 0.1`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlParams {
    /// Stance angle `θ₁ᵈ` at which the swing foot strikes the ground (the step's end).
    pub theta1_impact: f64,
    /// Exponent `α ∈ (0, 1)` of the finite-time stabiliser.
    pub alpha: f64,
    /// Time scale `ε > 0` of the stabiliser.
    pub epsilon: f64,
}

impl Default for ControlParams {
    fn default() -> Self {
        ControlParams {
            theta1_impact: std::f64::consts::PI / 8.0,
            alpha: 0.9,
            epsilon: 0.1,
        }
    }
}

/// The eight coefficients of one step's virtual constraints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VirtualConstraints {
    /// `(a₀₁, a₁₁, a₂₁, a₃₁)`: the torso polynomial `p₁`.
    pub torso: [f64; 4],
    /// `(a₀₂, a₁₂, a₂₂, a₃₂)`: the swing-leg polynomial `p₂`.
    pub swing: [f64; 4],
}

/// A cubic `Σ cₖ θᵏ` and its first two derivatives at `θ`.
fn cubic(c: &[f64; 4], t: f64) -> (f64, f64, f64) {
    (
        c[0] + t * (c[1] + t * (c[2] + t * c[3])),
        c[1] + t * (2.0 * c[2] + 3.0 * t * c[3]),
        2.0 * c[2] + 6.0 * t * c[3],
    )
}

/// What the controller needs of the outputs at one state: `y`, `∂h/∂q` and the drift part
/// `(∂(∂h/∂q · q̇)/∂q) q̇` of `ÿ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outputs {
    /// `y = h(q)`.
    pub y: [f64; 2],
    /// `∂h/∂q` (2×3).
    pub jacobian: [[f64; 3]; 2],
    /// `ẏ = ∂h/∂q · q̇`.
    pub dy: [f64; 2],
    /// The velocity-squared term of `ÿ`.
    pub curvature: [f64; 2],
}

impl VirtualConstraints {
    /// Row `row` of the thesis' 3×8 coefficient matrix (columns `a₀₁ … a₃₂`).
    pub fn from_row(row: &[f64; 8]) -> Self {
        VirtualConstraints {
            torso: [row[0], row[1], row[2], row[3]],
            swing: [row[4], row[5], row[6], row[7]],
        }
    }

    /// `h₂(θ) = p₂(θ)(θ² − θ₁ᵈ²)` and its first two derivatives.
    fn swing_offset(&self, t: f64, td: f64) -> (f64, f64, f64) {
        let (p, dp, ddp) = cubic(&self.swing, t);
        let w = t * t - td * td;
        (
            p * w,
            dp * w + 2.0 * t * p,
            ddp * w + 4.0 * t * dp + 2.0 * p,
        )
    }

    /// The outputs at `(q, q̇)` with impact angle `td`.
    pub fn outputs(&self, q: &[f64; 3], dq: &[f64; 3], td: f64) -> Outputs {
        let (p1, dp1, ddp1) = cubic(&self.torso, q[0]);
        let (h2, dh2, ddh2) = self.swing_offset(q[0], td);
        let jacobian = [[-dp1, 0.0, 1.0], [1.0 - dh2, 1.0, 0.0]];
        let dy = [
            jacobian[0][0] * dq[0] + dq[2],
            jacobian[1][0] * dq[0] + dq[1],
        ];
        let w2 = dq[0] * dq[0];
        Outputs {
            y: [q[2] - p1, q[1] + q[0] - h2],
            jacobian,
            dy,
            curvature: [-ddp1 * w2, -ddh2 * w2],
        }
    }

    /// The state on the constraint surface (`y = 0`, `ẏ = 0`) at the impact angle with stance
    /// velocity `ω`: the example's `sigma`, the pre-impact state the first step starts from.
    pub fn pre_impact_state(&self, omega: f64, td: f64) -> ([f64; 3], [f64; 3]) {
        let (p1, dp1, _) = cubic(&self.torso, td);
        let (h2, dh2, _) = self.swing_offset(td, td);
        (
            [td, -td + h2, p1],
            [omega, (-1.0 + dh2) * omega, dp1 * omega],
        )
    }
}

/// `sgn(x)|x|^p`.
fn signed_pow(x: f64, p: f64) -> f64 {
    x.signum() * x.abs().powf(p)
}

impl ControlParams {
    /// The finite-time stabiliser `v = ψ_α(y, εẏ)/ε²` of each output.
    pub fn stabiliser(&self, y: &[f64; 2], dy: &[f64; 2]) -> [f64; 2] {
        let a = self.alpha;
        let e = self.epsilon;
        std::array::from_fn(|i| {
            let x2 = e * dy[i];
            let phi = y[i] + signed_pow(x2, 2.0 - a) / (2.0 - a);
            let psi = -signed_pow(x2, a) - signed_pow(phi, a / (2.0 - a));
            psi / (e * e)
        })
    }

    /// The closed-loop accelerations and torques at `(q, q̇)`: `u` from feedback linearisation
    /// of `c`'s outputs, `q̈ = D⁻¹(Bu − Cq̇ − G)`. `None` where the decoupling matrix
    /// `L_gL_fh = ∂h/∂q · D⁻¹B` is singular (the outputs cannot be steered there).
    pub fn closed_loop(
        &self,
        model: &ThreeLink,
        c: &VirtualConstraints,
        q: &[f64; 3],
        dq: &[f64; 3],
    ) -> Option<([f64; 3], [f64; 2])> {
        let out = c.outputs(q, dq, self.theta1_impact);
        // Drift and input directions of the accelerations: q̈ = a_f + A_u u.
        let a_f = model.acceleration(q, dq, &[0.0, 0.0])?;
        let e1 = model.acceleration(q, dq, &[1.0, 0.0])?;
        let e2 = model.acceleration(q, dq, &[0.0, 1.0])?;
        let a_u: [[f64; 2]; 3] = std::array::from_fn(|i| [e1[i] - a_f[i], e2[i] - a_f[i]]);
        let jh = &out.jacobian;
        let lglf: [[f64; 2]; 2] = std::array::from_fn(|r| {
            std::array::from_fn(|k| (0..3).map(|j| jh[r][j] * a_u[j][k]).sum())
        });
        let lf2: [f64; 2] = std::array::from_fn(|r| {
            out.curvature[r] + (0..3).map(|j| jh[r][j] * a_f[j]).sum::<f64>()
        });
        let v = self.stabiliser(&out.y, &out.dy);
        let u = super::model::solve(lglf, [v[0] - lf2[0], v[1] - lf2[1]])?;
        let ddq: [f64; 3] = std::array::from_fn(|i| a_f[i] + a_u[i][0] * u[0] + a_u[i][1] * u[1]);
        ddq.iter().all(|x| x.is_finite()).then_some((ddq, u))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::walker::ode::Rk45;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The example's nominal coefficients (its `walker_main` comment).
    const NOMINAL: [f64; 8] = [0.512, 0.073, 0.035, -0.819, -2.27, 3.26, 3.11, 1.89];

    fn random_constraints(rng: &mut ChaCha8Rng) -> VirtualConstraints {
        VirtualConstraints::from_row(&std::array::from_fn(|_| rng.random_range(-2.0..2.0)))
    }

    /// `∂h/∂q` and the curvature term against finite differences of `h` itself.
    #[test]
    fn output_derivatives_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let td = ControlParams::default().theta1_impact;
        for _ in 0..50 {
            let c = random_constraints(&mut rng);
            let q: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.8..0.8));
            let dq: [f64; 3] = std::array::from_fn(|_| rng.random_range(-2.0..2.0));
            let out = c.outputs(&q, &dq, td);
            let h = 1e-5;
            for j in 0..3 {
                let mut qp = q;
                let mut qm = q;
                qp[j] += h;
                qm[j] -= h;
                let (yp, ym) = (c.outputs(&qp, &dq, td).y, c.outputs(&qm, &dq, td).y);
                for i in 0..2 {
                    let fd = (yp[i] - ym[i]) / (2.0 * h);
                    assert!((fd - out.jacobian[i][j]).abs() < 1e-7 * (1.0 + fd.abs()));
                }
            }
            // d²/ds² h(q + s q̇) at s = 0 is the curvature term.
            let at = |s: f64| {
                let qs: [f64; 3] = std::array::from_fn(|i| q[i] + s * dq[i]);
                c.outputs(&qs, &dq, td).y
            };
            let (yp, y0, ym) = (at(h), at(0.0), at(-h));
            for i in 0..2 {
                let fd = (yp[i] - 2.0 * y0[i] + ym[i]) / (h * h);
                assert!(
                    (fd - out.curvature[i]).abs() < 1e-3 * (1.0 + fd.abs()),
                    "{fd} vs {}",
                    out.curvature[i]
                );
            }
        }
    }

    /// The pre-impact state lies on the constraint surface: `y = 0`, `ẏ = 0`, both feet on
    /// the ground (`θ₂ = −θ₁ = −θ₁ᵈ`).
    #[test]
    fn pre_impact_state_is_on_the_zero_dynamics() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let td = ControlParams::default().theta1_impact;
        let w = ThreeLink::default();
        for _ in 0..20 {
            let c = random_constraints(&mut rng);
            let (q, dq) = c.pre_impact_state(rng.random_range(1.0..10.0), td);
            let out = c.outputs(&q, &dq, td);
            assert!(out.y[0].abs() < 1e-12 && out.y[1].abs() < 1e-12);
            assert!(out.dy[0].abs() < 1e-12 && out.dy[1].abs() < 1e-12);
            assert_eq!(q[0], td);
            assert!((q[1] + td).abs() < 1e-15);
            assert!(w.swing_foot(&q)[1].abs() < 1e-12);
        }
    }

    /// Feedback linearisation: along the closed loop the outputs obey `ÿ = v`, where `ÿ` is
    /// measured by differentiating `ẏ = ∂h/∂q(q) q̇` numerically along the motion.
    #[test]
    fn closed_loop_outputs_follow_the_stabiliser() {
        let w = ThreeLink::default();
        let p = ControlParams::default();
        let c = VirtualConstraints::from_row(&NOMINAL);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..30 {
            let q: [f64; 3] = std::array::from_fn(|_| rng.random_range(-0.4..0.4));
            let dq: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.5..1.5));
            let (ddq, _) = p.closed_loop(&w, &c, &q, &dq).unwrap();
            let h = 1e-6;
            let dy_at = |s: f64| {
                let qs: [f64; 3] = std::array::from_fn(|i| q[i] + s * dq[i] + 0.5 * s * s * ddq[i]);
                let dqs: [f64; 3] = std::array::from_fn(|i| dq[i] + s * ddq[i]);
                c.outputs(&qs, &dqs, p.theta1_impact).dy
            };
            let (a, b) = (dy_at(h), dy_at(-h));
            let out = c.outputs(&q, &dq, p.theta1_impact);
            let v = p.stabiliser(&out.y, &out.dy);
            for i in 0..2 {
                let ddy = (a[i] - b[i]) / (2.0 * h);
                assert!(
                    (ddy - v[i]).abs() < 1e-5 * (1.0 + v[i].abs()),
                    "{ddy} vs {}",
                    v[i]
                );
            }
        }
    }

    /// The stabiliser drives a double integrator `ÿ = v` to the origin in finite time:
    /// from `(1, 0)` it is at rest at 0 well before 2 s (the time scale is `ε = 0.1`).
    #[test]
    fn stabiliser_settles_a_double_integrator() {
        let p = ControlParams::default();
        let rk = Rk45::default();
        let end = rk
            .integrate(
                |_, s: &[f64; 2]| [s[1], p.stabiliser(&[s[0], 0.0], &[s[1], 0.0])[0]],
                |_, _| [],
                [],
                0.0,
                [1.0, 0.0],
                2.0,
                |_| {},
            )
            .unwrap();
        assert!(
            end.y[0].abs() < 1e-4 && end.y[1].abs() < 1e-3,
            "{:?}",
            end.y
        );
    }
}
