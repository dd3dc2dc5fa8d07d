//! The three-link planar biped of Westervelt, Grizzle, Chevallereau, Choi & Morris, *Feedback
//! Control of Dynamic Bipedal Robot Locomotion* (2007), §3.4 and their example model, as
//! used by the thesis' walker task (ch. 6 §7): two legs of length `r` with point masses `m`
//! at their midpoints, a hip mass `M_H`, and a torso point mass `M_T` at distance `L` above
//! the hip.
//!
//! Coordinates (all angles from the vertical, positive clockwise, i.e. towards the walking
//! direction `+x`): `θ₁` the stance leg (hip at `r(sin θ₁, cos θ₁)` from the stance foot),
//! `θ₂` the swing leg (swing foot at `hip − r(sin θ₂, cos θ₂)`), `θ₃` the torso (torso mass at
//! `hip + L(sin θ₃, cos θ₃)`). The swing phase is `D(q)q̈ + C(q, q̇)q̇ + G(q) = Bu` with the
//! torques `u = (u₁, u₂)` acting between the torso and the stance leg and between the torso
//! and the swing leg. The impact of the swing foot is a rigid, plastic contact (Westervelt et
//! al. §3.4.2): an impulsive ground force at the swing foot, which is at rest afterwards,
//! followed by the relabelling of the legs.

/// A 3×3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];

/// Model parameters of the three-link walker (SI units; the defaults are the book's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThreeLink {
    /// Leg length `r` (m).
    pub r: f64,
    /// Mass of each leg `m` (kg), at the leg's midpoint.
    pub m: f64,
    /// Hip mass `M_H` (kg).
    pub mh: f64,
    /// Torso mass `M_T` (kg).
    pub mt: f64,
    /// Distance hip–torso mass `L` (m).
    pub l: f64,
    /// Gravity `g` (m/s²).
    pub g: f64,
}

impl Default for ThreeLink {
    /// `r = 1`, `m = 5`, `M_H = 15`, `M_T = 10`, `L = 0.5`, `g = 9.8` (Westervelt et al. 2007).
    fn default() -> Self {
        ThreeLink {
            r: 1.0,
            m: 5.0,
            mh: 15.0,
            mt: 10.0,
            l: 0.5,
            g: 9.8,
        }
    }
}

/// The state just after an impact, relabelled for the next step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impact {
    /// Post-impact configuration: the legs swapped, `(θ₂⁻, θ₁⁻, θ₃⁻)`.
    pub q: [f64; 3],
    /// Post-impact velocities in the new labels.
    pub dq: [f64; 3],
    /// Impulse of the ground on the new stance foot, `(tangential, normal)` (N·s).
    pub impulse: [f64; 2],
    /// Velocity of the old stance foot right after the impact (it lifts off).
    pub lift_off_velocity: [f64; 2],
}

impl ThreeLink {
    /// Total mass `2m + M_H + M_T`.
    pub fn total_mass(&self) -> f64 {
        2.0 * self.m + self.mh + self.mt
    }

    /// The inertia matrix `D(q)` of the swing phase (symmetric, positive definite).
    pub fn mass_matrix(&self, q: &[f64; 3]) -> Mat3 {
        let ThreeLink {
            r, m, mh, mt, l, ..
        } = *self;
        let d11 = (1.25 * m + mh + mt) * r * r;
        let d12 = -0.5 * m * r * r * (q[0] - q[1]).cos();
        let d13 = mt * r * l * (q[2] - q[0]).cos();
        [
            [d11, d12, d13],
            [d12, 0.25 * m * r * r, 0.0],
            [d13, 0.0, mt * l * l],
        ]
    }

    /// The Coriolis and centrifugal matrix `C(q, q̇)` (Christoffel symbols of `D`, so that
    /// `Ḋ − 2C` is skew-symmetric).
    pub fn coriolis(&self, q: &[f64; 3], dq: &[f64; 3]) -> Mat3 {
        let ThreeLink { r, m, mt, l, .. } = *self;
        let s12 = 0.5 * m * r * r * (q[0] - q[1]).sin();
        let s13 = mt * r * l * (q[2] - q[0]).sin();
        [
            [0.0, -s12 * dq[1], -s13 * dq[2]],
            [s12 * dq[0], 0.0, 0.0],
            [s13 * dq[0], 0.0, 0.0],
        ]
    }

    /// The gravity vector `G(q) = ∂V/∂q` of [`potential_energy`](Self::potential_energy).
    pub fn gravity(&self, q: &[f64; 3]) -> [f64; 3] {
        let ThreeLink {
            r, m, mh, mt, l, g, ..
        } = *self;
        [
            -(1.5 * m + mh + mt) * r * g * q[0].sin(),
            0.5 * m * r * g * q[1].sin(),
            -mt * l * g * q[2].sin(),
        ]
    }

