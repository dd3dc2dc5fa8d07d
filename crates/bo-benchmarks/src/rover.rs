//! Rover trajectory planning, 60-D (thesis §8.5 "Optimizing rover trajectories"; ch. 8 spec
//! §5.4, geometry from the authors' EBO code).
//!
//! `x ∈ [0, 1]^60` maps to `p = −0.1 + 1.2 x`, read as 30 way-points `P_i = (p_{2i}, p_{2i+1})`.
//! The trajectory is the least-squares cubic Bézier curve through them at chord-length
//! parameters (what scipy's `splprep(k=3)` with its default smoothing returns for any 30 points
//! in `[−0.1, 1.1]²`). Its cost is the line integral of the point cost
//! `q(p) = 0.05 + 20·[p in an obstacle or p ∉ [0, 1)²]` (trapezoid rule over 1000 equally
//! spaced curve parameters) plus `10‖c(0) − s‖₁ + 10‖c(1) − g‖₁`, start `s = (0.05, 0.05)`,
//! goal `g = (0.95, 0.95)`. Reward `f = 5 − cost`.

use std::sync::OnceLock;

use bo_acquisition::objective::{check_input, EvalError, Objective};
use rand::RngCore;
use rand_distr::{Distribution, Normal};

use crate::rover_obstacles::{ROVER_OBSTACLE_CENTRES, ROVER_OBSTACLE_SIDE};

/// Input dimension.
pub const ROVER_DIM: usize = 60;
/// Number of way-points.
pub const ROVER_WAYPOINTS: usize = 30;
/// Start of the rover.
pub const ROVER_START: [f64; 2] = [0.05, 0.05];
/// Goal of the rover.
pub const ROVER_GOAL: [f64; 2] = [0.95, 0.95];
/// Constant added to the negated cost (`b = 5`).
pub const ROVER_OFFSET: f64 = 5.0;
/// Cost per unit length in free space.
pub const ROVER_FREE_COST: f64 = 0.05;
/// Extra cost per unit length inside an obstacle or outside `[0, 1)²`.
pub const ROVER_COLLISION_COST: f64 = 20.0;
/// Weight of the L1 start and goal misses (`λ = −10` in the thesis' sign convention).
pub const ROVER_ENDPOINT_WEIGHT: f64 = 10.0;
/// Number of curve samples of the trapezoid rule.
pub const ROVER_CURVE_SAMPLES: usize = 1000;
/// Default standard deviation of the way-point noise of `eval_noisy` (as in the EBO code).
pub const ROVER_WAYPOINT_NOISE_SD: f64 = 1e-4;

/// Which points the start/goal miss penalty uses (ch. 8 pitfall 18).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EndpointMode {
    /// The curve's end points `c(0)`, `c(1)` (the authors' code; default).
    #[default]
    CurveEnds,
    /// The first and last way-points (the thesis formula).
    Waypoints,
}

/// A cubic Bézier curve `c(t) = Σ_j C_j B_{j,3}(t)`, `t ∈ [0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CubicBezier {
    /// The four control points.
    pub control: [[f64; 2]; 4],
}

/// The cubic Bernstein basis `[(1−t)³, 3t(1−t)², 3t²(1−t), t³]`.
fn bernstein(t: f64) -> [f64; 4] {
    let s = 1.0 - t;
    [s * s * s, 3.0 * t * s * s, 3.0 * t * t * s, t * t * t]
}

impl CubicBezier {
    /// The point `c(t)`.
    pub fn eval(&self, t: f64) -> [f64; 2] {
        let b = bernstein(t);
        let mut p = [0.0; 2];
        for (bj, c) in b.iter().zip(&self.control) {
            p[0] += bj * c[0];
            p[1] += bj * c[1];
        }
        p
    }

    /// Least-squares fit to `points` at chord-length parameters `u_i = L_i / L_total`
    /// (`u_i = i/(m−1)` if all points coincide), as scipy's `splprep` parameterises them.
    ///
    /// The 4 × 4 normal equations are solved by Cholesky. They are singular only when the
    /// points have fewer than four distinct parameters (e.g. long runs of repeated points);
    /// then a ridge of `1e-10 × max diag` selects one of the equally good fits.
    pub fn fit(points: &[[f64; 2]]) -> CubicBezier {
        let m = points.len();
        let mut u = vec![0.0; m];
        for i in 1..m {
            let d = (points[i][0] - points[i - 1][0]).hypot(points[i][1] - points[i - 1][1]);
            u[i] = u[i - 1] + d;
        }
        let total = u[m.saturating_sub(1)];
        if total > 0.0 {
            u.iter_mut().for_each(|ui| *ui /= total);
        } else {
            let denom = (m.max(2) - 1) as f64;
            u.iter_mut()
                .enumerate()
                .for_each(|(i, ui)| *ui = i as f64 / denom);
        }
        let mut normal = [[0.0; 4]; 4];
        let mut rhs = [[0.0; 2]; 4];
        for (ui, p) in u.iter().zip(points) {
            let b = bernstein(*ui);
            for j in 0..4 {
                for k in 0..4 {
                    normal[j][k] += b[j] * b[k];
                }
                rhs[j][0] += b[j] * p[0];
                rhs[j][1] += b[j] * p[1];
            }
        }
        let control = solve_spd4(normal, rhs).unwrap_or_else(|| {
            let max_diag = (0..4).map(|j| normal[j][j]).fold(0.0, f64::max);
            let mut ridged = normal;
            for (j, row) in ridged.iter_mut().enumerate() {
                row[j] += 1e-10 * max_diag.max(f64::MIN_POSITIVE);
            }
            solve_spd4(ridged, rhs).unwrap_or([points[0]; 4])
        });
        CubicBezier { control }
    }
}

