//! Motion planning for the free-flying gripper (spec §4.1, reference code `rrt` +
//! `birrt`): rotate in place to a fixed "motion angle" in π/16 steps, translate along a path
//! found by a bi-directional RRT (RRT-Connect, Kuffner & LaValle 2000) in the plane, rotate in
//! place to the goal angle. Every edge is checked with [`CollisionChecker::path_free`], so the
//! returned path is collision-free along its whole length, not only at its vertices.

use rand::Rng;

use super::collision::CollisionChecker;
use super::consts::*;
use super::error::{finite, positive, K2dError};
use super::geometry::Pose;

/// Planner settings; defaults are the spec's (§4.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RrtSettings {
    /// Extension step length.
    pub step: f64,
    /// Iterations per RRT-Connect attempt.
    pub iterations: usize,
    /// Further attempts after a failed one.
    pub restarts: usize,
    /// Random shortcut tries on the found path.
    pub smoothing: usize,
    /// Angular step of the in-place rotations.
    pub rotate_step: f64,
    /// Sampling box `(x_min, x_max, y_min, y_max)` for the gripper centre.
    pub region: (f64, f64, f64, f64),
}

impl Default for RrtSettings {
    fn default() -> Self {
        Self {
            step: RRT_STEP,
            iterations: RRT_ITERATIONS,
            restarts: RRT_RESTARTS,
            smoothing: RRT_SMOOTHING,
            rotate_step: ROTATE_STEP,
            region: (WORLD_X.0, WORLD_X.1, 0.0, WORLD_Y.1),
        }
    }
}

impl RrtSettings {
    /// Rejects non-positive steps and an empty or non-finite sampling box.
    pub fn validate(&self) -> Result<(), K2dError> {
        positive("rrt step", self.step)?;
        positive("rrt rotate step", self.rotate_step)?;
        let (x0, x1, y0, y1) = self.region;
        for v in [x0, x1, y0, y1] {
            finite("rrt region", v)?;
        }
        if x1 <= x0 || y1 <= y0 {
            return Err(K2dError::InvalidParameter {
                what: "rrt region",
                value: x1 - x0,
                reason: "must have positive width and height",
            });
        }
        Ok(())
    }
}

/// Plans a collision-free path of gripper poses from `start` to `goal`, translating at
/// `motion_angle`. Returns the waypoints (first = `start`, last = `goal`), or `None` (also
/// for settings that fail [`RrtSettings::validate`]).
pub fn plan_motion<C: CollisionChecker, R: Rng>(
    checker: &C,
    start: Pose,
    goal: Pose,
    motion_angle: f64,
    settings: &RrtSettings,
    rng: &mut R,
) -> Option<Vec<Pose>> {
    if settings.validate().is_err() || !motion_angle.is_finite() {
        return None;
    }
    if !checker.pose_free(&start) || !checker.pose_free(&goal) {
        return None;
    }
    let rotate1 = rotate_in_place(checker, start, motion_angle, settings.rotate_step)?;
    let from = Pose::new(goal.x, goal.y, motion_angle);
    let rotate2 = rotate_in_place(checker, from, goal.angle, settings.rotate_step)?;
    let q1 = [start.x, start.y];
    let q2 = [goal.x, goal.y];
    let translate = birrt(checker, q1, q2, motion_angle, settings, rng)?;
    let mut path = rotate1;
    path.extend(
        translate
            .iter()
            .skip(1)
            .map(|q| Pose::new(q[0], q[1], motion_angle)),
    );
    path.extend(rotate2.into_iter().skip(1));
    path.dedup();
    Some(path)
}

/// In-place rotation from `from.angle` to `to_angle` in steps of at most `step`, each step
/// checked; the first element is `from`.
fn rotate_in_place<C: CollisionChecker>(
    checker: &C,
    from: Pose,
    to_angle: f64,
    step: f64,
) -> Option<Vec<Pose>> {
    let delta = to_angle - from.angle;
    let n = (delta.abs() / step).ceil().max(1.0) as usize;
    let mut path = vec![from];
    let mut prev = from;
    for k in 1..=n {
        let q = Pose::new(from.x, from.y, from.angle + delta * k as f64 / n as f64);
        if !checker.path_free(&prev, &q) {
            return None;
        }
        path.push(q);
        prev = q;
    }
    Some(path)
}

struct Tree {
    nodes: Vec<[f64; 2]>,
    parent: Vec<usize>,
}

impl Tree {
    fn new(root: [f64; 2]) -> Self {
        Self {
            nodes: vec![root],
            parent: vec![usize::MAX],
        }
    }