    /// The input matrix `B`: `u₁` acts between torso and stance leg, `u₂` between torso and
    /// swing leg (relative angles `θ₃ − θ₁`, `θ₃ − θ₂`).
    pub fn input_matrix(&self) -> [[f64; 2]; 3] {
        [[-1.0, 0.0], [0.0, -1.0], [1.0, 1.0]]
    }

    /// The point masses `(mass, position)` relative to the stance foot: stance-leg midpoint,
    /// hip, torso, swing-leg midpoint.
    pub fn point_masses(&self, q: &[f64; 3]) -> [(f64, [f64; 2]); 4] {
        let hip = self.hip(q);
        let (r, l) = (self.r, self.l);
        [
            (self.m, [0.5 * r * q[0].sin(), 0.5 * r * q[0].cos()]),
            (self.mh, hip),
            (self.mt, [hip[0] + l * q[2].sin(), hip[1] + l * q[2].cos()]),
            (
                self.m,
                [hip[0] - 0.5 * r * q[1].sin(), hip[1] - 0.5 * r * q[1].cos()],
            ),
        ]
    }

    /// Hip position relative to the stance foot.
    pub fn hip(&self, q: &[f64; 3]) -> [f64; 2] {
        [self.r * q[0].sin(), self.r * q[0].cos()]
    }

    /// Swing-foot position relative to the stance foot.
    pub fn swing_foot(&self, q: &[f64; 3]) -> [f64; 2] {
        [
            self.r * (q[0].sin() - q[1].sin()),
            self.r * (q[0].cos() - q[1].cos()),
        ]
    }

    /// Potential energy `V(q) = g Σ mᵢ yᵢ` (stance foot at height 0).
    pub fn potential_energy(&self, q: &[f64; 3]) -> f64 {
        self.point_masses(q)
            .iter()
            .map(|(mi, p)| mi * self.g * p[1])
            .sum()
    }

    /// Kinetic energy `½ q̇ᵀ D(q) q̇`.
    pub fn kinetic_energy(&self, q: &[f64; 3], dq: &[f64; 3]) -> f64 {
        let d = self.mass_matrix(q);
        0.5 * quad3(&d, dq)
    }

    /// The swing-phase accelerations `q̈ = D⁻¹(Bu − Cq̇ − G)` (`None` if `D` is singular,
    /// which a physical model never is).
    pub fn acceleration(&self, q: &[f64; 3], dq: &[f64; 3], u: &[f64; 2]) -> Option<[f64; 3]> {
        let c = self.coriolis(q, dq);
        let g = self.gravity(q);
        let b = self.input_matrix();
        let rhs: [f64; 3] = std::array::from_fn(|i| {
            b[i][0] * u[0] + b[i][1] * u[1] - (0..3).map(|j| c[i][j] * dq[j]).sum::<f64>() - g[i]
        });
        solve(self.mass_matrix(q), rhs)
    }

    /// The impact map (Westervelt et al. 2007 §3.4.2). In the extended coordinates
    /// `q_e = (q, z₁, z₂)` (`z` the stance-foot position) with inertia `D_e` and `E = ∂p₂/∂q_e`
    /// (`p₂` the swing foot), the post-impact velocities and the impulse `F` solve
    /// `D_e q̇_e⁺ − Eᵀ F = D_e q̇_e⁻`, `E q̇_e⁺ = 0`, with `q̇_e⁻ = (q̇⁻, 0, 0)`. The legs are then
    /// relabelled (`θ₁ ↔ θ₂`). `None` if the linear system is singular.
    pub fn impact(&self, q: &[f64; 3], dq: &[f64; 3]) -> Option<Impact> {
        let de = self.extended_mass_matrix(q);
        let e = self.swing_foot_jacobian(q);
        let mut a = [[0.0; 7]; 7];
        let mut rhs = [0.0; 7];
        for i in 0..5 {
            for j in 0..5 {
                a[i][j] = de[i][j];
            }
            for k in 0..2 {
                a[i][5 + k] = -e[k][i];
                a[5 + k][i] = e[k][i];
            }
            rhs[i] = (0..3).map(|j| de[i][j] * dq[j]).sum();
        }
        let s = solve(a, rhs)?;
        Some(Impact {
            q: [q[1], q[0], q[2]],
            dq: [s[1], s[0], s[2]],
            impulse: [s[5], s[6]],
            lift_off_velocity: [s[3], s[4]],
        })
    }

