//! Discrete dynamic movement primitives (Ijspeert, Nakanishi, Hoffmann, Pastor & Schaal,
//! *Neural Computation* 25, 2013), used as the scoop's trajectory tracker (spec §4.1: "scooping
//! uses a DMP tracker").
//!
//! Per coordinate `y` with goal `g`, start `y0` and duration `τ`:
//! `τ ż = α_z (β_z (g − y) − z) + f(s)`, `τ ẏ = z`, `τ ṡ = −α_s s`, with the forcing term
//! `f(s) = s (g − y0) Σ ψ_i(s) w_i / Σ ψ_i(s)` and Gaussian bases `ψ_i = exp(−h_i (s − c_i)²)`.
//! The weights are fitted by locally weighted regression to a demonstration, here the
//! speed-capped piecewise-linear path through the scoop's waypoints; the rollout is a smooth
//! version of that path that starts at rest and ends at the goal.

use super::error::{positive, K2dError};
use super::geometry::Pose;

/// DMP gains and basis size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DmpSettings {
    /// Spring gain `α_z`.
    pub alpha_z: f64,
    /// Damping ratio factor `β_z` (critically damped at `α_z / 4`).
    pub beta_z: f64,
    /// Canonical-system decay `α_s`.
    pub alpha_s: f64,
    /// Number of basis functions.
    pub n_basis: usize,
}

impl Default for DmpSettings {
    fn default() -> Self {
        Self {
            alpha_z: 25.0,
            beta_z: 25.0 / 4.0,
            alpha_s: 4.0,
            n_basis: 100,
        }
    }
}

/// A fitted DMP over three coordinates (x, y, angle).
#[derive(Debug, Clone, PartialEq)]
pub struct Dmp {
    settings: DmpSettings,
    tau: f64,
    y0: [f64; 3],
    goal: [f64; 3],
    centers: Vec<f64>,
    widths: Vec<f64>,
    weights: [Vec<f64>; 3],
}

fn amplitude(g: f64, y0: f64) -> f64 {
    if (g - y0).abs() > 1e-6 {
        g - y0
    } else {
        1.0
    }
}

impl Dmp {
    /// Fits a DMP to a demonstration sampled every `dt` (at least three samples).
    pub fn fit(demo: &[Pose], dt: f64, settings: DmpSettings) -> Result<Self, K2dError> {
        positive("dmp dt", dt)?;
        if demo.len() < 3 {
            return Err(K2dError::InvalidParameter {
                what: "dmp demonstration length",
                value: demo.len() as f64,
                reason: "needs at least three samples",
            });
        }
        if settings.n_basis < 2 {
            return Err(K2dError::InvalidParameter {
                what: "dmp basis functions",
                value: settings.n_basis as f64,
                reason: "needs at least two",
            });
        }
        let n = demo.len();
        let tau = (n - 1) as f64 * dt;
        let coords = |p: &Pose| [p.x, p.y, p.angle];
        let y0 = coords(&demo[0]);
        let goal = coords(&demo[n - 1]);
        let nb = settings.n_basis;
        let centers: Vec<f64> = (0..nb)
            .map(|i| (-settings.alpha_s * i as f64 / (nb - 1) as f64).exp())
            .collect();
        let widths: Vec<f64> = centers
            .iter()
            .map(|c| (nb as f64).powf(1.5) / c / settings.alpha_s)
            .collect();
        let s_of = |k: usize| (-settings.alpha_s * k as f64 * dt / tau).exp();
        let mut weights: [Vec<f64>; 3] = [vec![0.0; nb], vec![0.0; nb], vec![0.0; nb]];
        for d in 0..3 {
            let y: Vec<f64> = demo.iter().map(|p| coords(p)[d]).collect();
            // Velocities and accelerations by finite differences, starting and ending at rest.
            let v: Vec<f64> = (0..n)
                .map(|k| {
                    if k == 0 || k == n - 1 {
                        0.0
                    } else {
                        (y[k + 1] - y[k - 1]) / (2.0 * dt)
                    }
                })
                .collect();
            let a: Vec<f64> = (0..n)
                .map(|k| {
                    let prev = if k == 0 { v[0] } else { v[k - 1] };
                    let next = if k == n - 1 { v[n - 1] } else { v[k + 1] };
                    (next - prev) / (2.0 * dt)
                })
                .collect();
            let amp = amplitude(goal[d], y0[d]);
            for i in 0..nb {
                let mut num = 0.0;
                let mut den = 0.0;
                for k in 0..n {
                    let s = s_of(k);
                    let f_target = tau * tau * a[k]
                        - settings.alpha_z * (settings.beta_z * (goal[d] - y[k]) - tau * v[k]);
                    let psi = (-widths[i] * (s - centers[i]).powi(2)).exp();
                    num += s * psi * f_target;
                    den += s * s * psi;
                }
                weights[d][i] = if den > 1e-300 { num / (den * amp) } else { 0.0 };
            }
        }
        Ok(Self {
            settings,
            tau,
            y0,
            goal,
            centers,
            widths,
            weights,
        })
    }

