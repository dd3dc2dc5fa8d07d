//! Numerical inverse kinematics for one PR2 arm: damped least squares with joint limits and
//! random restarts (spec §6: "numeric damped-least-squares IK replacing IKFast").
//!
//! One iteration at configuration `q` with tool pose `T(q)` and target `T*`:
//! `e = [p* − p ; log(R* Rᵀ)]` (position error and rotation vector in the world frame),
//! `Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` with the 6 × 7 Jacobian `J` of `k` (Wampler's damped least
//! squares), the step scaled so no joint moves more than `max_step`, and the result clamped to
//! the joint limits (continuous joints wrap). A run stops at `pos_tol` / `rot_tol`; when it
//! stalls, the next restart begins from a configuration drawn uniformly within the limits
//! (the first start is the caller's seed configuration). A start is abandoned when its error
//! has not dropped by 1 % in 25 iterations.

use k::nalgebra as na;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::error::{check_finite, K3dError};
use super::model::{Arm, Iso, Pr2};

/// Settings of [`solve_ik`].
#[derive(Debug, Clone, PartialEq)]
pub struct IkSettings {
    /// Damping λ of the least-squares step.
    pub damping: f64,
    /// Iterations per start.
    pub max_iters: usize,
    /// Random restarts after the first start.
    pub restarts: usize,
    /// Position tolerance (m).
    pub pos_tol: f64,
    /// Rotation tolerance (rad).
    pub rot_tol: f64,
    /// Largest change of one joint per iteration (rad or m).
    pub max_step: f64,
    /// Seed of the restart configurations.
    pub seed: u64,
}

impl Default for IkSettings {
    fn default() -> Self {
        Self {
            damping: 0.02,
            max_iters: 300,
            restarts: 60,
            pos_tol: 1e-4,
            rot_tol: 1e-3,
            max_step: 0.3,
            seed: 0,
        }
    }
}

/// A solved IK query.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// The full configuration (only the arm's joints differ from the seed).
    pub q: Vec<f64>,
    /// Remaining position error (m).
    pub pos_err: f64,
    /// Remaining rotation error (rad).
    pub rot_err: f64,
    /// Restarts used (0: the first start converged).
    pub restarts: usize,
}

/// Position and rotation error `[p* − p ; log(R* Rᵀ)]` between `target` and `current`.
pub fn pose_error(target: &Iso, current: &Iso) -> na::Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    na::Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

fn check_iso(what: &'static str, t: &Iso) -> Result<(), K3dError> {
    let q = t.rotation.quaternion();
    check_finite(
        what,
        &[
            t.translation.x,
            t.translation.y,
            t.translation.z,
            q.w,
            q.i,
            q.j,
            q.k,
        ],
    )
}