    fn nearest(&self, q: [f64; 2]) -> usize {
        let mut best = 0;
        let mut best_d = f64::INFINITY;
        for (i, n) in self.nodes.iter().enumerate() {
            let d = dist2(*n, q);
            if d < best_d {
                best_d = d;
                best = i;
            }
        }
        best
    }

    /// Greedy extension from the node nearest `target` towards it in steps, stopping at the
    /// first blocked step; returns the last node added (or the start node).
    fn extend<C: CollisionChecker>(
        &mut self,
        checker: &C,
        target: [f64; 2],
        angle: f64,
        step: f64,
    ) -> usize {
        let mut cur = self.nearest(target);
        loop {
            let from = self.nodes[cur];
            let d = dist2(from, target).sqrt();
            if d < 1e-12 {
                return cur;
            }
            let next = if d <= step {
                target
            } else {
                [
                    from[0] + (target[0] - from[0]) * step / d,
                    from[1] + (target[1] - from[1]) * step / d,
                ]
            };
            let a = Pose::new(from[0], from[1], angle);
            let b = Pose::new(next[0], next[1], angle);
            if !checker.path_free(&a, &b) {
                return cur;
            }
            self.nodes.push(next);
            self.parent.push(cur);
            cur = self.nodes.len() - 1;
        }
    }

    fn retrace(&self, mut i: usize) -> Vec<[f64; 2]> {
        let mut out = Vec::new();
        while i != usize::MAX {
            out.push(self.nodes[i]);
            i = self.parent[i];
        }
        out.reverse();
        out
    }
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// Bi-directional RRT in the plane at a fixed angle: a direct connection first, then up to
/// `1 + restarts` RRT-Connect attempts, the first success shortcut-smoothed.
fn birrt<C: CollisionChecker, R: Rng>(
    checker: &C,
    q1: [f64; 2],
    q2: [f64; 2],
    angle: f64,
    s: &RrtSettings,
    rng: &mut R,
) -> Option<Vec<[f64; 2]>> {
    let pose = |q: [f64; 2]| Pose::new(q[0], q[1], angle);
    if !checker.pose_free(&pose(q1)) || !checker.pose_free(&pose(q2)) {
        return None;
    }
    if checker.path_free(&pose(q1), &pose(q2)) {
        return Some(vec![q1, q2]);
    }
    for _ in 0..=s.restarts {
        if let Some(path) = rrt_connect(checker, q1, q2, angle, s, rng) {
            return Some(smooth(checker, path, angle, s.smoothing, rng));
        }
    }
    None
}

fn rrt_connect<C: CollisionChecker, R: Rng>(
    checker: &C,
    q1: [f64; 2],
    q2: [f64; 2],
    angle: f64,
    s: &RrtSettings,
    rng: &mut R,
) -> Option<Vec<[f64; 2]>> {
    let mut ta = Tree::new(q1);
    let mut tb = Tree::new(q2);
    let mut a_is_start = true;
    let (x0, x1, y0, y1) = s.region;
    for _ in 0..s.iterations {
        // Grow the smaller tree first.
        if ta.nodes.len() > tb.nodes.len() {
            std::mem::swap(&mut ta, &mut tb);
            a_is_start = !a_is_start;
        }
        let sample = [rng.random_range(x0..=x1), rng.random_range(y0..=y1)];
        let last_a = ta.extend(checker, sample, angle, s.step);
        let reached = ta.nodes[last_a];
        let last_b = tb.extend(checker, reached, angle, s.step);
        if dist2(tb.nodes[last_b], reached) < 1e-18 {
            let mut pa = ta.retrace(last_a);
            let mut pb = tb.retrace(last_b);
            pb.reverse();
            pa.extend(pb.into_iter().skip(1));
            if !a_is_start {
                pa.reverse();
            }
            return Some(pa);
        }
    }
    None
}

/// Random shortcutting: replace the stretch between two random vertices by a straight edge
/// when that edge is free.
fn smooth<C: CollisionChecker, R: Rng>(
    checker: &C,
    mut path: Vec<[f64; 2]>,
    angle: f64,
    tries: usize,
    rng: &mut R,
) -> Vec<[f64; 2]> {
    for _ in 0..tries {
        if path.len() <= 2 {
            break;
        }
        let i = rng.random_range(0..path.len() - 1);
        let j = rng.random_range(i + 1..path.len());
        if j <= i + 1 {
            continue;
        }
        let a = Pose::new(path[i][0], path[i][1], angle);
        let b = Pose::new(path[j][0], path[j][1], angle);
        if checker.path_free(&a, &b) {
            path.drain(i + 1..j);
        }
    }
    path
}