    /// The inertia matrix of the extended coordinates `(θ₁, θ₂, θ₃, z₁, z₂)`:
    /// `[[D, Σ mᵢ ∂pᵢ/∂qᵀ], [·ᵀ, (2m + M_H + M_T) I]]`.
    pub fn extended_mass_matrix(&self, q: &[f64; 3]) -> [[f64; 5]; 5] {
        let d = self.mass_matrix(q);
        let ThreeLink {
            r, m, mh, mt, l, ..
        } = *self;
        let w1 = (1.5 * m + mh + mt) * r;
        // Σ mᵢ ∂(xᵢ, yᵢ)/∂θⱼ: the coupling between the joint angles and the base translation.
        let coupling = [
            [w1 * q[0].cos(), -w1 * q[0].sin()],
            [-0.5 * m * r * q[1].cos(), 0.5 * m * r * q[1].sin()],
            [mt * l * q[2].cos(), -mt * l * q[2].sin()],
        ];
        let mut de = [[0.0; 5]; 5];
        for i in 0..3 {
            for j in 0..3 {
                de[i][j] = d[i][j];
            }
            for k in 0..2 {
                de[i][3 + k] = coupling[i][k];
                de[3 + k][i] = coupling[i][k];
            }
        }
        de[3][3] = self.total_mass();
        de[4][4] = self.total_mass();
        de
    }

    /// `E = ∂p₂/∂q_e`: the Jacobian of the swing-foot position `z + r(sin θ₁ − sin θ₂,
    /// cos θ₁ − cos θ₂)` in the extended coordinates.
    pub fn swing_foot_jacobian(&self, q: &[f64; 3]) -> [[f64; 5]; 2] {
        let r = self.r;
        [
            [r * q[0].cos(), -r * q[1].cos(), 0.0, 1.0, 0.0],
            [-r * q[0].sin(), r * q[1].sin(), 0.0, 0.0, 1.0],
        ]
    }
}

/// `xᵀ A x` for a 3×3 `A`.
fn quad3(a: &Mat3, x: &[f64; 3]) -> f64 {
    (0..3)
        .map(|i| x[i] * (0..3).map(|j| a[i][j] * x[j]).sum::<f64>())
        .sum()
}

