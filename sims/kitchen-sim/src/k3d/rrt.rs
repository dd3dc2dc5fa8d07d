//! Bi-directional RRT (RRT-Connect, Kuffner & LaValle 2000; thesis ch. 3 "motion uses
//! bi-RRT") with shortcut smoothing, over a box of joint values, plus the PR2 wrappers for
//! one arm's seven joints and for the planar base (x, y, theta).
//!
//! An edge is valid when every configuration on the straight segment at spacing
//! `resolution` (max-norm over coordinates) is valid. Trees alternate: one extends towards a
//! random sample, the other connects greedily to the new node. Shortcutting repeatedly picks
//! two random points on the path and replaces the stretch between them by a straight segment
//! when that segment is valid.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::collision::CollisionModel;
use super::error::{check_finite, K3dError};
use super::model::{Arm, Pr2};

/// Settings of [`rrt_connect`].
#[derive(Debug, Clone, PartialEq)]
pub struct RrtSettings {
    /// Sampling iterations before giving up.
    pub max_iters: usize,
    /// Largest extension step (max-norm).
    pub step: f64,
    /// Edge checking resolution (max-norm).
    pub resolution: f64,
    /// Shortcut attempts after a path is found.
    pub shortcuts: usize,
    /// Seed of the samples.
    pub seed: u64,
}

impl Default for RrtSettings {
    fn default() -> Self {
        Self {
            max_iters: 3000,
            step: 0.3,
            resolution: 0.02,
            shortcuts: 60,
            seed: 0,
        }
    }
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn lerp(a: &[f64], b: &[f64], t: f64) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x + t * (y - x)).collect()
}

/// Whether the straight segment `a → b` is valid at spacing `resolution` (end points
/// included).
pub fn segment_valid(
    a: &[f64],
    b: &[f64],
    resolution: f64,
    valid: &mut dyn FnMut(&[f64]) -> bool,
) -> bool {
    let n = (dist(a, b) / resolution).ceil().max(1.0) as usize;
    (0..=n).all(|i| valid(&lerp(a, b, i as f64 / n as f64)))
}

struct Tree {
    nodes: Vec<Vec<f64>>,
    parent: Vec<usize>,
}

impl Tree {
    fn nearest(&self, q: &[f64]) -> usize {
        let mut best = (0, f64::INFINITY);
        for (i, n) in self.nodes.iter().enumerate() {
            let d: f64 = n.iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum();
            if d < best.1 {
                best = (i, d);
            }
        }
        best.0
    }
    fn path_to_root(&self, mut i: usize) -> Vec<Vec<f64>> {
        let mut out = vec![self.nodes[i].clone()];
        while i != 0 {
            i = self.parent[i];
            out.push(self.nodes[i].clone());
        }
        out
    }
}

enum Extend {
    Reached(usize),
    Advanced(usize),
    Trapped,
}

fn extend(
    tree: &mut Tree,
    q: &[f64],
    s: &RrtSettings,
    valid: &mut dyn FnMut(&[f64]) -> bool,
) -> Extend {
    let near = tree.nearest(q);
    let from = tree.nodes[near].clone();
    let d = dist(&from, q);
    let (to, reached) = if d <= s.step {
        (q.to_vec(), true)
    } else {
        (lerp(&from, q, s.step / d), false)
    };
    if !segment_valid(&from, &to, s.resolution, valid) {
        return Extend::Trapped;
    }
    tree.nodes.push(to);
    tree.parent.push(near);
    let id = tree.nodes.len() - 1;
    if reached {
        Extend::Reached(id)
    } else {
        Extend::Advanced(id)
    }
}