/// Solves `A X = B` for symmetric positive-definite 4 × 4 `A` by Cholesky; `None` if a
/// pivot is not clearly positive.
fn solve_spd4(a: [[f64; 4]; 4], b: [[f64; 2]; 4]) -> Option<[[f64; 2]; 4]> {
    let max_diag = (0..4).map(|j| a[j][j]).fold(0.0, f64::max);
    let mut l = [[0.0; 4]; 4];
    for j in 0..4 {
        let d = a[j][j] - l[j][..j].iter().map(|v| v * v).sum::<f64>();
        if d.is_nan() || d <= 1e-12 * max_diag {
            return None;
        }
        l[j][j] = d.sqrt();
        for i in j + 1..4 {
            let dot: f64 = l[i][..j].iter().zip(&l[j][..j]).map(|(p, q)| p * q).sum();
            l[i][j] = (a[i][j] - dot) / l[j][j];
        }
    }
    let mut x = [[0.0; 2]; 4];
    for c in 0..2 {
        let mut y = [0.0; 4];
        for i in 0..4 {
            let mut s = b[i][c];
            for k in 0..i {
                s -= l[i][k] * y[k];
            }
            y[i] = s / l[i][i];
        }
        for i in (0..4).rev() {
            let mut s = y[i];
            for k in i + 1..4 {
                s -= l[k][i] * x[k][c];
            }
            x[i][c] = s / l[i][i];
        }
    }
    Some(x)
}

/// Uniform grid over `[0, 1)²` with, per cell, the obstacles overlapping it, so that a point
/// test looks at one or two squares instead of all 113.
struct ObstacleGrid {
    cells: Vec<Vec<u16>>,
}

const GRID: usize = 20;

impl ObstacleGrid {
    fn build() -> Self {
        let mut cells = vec![Vec::new(); GRID * GRID];
        let h = 0.5 * ROVER_OBSTACLE_SIDE;
        let cell = |v: f64| ((v * GRID as f64).floor().clamp(0.0, (GRID - 1) as f64)) as usize;
        for (k, c) in ROVER_OBSTACLE_CENTRES.iter().enumerate() {
            for ix in cell(c[0] - h)..=cell(c[0] + h) {
                for iy in cell(c[1] - h)..=cell(c[1] + h) {
                    cells[ix * GRID + iy].push(k as u16);
                }
            }
        }
        ObstacleGrid { cells }
    }

    fn get() -> &'static ObstacleGrid {
        static GRID_CELLS: OnceLock<ObstacleGrid> = OnceLock::new();
        GRID_CELLS.get_or_init(ObstacleGrid::build)
    }

    /// Whether `p ∈ [0, 1)²` lies in some obstacle (half-open squares).
    fn hits(&self, p: [f64; 2]) -> bool {
        let ix = ((p[0] * GRID as f64) as usize).min(GRID - 1);
        let iy = ((p[1] * GRID as f64) as usize).min(GRID - 1);
        self.cells[ix * GRID + iy]
            .iter()
            .any(|&k| in_square(p, ROVER_OBSTACLE_CENTRES[k as usize]))
    }
}

/// Half-open membership `c − side/2 ≤ p < c + side/2` in both coordinates.
fn in_square(p: [f64; 2], c: [f64; 2]) -> bool {
    let h = 0.5 * ROVER_OBSTACLE_SIDE;
    c[0] - h <= p[0] && p[0] < c[0] + h && c[1] - h <= p[1] && p[1] < c[1] + h
}

/// Whether `p` is in collision: inside an obstacle or outside `[0, 1)²`.
pub fn in_collision(p: [f64; 2]) -> bool {
    let inside = (0.0..1.0).contains(&p[0]) && (0.0..1.0).contains(&p[1]);
    !inside || ObstacleGrid::get().hits(p)
}

/// The same test by brute force over all obstacles (reference for tests).
pub fn in_collision_brute_force(p: [f64; 2]) -> bool {
    let inside = (0.0..1.0).contains(&p[0]) && (0.0..1.0).contains(&p[1]);
    !inside || ROVER_OBSTACLE_CENTRES.iter().any(|&c| in_square(p, c))
}

