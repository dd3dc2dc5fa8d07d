//! Classic planning domains: blocksworld (plain and with derived predicates), gripper,
//! logistics (with action costs) and briefcase (conditional effects), with problem generators.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::fmt::Write;

/// Blocksworld, four operators.
pub const BLOCKSWORLD: &str = include_str!("../../domains/blocksworld.pddl");
/// Blocksworld with derived `clear`, `handempty` and transitive `above`.
pub const BLOCKSWORLD_DERIVED: &str = include_str!("../../domains/blocksworld-derived.pddl");
/// Gripper.
pub const GRIPPER: &str = include_str!("../../domains/gripper.pddl");
/// Logistics with action costs.
pub const LOGISTICS: &str = include_str!("../../domains/logistics.pddl");
/// Briefcase world (ADL).
pub const BRIEFCASE: &str = include_str!("../../domains/briefcase.pddl");

/// Random towers over blocks `b1..bn`: each tower listed bottom-up.
fn random_towers(n: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (1..=n).collect();
    order.shuffle(rng);
    let mut towers: Vec<Vec<usize>> = Vec::new();
    for b in order {
        // Start a new tower with probability 1/3 (or when there is none yet).
        if towers.is_empty() || rng.random_bool(1.0 / 3.0) {
            towers.push(vec![b]);
        } else {
            let k = rng.random_range(0..towers.len());
            towers[k].push(b);
        }
    }
    towers
}

fn tower_facts(towers: &[Vec<usize>], out: &mut String) {
    for t in towers {
        let _ = write!(out, " (ontable b{})", t[0]);
        for w in t.windows(2) {
            let _ = write!(out, " (on b{} b{})", w[1], w[0]);
        }
        let _ = write!(out, " (clear b{})", t[t.len() - 1]);
    }
}

/// A blocksworld problem with `n` blocks, random initial and goal towers.
pub fn blocksworld_problem(n: usize, seed: u64) -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let init = random_towers(n, &mut rng);
    let goal = random_towers(n, &mut rng);
    let mut s = format!("(define (problem bw-{n}-{seed}) (:domain blocksworld)\n (:objects");
    for b in 1..=n {
        let _ = write!(s, " b{b}");
    }
    s.push_str(")\n (:init (handempty)");
    tower_facts(&init, &mut s);
    s.push_str(")\n (:goal (and");
    for t in &goal {
        for w in t.windows(2) {
            let _ = write!(s, " (on b{} b{})", w[1], w[0]);
        }
    }
    s.push_str(")))\n");
    s
}

/// The derived-predicate blocksworld: start with random towers, goal: block `b1` above
/// every other block in a single tower (`above` is transitive), stated with a quantifier.
pub fn blocksworld_derived_problem(n: usize, seed: u64) -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let init = random_towers(n, &mut rng);
    let mut s =
        format!("(define (problem bwd-{n}-{seed}) (:domain blocksworld-derived)\n (:objects");
    for b in 1..=n {
        let _ = write!(s, " b{b}");
    }
    s.push_str(" - block)\n (:init");
    for t in &init {
        let _ = write!(s, " (ontable b{})", t[0]);
        for w in t.windows(2) {
            let _ = write!(s, " (on b{} b{})", w[1], w[0]);
        }
    }
    s.push_str(")\n (:goal (forall (?x - block) (imply (not (= ?x b1)) (above b1 ?x)))))\n");
    s
}

/// Gripper with `n` balls, all in room A, to be carried to room B.
pub fn gripper_problem(n: usize) -> String {
    let mut s = format!("(define (problem gripper-{n}) (:domain gripper)\n (:objects rooma roomb - room left right - gripper");
    for b in 1..=n {
        let _ = write!(s, " ball{b}");
    }
    s.push_str(" - ball)\n (:init (at-robby rooma) (free left) (free right)");
    for b in 1..=n {
        let _ = write!(s, " (at ball{b} rooma)");
    }
    s.push_str(")\n (:goal (and");
    for b in 1..=n {
        let _ = write!(s, " (at ball{b} roomb)");
    }
    s.push_str(")))\n");
    s
}

/// Logistics: `cities` cities with two locations each (an airport and a post office) and a
/// truck, `planes` airplanes, `packages` packages at random places with random destinations.
pub fn logistics_problem(cities: usize, planes: usize, packages: usize, seed: u64) -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut s = format!(
        "(define (problem log-{cities}-{planes}-{packages}-{seed}) (:domain logistics)\n (:objects"
    );
    for c in 1..=cities {
        let _ = write!(
            s,
            " city{c} - city apt{c} - airport pos{c} - location truck{c} - truck"
        );
    }
    for p in 1..=planes {
        let _ = write!(s, " plane{p} - airplane");
    }
    for k in 1..=packages {
        let _ = write!(s, " pkg{k} - package");
    }
    s.push_str(")\n (:init (= (total-cost) 0)");
    let place = |rng: &mut ChaCha8Rng| -> String {
        let c = rng.random_range(1..=cities);
        if rng.random_bool(0.5) {
            format!("apt{c}")
        } else {
            format!("pos{c}")
        }
    };
    for c in 1..=cities {
        let _ = write!(
            s,
            " (in-city apt{c} city{c}) (in-city pos{c} city{c}) (at truck{c} pos{c})"
        );
    }
    for p in 1..=planes {
        let c = rng.random_range(1..=cities);
        let _ = write!(s, " (at plane{p} apt{c})");
    }
    let mut goals = String::new();
    for k in 1..=packages {
        let from = place(&mut rng);
        let mut to = place(&mut rng);
        while to == from {
            to = place(&mut rng);
        }
        let _ = write!(s, " (at pkg{k} {from})");
        let _ = write!(goals, " (at pkg{k} {to})");
    }
    let _ = write!(
        s,
        ")\n (:goal (and{goals}))\n (:metric minimize (total-cost)))\n"
    );
    s
}

/// Briefcase: `n` objects at home to be delivered to `office` (some to `office`, the rest
/// stay home), ending with `(done)`.
pub fn briefcase_problem(n: usize) -> String {
    let mut s = format!(
        "(define (problem briefcase-{n}) (:domain briefcase)\n (:objects home office - location"
    );
    for k in 1..=n {
        let _ = write!(s, " o{k}");
    }
    s.push_str(" - portable)\n (:init (at-b home)");
    for k in 1..=n {
        let _ = write!(s, " (at o{k} home)");
    }
    s.push_str(")\n (:goal (and (done)");
    for k in 1..=n {
        let dest = if k % 2 == 1 { "office" } else { "home" };
        let _ = write!(s, " (at o{k} {dest})");
    }
    s.push_str(")))\n");
    s
}
