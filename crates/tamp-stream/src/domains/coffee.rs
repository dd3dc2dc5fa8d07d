//! The coffee task of thesis ch. 3 §3.4.6 / spec §4.7 on a 1-D table: the domain, the
//! stream declarations and random scenes. Stream implementations are supplied by the user:
//! the tests use simple geometric ones; the ch. 3 reproduction plugs in the learned pour and
//! scoop samplers and the simulator's motion planner.
//!
//! Values: object poses and gripper poses are `[x, y]` (table top at y = 0), grasps are a
//! grasp ratio in [0, 1] along the object's height.

use crate::algorithms::TampProblem;
use crate::error::Error;
use crate::stream::Value;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write;

/// Domain file.
pub const DOMAIN: &str = include_str!("../../domains/coffee/domain.pddl");
/// Stream file.
pub const STREAMS: &str = include_str!("../../domains/coffee/stream.pddl");

/// One object standing on the table.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneObject {
    /// PDDL name.
    pub name: &'static str,
    /// Centre x.
    pub x: f64,
    /// Width.
    pub width: f64,
    /// Height.
    pub height: f64,
}

/// A coffee scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The coaster block first, then cup, cream, sugar, spoon, stirrer.
    pub objects: Vec<SceneObject>,
    /// x of the faucet.
    pub faucet_x: f64,
    /// Where the coaster must end (spec: x = -27).
    pub block_goal_x: f64,
    /// Initial gripper pose.
    pub gripper: [f64; 2],
}

/// Table extent.
pub const TABLE: (f64, f64) = (-30.0, 30.0);

impl Scene {
    /// A random arrangement: the block left of everything, the other objects at random x with
    /// at least 2 units between them, the faucet anywhere over the right part of the table.
    pub fn random(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sizes: [(&'static str, f64, f64); 5] = [
            ("cup", 3.0, 4.0),
            ("cream", 2.5, 3.0),
            ("sugar", 3.5, 4.0),
            ("spoon", 1.0, 3.0),
            ("stirrer", 0.5, 5.0),
        ];
        let mut objects = vec![SceneObject {
            name: "block",
            x: rng.random_range(-22.0..-18.0),
            width: 5.0,
            height: 1.0,
        }];
        let mut placed: Vec<SceneObject> = Vec::new();
        for (name, width, height) in sizes {
            let mut x = 0.0;
            for attempt in 0..10_000 {
                x = rng.random_range(-12.0..26.0);
                let free = placed
                    .iter()
                    .all(|o| (o.x - x).abs() >= (o.width + width) / 2.0 + 2.0);
                if free {
                    break;
                }
                // Deterministic fallback: a fixed slot per object (never reached in practice).
                if attempt == 9_999 {
                    x = -12.0 + 8.0 * placed.len() as f64;
                }
            }
            placed.push(SceneObject {
                name,
                x,
                width,
                height,
            });
        }
        objects.extend(placed);
        Scene {
            objects,
            faucet_x: rng.random_range(-10.0..26.0),
            block_goal_x: -27.0,
            gripper: [0.0, 15.0],
        }
    }

    /// The object called `name`.
    pub fn object(&self, name: &str) -> Option<&SceneObject> {
        self.objects.iter().find(|o| o.name == name)
    }

    /// The PDDL problem text.
    pub fn problem_text(&self) -> String {
        let mut s = String::from(
            "(define (problem coffee) (:domain kitchen-coffee)\n (:objects gr q0 pgoal",
        );
        for o in &self.objects {
            let _ = write!(s, " {} p-{}", o.name, o.name);
        }
        s.push_str(
            ")\n (:init (gripper gr) (freepose gr q0) (atpose gr q0) (empty gr) (canmove gr)",
        );
        s.push_str(" (block block) (pose block p-block) (atpose block p-block) (pose block pgoal) (clear block)");
        s.push_str(" (cup cup) (cup sugar) (pourer cream) (spoon spoon) (stirrer stirrer)");
        s.push_str(" (hascream cream) (hassugar sugar)");
        for o in &self.objects[1..] {
            let n = o.name;
            let _ = write!(
                s,
                " (graspable {n}) (pose {n} p-{n}) (atpose {n} p-{n}) (tablesupport p-{n})"
            );
        }
        s.push_str(
            ")\n (:goal (and (atpose block pgoal) (on cup block) (hascoffee cup) (hascream cup)",
        );
        s.push_str(" (hassugar cup) (mixed cup) (empty gr)))\n (:metric minimize (total-cost)))\n");
        s
    }

    /// The planning problem with poses bound to their values.
    pub fn problem(&self) -> Result<TampProblem, Error> {
        let mut p = TampProblem::parse(DOMAIN, STREAMS, &self.problem_text())?;
        p.set_value("q0", Value::real(self.gripper))?;
        p.set_value("pgoal", Value::real([self.block_goal_x, 0.0]))?;
        for o in &self.objects {
            p.set_value(&format!("p-{}", o.name), Value::real([o.x, 0.0]))?;
        }
        Ok(p)
    }
}