/// Plans a valid path from `start` to `goal` inside `bounds` with RRT-Connect and smooths it
/// by shortcutting. Errors when an end point is invalid or malformed, or when no path is
/// found within `max_iters`.
pub fn rrt_connect(
    start: &[f64],
    goal: &[f64],
    bounds: &[(f64, f64)],
    valid: &mut dyn FnMut(&[f64]) -> bool,
    s: &RrtSettings,
) -> Result<Vec<Vec<f64>>, K3dError> {
    for (what, v) in [("RRT start", start), ("RRT goal", goal)] {
        if v.len() != bounds.len() {
            return Err(K3dError::DimensionMismatch {
                what,
                expected: bounds.len(),
                got: v.len(),
            });
        }
        check_finite(what, v)?;
    }
    if !(s.step > 0.0 && s.resolution > 0.0 && s.step.is_finite() && s.resolution.is_finite()) {
        return Err(K3dError::OutOfRange {
            what: "RRT settings",
            index: 0,
            name: "step / resolution".into(),
            value: s.step.min(s.resolution),
            lo: 0.0,
            hi: f64::INFINITY,
        });
    }
    if !valid(start) {
        return Err(K3dError::InCollision {
            what: "start",
            detail: "RRT start is invalid".into(),
        });
    }
    if !valid(goal) {
        return Err(K3dError::InCollision {
            what: "goal",
            detail: "RRT goal is invalid".into(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    if segment_valid(start, goal, s.resolution, valid) {
        return Ok(vec![start.to_vec(), goal.to_vec()]);
    }
    let mut a = Tree {
        nodes: vec![start.to_vec()],
        parent: vec![0],
    };
    let mut b = Tree {
        nodes: vec![goal.to_vec()],
        parent: vec![0],
    };
    let mut a_is_start = true;
    for _ in 0..s.max_iters {
        let sample: Vec<f64> = bounds
            .iter()
            .map(|&(lo, hi)| rng.random_range(lo..=hi))
            .collect();
        if let Extend::Advanced(na) | Extend::Reached(na) = extend(&mut a, &sample, s, valid) {
            let target = a.nodes[na].clone();
            loop {
                match extend(&mut b, &target, s, valid) {
                    Extend::Advanced(_) => continue,
                    Extend::Reached(nb) => {
                        let mut pa = a.path_to_root(na);
                        pa.reverse();
                        let pb = b.path_to_root(nb);
                        pa.extend(pb.into_iter().skip(1));
                        if !a_is_start {
                            pa.reverse();
                        }
                        return Ok(shortcut(pa, valid, s, &mut rng));
                    }
                    Extend::Trapped => break,
                }
            }
        }
        std::mem::swap(&mut a, &mut b);
        a_is_start = !a_is_start;
    }
    Err(K3dError::NoPath {
        iterations: s.max_iters,
    })
}

/// Shortcut smoothing: `s.shortcuts` random attempts to replace a stretch of the path by a
/// valid straight segment. End points are kept.
pub fn shortcut(
    mut path: Vec<Vec<f64>>,
    valid: &mut dyn FnMut(&[f64]) -> bool,
    s: &RrtSettings,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<f64>> {
    for _ in 0..s.shortcuts {
        if path.len() < 3 {
            break;
        }
        let i = rng.random_range(0..path.len() - 2);
        let j = rng.random_range(i + 2..path.len());
        if segment_valid(&path[i], &path[j], s.resolution, valid) {
            path.drain(i + 1..j);
        }
    }
    path
}

/// Length of a path (sum of Euclidean segment lengths).
pub fn path_length(path: &[Vec<f64>]) -> f64 {
    path.windows(2)
        .map(|w| {
            w[0].iter()
                .zip(&w[1])
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt()
        })
        .sum()
}

/// Plans a collision-free motion of one arm from the full configuration `q_start` to the
/// arm joint values `arm_goal` (other joints fixed). Returns full configurations.
pub fn plan_arm(
    pr2: &Pr2,
    model: &CollisionModel,
    arm: Arm,
    q_start: &[f64],
    arm_goal: &[f64; 7],
    s: &RrtSettings,
) -> Result<Vec<Vec<f64>>, K3dError> {
    let idx = pr2.arm_indices(arm);
    plan_subset(pr2, model, &idx, q_start, arm_goal, s)
}

/// Plans a collision-free motion of the base `(x, y, theta)` from `q_start` to `base_goal`
/// (arms and torso fixed). Returns full configurations.
pub fn plan_base(
    pr2: &Pr2,
    model: &CollisionModel,
    q_start: &[f64],
    base_goal: &[f64; 3],
    s: &RrtSettings,
) -> Result<Vec<Vec<f64>>, K3dError> {
    let idx = pr2.base_indices()?;
    plan_subset(pr2, model, &idx, q_start, base_goal, s)
}

fn plan_subset(
    pr2: &Pr2,
    model: &CollisionModel,
    idx: &[usize],
    q_start: &[f64],
    goal: &[f64],
    s: &RrtSettings,
) -> Result<Vec<Vec<f64>>, K3dError> {
    pr2.check_config(q_start)?;
    check_finite("planning goal", goal)?;
    let joints = pr2.joints();
    let bounds: Vec<(f64, f64)> = idx
        .iter()
        .map(|&i| (joints[i].lower, joints[i].upper))
        .collect();
    let start: Vec<f64> = idx.iter().map(|&i| q_start[i]).collect();
    let mut full = q_start.to_vec();
    for (k, &i) in idx.iter().enumerate() {
        full[i] = goal[k];
    }
    pr2.check_config(&full)?;
    if let Some(c) = model.check(pr2, q_start)? {
        return Err(K3dError::InCollision {
            what: "start",
            detail: format!("{} touches {}", c.a, c.b),
        });
    }
    if let Some(c) = model.check(pr2, &full)? {
        return Err(K3dError::InCollision {
            what: "goal",
            detail: format!("{} touches {}", c.a, c.b),
        });
    }
    let base = q_start.to_vec();
    let mut valid = |sub: &[f64]| {
        let mut q = base.clone();
        for (k, &i) in idx.iter().enumerate() {
            q[i] = sub[k];
        }
        model.is_free(pr2, &q)
    };
    let path = rrt_connect(&start, goal, &bounds, &mut valid, s)?;
    Ok(path
        .into_iter()
        .map(|sub| {
            let mut q = base.clone();
            for (k, &i) in idx.iter().enumerate() {
                q[i] = sub[k];
            }
            q
        })
        .collect())
}