/// Solves `A x = b` by Gaussian elimination with partial pivoting; `None` when a pivot is
/// zero or not finite, or the solution is not finite.
pub fn solve<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    for col in 0..N {
        let piv = (col..N).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        let p = a[piv][col];
        if p == 0.0 || !p.is_finite() {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        let (pivot_row, b_col) = (a[col], b[col]);
        for (row, br) in a.iter_mut().zip(b.iter_mut()).skip(col + 1) {
            let f = row[col] / p;
            if f != 0.0 {
                for (x, pv) in row.iter_mut().zip(&pivot_row).skip(col) {
                    *x -= f * pv;
                }
                *br -= f * b_col;
            }
        }
    }
    let mut x = [0.0; N];
    for i in (0..N).rev() {
        let s: f64 = (i + 1..N).map(|k| a[i][k] * x[k]).sum();
        x[i] = (b[i] - s) / a[i][i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::walker::ode::Rk45;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_state(rng: &mut ChaCha8Rng) -> ([f64; 3], [f64; 3]) {
        let q = std::array::from_fn(|_| rng.random_range(-1.2..1.2));
        let dq = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
        (q, dq)
    }

    /// Velocities of the point masses by central differences of their positions along `q̇`.
    fn mass_velocities(w: &ThreeLink, q: &[f64; 3], dq: &[f64; 3]) -> [[f64; 2]; 4] {
        let h = 1e-6;
        let qp: [f64; 3] = std::array::from_fn(|i| q[i] + h * dq[i]);
        let qm: [f64; 3] = std::array::from_fn(|i| q[i] - h * dq[i]);
        let (pp, pm) = (w.point_masses(&qp), w.point_masses(&qm));
        std::array::from_fn(|k| {
            [
                (pp[k].1[0] - pm[k].1[0]) / (2.0 * h),
                (pp[k].1[1] - pm[k].1[1]) / (2.0 * h),
            ]
        })
    }

    /// `D(q)` is symmetric positive definite (Cholesky pivots > 0), and `½ q̇ᵀDq̇` is the sum of
    /// `½ mᵢ |vᵢ|²` of the point masses with velocities from finite differences.
    #[test]
    fn mass_matrix_is_spd_and_matches_the_point_masses() {
        let w = ThreeLink::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let (q, dq) = random_state(&mut rng);
            let d = w.mass_matrix(&q);
            for (i, row) in d.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    assert_eq!(*v, d[j][i]);
                }
            }
            // Cholesky.
            let mut l = [[0.0; 3]; 3];
            for i in 0..3 {
                for j in 0..=i {
                    let s: f64 = (0..j).map(|k| l[i][k] * l[j][k]).sum();
                    if i == j {
                        let p = d[i][i] - s;
                        assert!(p > 1e-9, "pivot {p} at q = {q:?}");
                        l[i][i] = p.sqrt();
                    } else {
                        l[i][j] = (d[i][j] - s) / l[j][j];
                    }
                }
            }
            let v = mass_velocities(&w, &q, &dq);
            let ke: f64 = w
                .point_masses(&q)
                .iter()
                .zip(&v)
                .map(|((mi, _), vi)| 0.5 * mi * (vi[0] * vi[0] + vi[1] * vi[1]))
                .sum();
            let ke_d = w.kinetic_energy(&q, &dq);
            assert!((ke - ke_d).abs() < 1e-6 * (1.0 + ke), "{ke} vs {ke_d}");
        }
    }

    /// `G = ∂V/∂q` against central differences of the potential energy of the point masses.
    #[test]
    fn gravity_is_the_gradient_of_the_potential() {
        let w = ThreeLink::default();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..50 {
            let (q, _) = random_state(&mut rng);
            let g = w.gravity(&q);
            for i in 0..3 {
                let h = 1e-6;
                let mut qp = q;
                let mut qm = q;
                qp[i] += h;
                qm[i] -= h;
                let fd = (w.potential_energy(&qp) - w.potential_energy(&qm)) / (2.0 * h);
                assert!(
                    (fd - g[i]).abs() < 1e-6 * (1.0 + g[i].abs()),
                    "{fd} vs {}",
                    g[i]
                );
            }
        }
    }

    /// `Ḋ − 2C` is skew-symmetric (`Ḋ` by central differences along `q̇`): the property that
    /// makes `C` the Christoffel-symbol form.
    #[test]
    fn d_dot_minus_two_c_is_skew() {
        let w = ThreeLink::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..50 {
            let (q, dq) = random_state(&mut rng);
            let h = 1e-6;
            let qp: [f64; 3] = std::array::from_fn(|i| q[i] + h * dq[i]);
            let qm: [f64; 3] = std::array::from_fn(|i| q[i] - h * dq[i]);
            let (dp, dm) = (w.mass_matrix(&qp), w.mass_matrix(&qm));
            let c = w.coriolis(&q, &dq);
            for i in 0..3 {
                for j in 0..3 {
                    let n = |i: usize, j: usize| (dp[i][j] - dm[i][j]) / (2.0 * h) - 2.0 * c[i][j];
                    assert!((n(i, j) + n(j, i)).abs() < 1e-6, "N + Nᵀ at ({i},{j})");
                }
            }
        }
    }

    /// The swing-phase vector field `(q̇, q̈)` of `w` with zero torques.
    fn unactuated(w: &ThreeLink) -> impl Fn(f64, &[f64; 6]) -> [f64; 6] + '_ {
        move |_, y| {
            let a = w
                .acceleration(&[y[0], y[1], y[2]], &[y[3], y[4], y[5]], &[0.0, 0.0])
                .unwrap();
            [y[3], y[4], y[5], a[0], a[1], a[2]]
        }
    }

    /// With `u = 0` the swing dynamics are conservative: `½q̇ᵀDq̇ + V` stays constant along an
    /// RK45 run (to the integration tolerance), while the state moves substantially.
    #[test]
    fn unactuated_swing_conserves_energy() {
        let w = ThreeLink::default();
        let rk = Rk45 {
            rtol: 1e-9,
            atol: 1e-9,
            ..Rk45::default()
        };
        let y0 = [0.1, -0.2, 0.3, 0.5, -1.0, 0.7];
        let energy = |y: &[f64; 6]| {
            let q = [y[0], y[1], y[2]];
            let dq = [y[3], y[4], y[5]];
            w.kinetic_energy(&q, &dq) + w.potential_energy(&q)
        };
        let e0 = energy(&y0);
        let mut worst: f64 = 0.0;
        let end = rk
            .integrate(
                unactuated(&w),
                |_, _| [],
                [],
                0.0,
                y0,
                0.5,
                |s| {
                    worst = worst.max((energy(&s.interpolate(s.t0 + s.h)) - e0).abs());
                },
            )
            .unwrap();
        assert!(worst < 1e-6 * e0.abs(), "energy drift {worst} of {e0}");
        let moved: f64 = (0..3).map(|i| (end.y[i] - y0[i]).abs()).sum();
        assert!(moved > 0.1, "the state barely moved: {:?}", end.y);
        // The check is sensitive to the dynamics: the wrong model's motion drifts.
        let w2 = ThreeLink {
            m: 6.0,
            ..ThreeLink::default()
        };
        let wrong = rk
            .integrate(
                // Accelerations of a model with a different leg mass: its energy is not
                // this model's, so it must drift.
                unactuated(&w2),
                |_, _| [],
                [],
                0.0,
                y0,
                0.5,
                |_| {},
            )
            .unwrap();
        assert!((energy(&wrong.y) - e0).abs() > 100.0 * worst.max(1e-9));
    }

    /// The impact map: the legs are relabelled, the new stance foot (the old swing foot) is
    /// at rest afterwards, angular momentum about it is conserved (the impulse acts there),
    /// and kinetic energy does not increase (plastic impact).
    #[test]
    fn impact_conserves_angular_momentum_about_the_new_stance_foot() {
        let w = ThreeLink::default();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let th = std::f64::consts::PI / 8.0;
        for case in 0..40 {
            // Both feet on the ground (θ₂ = −θ₁); a forward-moving hip.
            let q = [th, -th, rng.random_range(-0.5..0.8)];
            let dq = [
                rng.random_range(0.5..3.0),
                rng.random_range(-3.0..1.0),
                rng.random_range(-1.0..1.0),
            ];
            let imp = w.impact(&q, &dq).unwrap();
            assert_eq!(imp.q, [q[1], q[0], q[2]]);
            // Extended post-impact velocities in the old labels.
            let dqe = [
                imp.dq[1],
                imp.dq[0],
                imp.dq[2],
                imp.lift_off_velocity[0],
                imp.lift_off_velocity[1],
            ];
            let e = w.swing_foot_jacobian(&q);
            for row in &e {
                let v: f64 = row.iter().zip(&dqe).map(|(a, b)| a * b).sum();
                assert!(v.abs() < 1e-10, "impact foot moves at {v}");
            }
            // Angular momentum about the impact point P = swing foot, before and after.
            let p = w.swing_foot(&q);
            let masses = w.point_masses(&q);
            let momentum = |v: &[[f64; 2]; 4], base: [f64; 2]| -> f64 {
                masses
                    .iter()
                    .zip(v)
                    .map(|((mi, pos), vi)| {
                        let (rx, ry) = (pos[0] - p[0], pos[1] - p[1]);
                        let (vx, vy) = (vi[0] + base[0], vi[1] + base[1]);
                        mi * (rx * vy - ry * vx)
                    })
                    .sum()
            };
            let before = momentum(&mass_velocities(&w, &q, &dq), [0.0, 0.0]);
            let dq_old_labels = [dqe[0], dqe[1], dqe[2]];
            let after = momentum(
                &mass_velocities(&w, &q, &dq_old_labels),
                imp.lift_off_velocity,
            );
            assert!(
                (before - after).abs() < 1e-6 * (1.0 + before.abs()),
                "case {case}: {before} vs {after}"
            );
            // The same in the new labels: the new stance foot is the origin of the next
            // step, so the angular momentum about it from the relabelled state (with the
            // base at rest) is the same number.
            let masses_new = w.point_masses(&imp.q);
            let v_new = mass_velocities(&w, &imp.q, &imp.dq);
            let after_new: f64 = masses_new
                .iter()
                .zip(&v_new)
                .map(|((mi, pos), vi)| mi * (pos[0] * vi[1] - pos[1] * vi[0]))
                .sum();
            assert!((before - after_new).abs() < 1e-6 * (1.0 + before.abs()));
            let ke0 = w.kinetic_energy(&q, &dq);
            let ke1 = w.kinetic_energy(&imp.q, &imp.dq);
            assert!(ke1 <= ke0 + 1e-9, "impact gained energy: {ke0} -> {ke1}");
        }
    }

    #[test]
    fn solve_matches_a_known_system_and_rejects_singular_ones() {
        let a = [[2.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 4.0]];
        let x = [1.0, -2.0, 0.5];
        let b: [f64; 3] = std::array::from_fn(|i| (0..3).map(|j| a[i][j] * x[j]).sum());
        let s = solve(a, b).unwrap();
        for i in 0..3 {
            assert!((s[i] - x[i]).abs() < 1e-14);
        }
        assert!(solve([[1.0, 2.0], [2.0, 4.0]], [1.0, 1.0]).is_none());
        assert!(solve([[f64::NAN, 0.0], [0.0, 1.0]], [1.0, 1.0]).is_none());
    }
}