/// Point cost `q(p) = 0.05 + 20·[in collision]`.
pub fn point_cost(p: [f64; 2]) -> f64 {
    ROVER_FREE_COST
        + if in_collision(p) {
            ROVER_COLLISION_COST
        } else {
            0.0
        }
}

/// Trapezoid line integral `Σ ‖p_{i+1} − p_i‖ (q_i + q_{i+1}) / 2` along a polyline.
pub fn path_cost(points: &[[f64; 2]]) -> f64 {
    let mut cost = 0.0;
    let mut prev = match points.first() {
        Some(&p) => (p, point_cost(p)),
        None => return 0.0,
    };
    for &p in &points[1..] {
        let q = point_cost(p);
        let len = (p[0] - prev.0[0]).hypot(p[1] - prev.0[1]);
        cost += len * 0.5 * (prev.1 + q);
        prev = (p, q);
    }
    cost
}

/// Way-points `P_i = (p_{2i}, p_{2i+1})` with `p = −0.1 + 1.2 x`.
pub fn waypoints_from_unit(x: &[f64]) -> Vec<[f64; 2]> {
    x.chunks_exact(2)
        .map(|c| [-0.1 + 1.2 * c[0], -0.1 + 1.2 * c[1]])
        .collect()
}

/// The inverse of [`waypoints_from_unit`]: `x = (p + 0.1) / 1.2`, flattened.
pub fn unit_from_waypoints(points: &[[f64; 2]]) -> Vec<f64> {
    points
        .iter()
        .flat_map(|p| [(p[0] + 0.1) / 1.2, (p[1] + 0.1) / 1.2])
        .collect()
}

/// The rover task.
#[derive(Debug, Clone, PartialEq)]
pub struct Rover60 {
    /// Standard deviation of the per-coordinate way-point noise of `eval_noisy`
    /// ([`ROVER_WAYPOINT_NOISE_SD`]; 0 makes `eval_noisy` equal `eval`).
    pub waypoint_noise_sd: f64,
    /// Start/goal penalty convention.
    pub endpoint_mode: EndpointMode,
}

impl Default for Rover60 {
    fn default() -> Self {
        Rover60 {
            waypoint_noise_sd: ROVER_WAYPOINT_NOISE_SD,
            endpoint_mode: EndpointMode::CurveEnds,
        }
    }
}

impl Rover60 {
    /// The task as in the authors' code.
    pub fn new() -> Self {
        Self::default()
    }

    /// Total cost of the trajectory through `waypoints` (30 points in raw coordinates).
    pub fn cost_of_waypoints(&self, waypoints: &[[f64; 2]]) -> f64 {
        let curve = CubicBezier::fit(waypoints);
        let n = ROVER_CURVE_SAMPLES;
        let samples: Vec<[f64; 2]> = (0..n)
            .map(|i| curve.eval(i as f64 / (n - 1) as f64))
            .collect();
        let (first, last) = match self.endpoint_mode {
            EndpointMode::CurveEnds => (samples[0], samples[n - 1]),
            EndpointMode::Waypoints => (waypoints[0], waypoints[waypoints.len() - 1]),
        };
        let l1 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() + (a[1] - b[1]).abs();
        path_cost(&samples)
            + ROVER_ENDPOINT_WEIGHT * (l1(first, ROVER_START) + l1(last, ROVER_GOAL))
    }

    /// Reward `5 − cost` of the trajectory through raw way-points.
    pub fn reward_of_waypoints(&self, waypoints: &[[f64; 2]]) -> f64 {
        ROVER_OFFSET - self.cost_of_waypoints(waypoints)
    }
}

impl Objective for Rover60 {
    fn name(&self) -> &str {
        "rover60"
    }

    fn dim(&self) -> usize {
        ROVER_DIM
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 1.0); ROVER_DIM]
    }

    fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
        check_input(self, x)?;
        Ok(self.reward_of_waypoints(&waypoints_from_unit(x)))
    }

    fn eval_noisy(&self, x: &[f64], rng: &mut dyn RngCore) -> Result<f64, EvalError> {
        check_input(self, x)?;
        let mut w = waypoints_from_unit(x);
        let sd = self.waypoint_noise_sd;
        if sd > 0.0 && sd.is_finite() {
            let normal = Normal::new(0.0, sd).expect("finite positive sd");
            for p in &mut w {
                p[0] += normal.sample(rng);
                p[1] += normal.sample(rng);
            }
        } else if sd != 0.0 {
            return Err(EvalError::Failed {
                name: self.name().to_string(),
                reason: format!("waypoint_noise_sd = {sd} must be finite and non-negative"),
            });
        }
        Ok(self.reward_of_waypoints(&w))
    }
}