    /// Duration of the demonstration.
    pub fn duration(&self) -> f64 {
        self.tau
    }

    /// Integrates the DMP from rest at its start for `steps` steps of `dt` (semi-implicit
    /// Euler); returns the poses after each step.
    pub fn rollout(&self, dt: f64, steps: usize) -> Vec<Pose> {
        let st = &self.settings;
        let mut y = self.y0;
        let mut z = [0.0; 3];
        let mut s = 1.0f64;
        let mut out = Vec::with_capacity(steps);
        for _ in 0..steps {
            let mut sum_psi = 0.0;
            let mut acc = [0.0; 3];
            for i in 0..self.centers.len() {
                let psi = (-self.widths[i] * (s - self.centers[i]).powi(2)).exp();
                sum_psi += psi;
                for (d, a) in acc.iter_mut().enumerate() {
                    *a += psi * self.weights[d][i];
                }
            }
            for d in 0..3 {
                let f = if sum_psi > 1e-300 {
                    s * amplitude(self.goal[d], self.y0[d]) * acc[d] / sum_psi
                } else {
                    0.0
                };
                let zdot = (st.alpha_z * (st.beta_z * (self.goal[d] - y[d]) - z[d]) + f) / self.tau;
                z[d] += zdot * dt;
                y[d] += z[d] / self.tau * dt;
            }
            s -= st.alpha_s * s / self.tau * dt;
            out.push(Pose::new(y[0], y[1], y[2]));
        }
        out
    }
}

/// The demonstration the scoop's DMP is fitted to: the piecewise-linear path through
/// `waypoints`, traversed at constant speed so that its length in (x, y, angle) space takes
/// `length / max_speed` seconds (reference code `apply_dmp_control`), sampled every `dt`.
pub fn linear_demo(waypoints: &[Pose], max_speed: f64, dt: f64) -> Result<Vec<Pose>, K2dError> {
    positive("dmp max speed", max_speed)?;
    positive("dmp dt", dt)?;
    if waypoints.len() < 2 {
        return Err(K2dError::InvalidParameter {
            what: "dmp waypoints",
            value: waypoints.len() as f64,
            reason: "needs at least two",
        });
    }
    let seg = |a: &Pose, b: &Pose| {
        ((b.x - a.x).powi(2) + (b.y - a.y).powi(2) + (b.angle - a.angle).powi(2)).sqrt()
    };
    let lengths: Vec<f64> = waypoints.windows(2).map(|w| seg(&w[0], &w[1])).collect();
    let total: f64 = lengths.iter().sum();
    let steps = ((total / max_speed / dt).floor() as usize + 1).max(2);
    let mut out = Vec::with_capacity(steps + 1);
    for k in 0..=steps {
        let arc = total * k as f64 / steps as f64;
        let mut acc = 0.0;
        let mut pose = *waypoints.last().unwrap_or(&waypoints[0]);
        for (i, &l) in lengths.iter().enumerate() {
            if arc <= acc + l || i == lengths.len() - 1 {
                let t = if l > 0.0 {
                    ((arc - acc) / l).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                pose = waypoints[i].lerp(&waypoints[i + 1], t);
                break;
            }
            acc += l;
        }
        out.push(pose);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rollout_tracks_the_demonstration_and_reaches_the_goal() {
        let dt = 0.01;
        let wps = [
            Pose::new(0.0, 0.0, 0.0),
            Pose::new(1.0, 0.5, 0.0),
            Pose::new(2.0, 0.5, -1.5),
            Pose::new(2.0, 2.5, -1.5),
        ];
        let demo = linear_demo(&wps, 1.0, dt).unwrap();
        let dmp = Dmp::fit(&demo, dt, DmpSettings::default()).unwrap();
        let roll = dmp.rollout(dt, demo.len() + 50);
        let end = roll.last().unwrap();
        let goal = wps[3];
        assert!(end.metric(&goal) < 0.05, "end {end:?}");
        // Close to the demonstration along the way (a smoothed copy of it).
        let worst = demo
            .iter()
            .zip(&roll)
            .map(|(a, b)| ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt())
            .fold(0.0, f64::max);
        assert!(worst < 0.25, "max deviation {worst}");
        // Starts at rest: the first step moves far less than the demo speed would.
        let first = roll[0];
        assert!(((first.x).powi(2) + (first.y).powi(2)).sqrt() < 0.01);
    }

    #[test]
    fn too_short_demonstrations_are_rejected() {
        assert!(Dmp::fit(&[Pose::default(); 2], 0.01, DmpSettings::default()).is_err());
        assert!(linear_demo(&[Pose::default()], 1.0, 0.01).is_err());
        assert!(linear_demo(&[Pose::default(); 2], f64::NAN, 0.01).is_err());
    }
}
