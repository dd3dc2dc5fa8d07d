//! The continuous 2-D pick-and-place problem: blocks of different widths on a 1-D table
//! (x axis), a gripper moving in the plane, sampled placements inside regions, sampled grasps,
//! inverse kinematics, a collision test and Euclidean travel costs. The goal puts the target
//! blocks inside a goal region that already holds an obstacle block, so placements must be
//! collision-free.

use crate::algorithms::TampProblem;
use crate::error::Error;
use crate::stream::{StreamRegistry, Value};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Arc;

/// Domain file.
pub const DOMAIN: &str = include_str!("../../domains/pick-place-2d/domain.pddl");
/// Stream file.
pub const STREAMS: &str = include_str!("../../domains/pick-place-2d/stream.pddl");

/// Height of the gripper above the table when holding a block.
pub const GRASP_HEIGHT: f64 = 2.0;

/// Geometry of one instance.
#[derive(Clone, Debug, PartialEq)]
pub struct World2d {
    /// Block widths (`b1`, `b2`, ...).
    pub widths: Vec<f64>,
    /// Initial block centres on the table.
    pub init_poses: Vec<f64>,
    /// Table extent.
    pub table: (f64, f64),
    /// Goal region extent.
    pub goal: (f64, f64),
    /// The first `targets` blocks must end inside the goal region.
    pub targets: usize,
    /// Initial gripper configuration (x, y).
    pub init_conf: [f64; 2],
}

/// Whether an interval of width `w` centred at `x` lies inside `[lo, hi]`.
pub fn inside(x: f64, w: f64, (lo, hi): (f64, f64)) -> bool {
    x - w / 2.0 >= lo - 1e-9 && x + w / 2.0 <= hi + 1e-9
}

/// Whether two blocks overlap.
pub fn overlap(x1: f64, w1: f64, x2: f64, w2: f64) -> bool {
    (x1 - x2).abs() < (w1 + w2) / 2.0 - 1e-9
}

impl World2d {
    /// A random instance with `targets` blocks to move into the goal region, which holds an
    /// obstacle block (the last block) at its centre.
    pub fn random(targets: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Room for the targets beside the obstacle with little slack: placements often fail.
        let goal = (3.0, 3.0 + 1.25 * targets as f64 + 1.2);
        let table = (-10.0, goal.1 + 2.0);
        let n = targets + 1;
        let mut widths: Vec<f64> = (0..n).map(|_| rng.random_range(0.8..1.2)).collect();
        widths[n - 1] = 1.0;
        // Targets start left of the goal region, 2.2 apart with jitter (never overlapping);
        // the obstacle sits at the goal's centre.
        let mut poses: Vec<f64> = (0..targets)
            .map(|i| -9.0 + 2.2 * i as f64 + rng.random_range(-0.3..0.3))
            .collect();
        poses.push((goal.0 + goal.1) / 2.0);
        World2d {
            widths,
            init_poses: poses,
            table,
            goal,
            targets,
            init_conf: [0.0, 5.0],
        }
    }

    fn block_index(name: &str) -> Option<usize> {
        name.strip_prefix('b')?
            .parse::<usize>()
            .ok()?
            .checked_sub(1)
    }

    /// The PDDL problem text.
    pub fn problem_text(&self) -> String {
        let n = self.widths.len();
        let mut s = String::from(
            "(define (problem pick-place-2d) (:domain pick-place-2d)\n (:objects table goal q0",
        );
        for i in 1..=n {
            let _ = write!(s, " b{i} p{i}");
        }
        s.push_str(
            ")\n (:init (region table) (region goal) (conf q0) (atconf q0) (handempty) (canmove)",
        );
        for i in 1..=n {
            let _ = write!(s, " (block b{i}) (pose b{i} p{i}) (atpose b{i} p{i})");
            let x = self.init_poses[i - 1];
            let w = self.widths[i - 1];
            for (r, ext) in [("table", self.table), ("goal", self.goal)] {
                if i <= self.targets || r == "table" {
                    let _ = write!(s, " (placeable b{i} {r})");
                }
                if inside(x, w, ext) {
                    let _ = write!(s, " (contained b{i} p{i} {r})");
                }
            }
        }
        s.push_str(")\n (:goal (and");
        for i in 1..=self.targets {
            let _ = write!(s, " (in b{i} goal)");
        }
        s.push_str(" (handempty)))\n (:metric minimize (total-cost)))\n");
        s
    }

    /// The planning problem with the initial values bound.
    pub fn problem(&self) -> Result<TampProblem, Error> {
        let mut p = TampProblem::parse(DOMAIN, STREAMS, &self.problem_text())?;
        p.set_value("q0", Value::real(self.init_conf))?;
        for (i, &x) in self.init_poses.iter().enumerate() {
            p.set_value(&format!("p{}", i + 1), Value::real([x]))?;
        }
        Ok(p)
    }

    /// The geometric streams: uniform placements, uniform grasps, exact kinematics, interval
    /// overlap test and Euclidean distance.
    pub fn registry(&self) -> StreamRegistry {
        let world = Arc::new(self.clone());
        let regions: BTreeMap<&'static str, (f64, f64)> =
            [("table", self.table), ("goal", self.goal)].into();
        let width = {
            let w = world.clone();
            move |v: &Value| -> Option<f64> {
                Self::block_index(v.as_sym()?).and_then(|i| w.widths.get(i).copied())
            }
        };
        let mut reg = StreamRegistry::new();
        {
            let width = width.clone();
            reg.sampler("sample-pose", move |inputs, rng| {
                let w = width(&inputs[0])?;
                let &(lo, hi) = regions.get(inputs[1].as_sym()?)?;
                let (a, b) = (lo + w / 2.0, hi - w / 2.0);
                if a > b {
                    return None;
                }
                Some(vec![Value::real([rng.random_range(a..=b)])])
            });
        }
        {
            let width = width.clone();
            reg.sampler("sample-grasp", move |inputs, rng| {
                let w = width(&inputs[0])?;
                Some(vec![Value::real([rng.random_range(-w / 2.0..=w / 2.0)])])
            });
        }
        reg.function("inverse-kinematics", |inputs| {
            let p = inputs[1].as_real()?[0];
            let g = inputs[2].as_real()?[0];
            Some(vec![Value::real([p + g, GRASP_HEIGHT])])
        });
        reg.test("test-cfree", move |inputs| {
            let (Some(w1), Some(w2)) = (width(&inputs[0]), width(&inputs[2])) else {
                return false;
            };
            let (Some(x1), Some(x2)) = (inputs[1].as_real(), inputs[3].as_real()) else {
                return false;
            };
            inputs[0] == inputs[2] || !overlap(x1[0], w1, x2[0], w2)
        });
        reg.cost("distance", 0.0, |inputs| {
            let (a, b) = (inputs[0].as_real()?, inputs[1].as_real()?);
            Some(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
        });
        reg
    }
}