/// Solves IK for `arm` to bring its tool frame to `target`, starting from `seed_q` (the other
/// joints keep their values). Leaves the model at the solution on success and at `seed_q` on
/// failure. Errors: a malformed seed or target, or [`K3dError::Unreachable`] when no start
/// converges within the limits.
pub fn solve_ik(
    pr2: &Pr2,
    arm: Arm,
    target: &Iso,
    seed_q: &[f64],
    s: &IkSettings,
) -> Result<IkSolution, K3dError> {
    check_iso("IK target", target)?;
    pr2.check_config(seed_q)?;
    for (what, v) in [
        ("IK damping", s.damping),
        ("IK tolerance", s.pos_tol),
        ("IK tolerance", s.rot_tol),
        ("IK step", s.max_step),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(K3dError::OutOfRange {
                what,
                index: 0,
                name: what.into(),
                value: v,
                lo: 0.0,
                hi: f64::INFINITY,
            });
        }
    }
    let idx = pr2.arm_indices(arm);
    let joints = pr2.joints();
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let mut best = (f64::INFINITY, f64::INFINITY);
    let mut q = seed_q.to_vec();
    let lambda2 = s.damping * s.damping;
    for attempt in 0..=s.restarts {
        if attempt > 0 {
            for &i in &idx {
                q[i] = rng.random_range(joints[i].lower..=joints[i].upper);
            }
        }
        let mut run_best = f64::INFINITY;
        let mut since_improved = 0;
        for _ in 0..s.max_iters {
            pr2.set_config(&q)?;
            let e = pose_error(target, &pr2.tool_pose(arm));
            let pe = e.fixed_rows::<3>(0).norm();
            let re = e.fixed_rows::<3>(3).norm();
            if pe + re < best.0 + best.1 {
                best = (pe, re);
            }
            // A start that stops improving (a joint limit or a singularity) is abandoned.
            if pe + re < 0.99 * run_best {
                run_best = pe + re;
                since_improved = 0;
            } else {
                since_improved += 1;
                if since_improved > 25 {
                    break;
                }
            }
            if pe < s.pos_tol && re < s.rot_tol {
                return Ok(IkSolution {
                    q,
                    pos_err: pe,
                    rot_err: re,
                    restarts: attempt,
                });
            }
            let j = pr2.arm_jacobian(arm);
            let jjt = &j * j.transpose() + na::DMatrix::<f64>::identity(6, 6) * lambda2;
            let Some(chol) = jjt.cholesky() else { break };
            let ev = na::DVector::from_column_slice(e.as_slice());
            let dq = j.transpose() * chol.solve(&ev);
            let big = dq.amax();
            let scale = if big > s.max_step {
                s.max_step / big
            } else {
                1.0
            };
            if !(scale * big).is_finite() {
                break;
            }
            for (c, &i) in idx.iter().enumerate() {
                q[i] = joints[i].clamp(q[i] + scale * dq[c]);
            }
        }
    }
    pr2.set_config(seed_q)?;
    Err(K3dError::Unreachable {
        arm: arm.name(),
        target: [
            target.translation.x,
            target.translation.y,
            target.translation.z,
        ],
        pos_err: best.0,
        rot_err: best.1,
        restarts: s.restarts,
    })
}

/// IK whose solution is also collision-free in `model`: the first try starts from `seed_q`,
/// try `k ≥ 1` from a configuration drawn with seed `s.seed + k`; the first collision-free
/// solution wins. [`K3dError::Unreachable`] when no try converges; [`K3dError::InCollision`]
/// when every converged solution collides.
pub fn solve_ik_free(
    pr2: &Pr2,
    model: &super::collision::CollisionModel,
    arm: Arm,
    target: &Iso,
    seed_q: &[f64],
    s: &IkSettings,
    tries: usize,
) -> Result<IkSolution, K3dError> {
    let idx = pr2.arm_indices(arm);
    let mut last_contact = None;
    let mut last_err = None;
    for k in 0..tries.max(1) {
        let mut start = seed_q.to_vec();
        let mut settings = s.clone();
        settings.seed = s.seed.wrapping_add(k as u64);
        if k > 0 {
            let mut rng = ChaCha8Rng::seed_from_u64(settings.seed ^ 0x9e37_79b9_7f4a_7c15);
            for &i in &idx {
                let j = &pr2.joints()[i];
                start[i] = rng.random_range(j.lower..=j.upper);
            }
        }
        match solve_ik(pr2, arm, target, &start, &settings) {
            Ok(sol) => match model.check(pr2, &sol.q)? {
                None => return Ok(sol),
                Some(c) => last_contact = Some(c),
            },
            Err(e @ K3dError::Unreachable { .. }) => last_err = Some(e),
            Err(e) => return Err(e),
        }
    }
    pr2.set_config(seed_q)?;
    match (last_contact, last_err) {
        (Some(c), _) => Err(K3dError::InCollision {
            what: "IK solution",
            detail: format!("{} touches {}", c.a, c.b),
        }),
        (None, Some(e)) => Err(e),
        (None, None) => Err(K3dError::NoPath { iterations: 0 }),
    }
}
