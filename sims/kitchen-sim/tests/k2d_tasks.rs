//! Kitchen2D score functions (issue 6 "Tests"): pour above vs beside the target, the illegal
//! pour, the scoop through the bed, the push direction, and bit-for-bit determinism.
//!
//! Particle counts: the pour-above test and the scoop test use the spec's 500 and 1000. The
//! tests whose claim does not depend on the count (pour beside the target: nothing reaches the
//! cup; determinism) use fewer particles and a faster tilt to stay within a few seconds.

use std::f64::consts::PI;

use kitchen_sim::k2d::primitives::{Primitive, Scoop, ScoopParams};
use kitchen_sim::k2d::tasks::{PourTask, PushTask, ScoopTask, ScoreTask};

fn quick_pour() -> PourTask {
    let mut t = PourTask {
        particles: 120,
        ..PourTask::default()
    };
    t.config.tilt_speed = 0.6;
    t
}

#[test]
fn pour_well_above_the_target_with_full_tilt_scores_positive() {
    // Gripper 2.5 right of the target's centre and 9 above it, tilt π (the range's top):
    // the 500 particles fall into the 5-wide target cup.
    let task = PourTask::default();
    let x = [0.5, 2.5, 9.0, PI, 5.0, 4.0, 3.5, 4.0];
    let ev = task.evaluate(&x, 1, 0).unwrap();
    assert!(ev.outcome.legal);
    assert!(
        ev.outcome.measure > 0.95,
        "fraction poured {}",
        ev.outcome.measure
    );
    assert!(ev.outcome.score > 0.0, "score {}", ev.outcome.score);
    assert!(ev.outcome.score <= 1f64.exp() - 1.0 + 1e-12);
}

#[test]
fn pour_beside_the_target_scores_minus_one_and_conserves_particles() {
    // Gripper 8 left of the target: the cup tips towards it but everything lands on the table.
    let task = quick_pour();
    let x = [0.5, -8.0, 9.0, PI, 5.0, 4.0, 3.5, 4.0];
    let ev = task.evaluate(&x, 1, 500).unwrap();
    assert!(ev.outcome.legal, "{:?}", ev.outcome.reason);
    assert_eq!(ev.outcome.measure, 0.0);
    // g(0) = e^{−19} − 1.
    assert!((ev.outcome.score - ((-19f64).exp() - 1.0)).abs() < 1e-12);
    assert!(ev.outcome.score < -0.999_999);
    // Nothing vanished: every particle of the last frame is still in the world.
    let last = ev.frames.last().unwrap();
    assert_eq!(last.particles.len(), 120);
    for p in &last.particles {
        assert!(p[0].is_finite() && p[1].is_finite());
        assert!(p[0] > -32.0 && p[0] < 32.0 && p[1] > -20.0 && p[1] < 28.0);
    }
}

#[test]
fn pour_that_collides_with_the_target_is_illegal_without_simulating() {
    // Gripper low and close: the tilting cup would sweep through the target's wall.
    let task = PourTask::default();
    let x = [0.5, 2.5, 5.0, PI, 5.0, 4.0, 3.5, 4.0];
    let ev = task.evaluate(&x, 1, 1).unwrap();
    assert!(!ev.outcome.legal);
    assert_eq!(ev.outcome.score, -1.0);
    assert_eq!(ev.outcome.steps, 0);
    assert!(ev.frames.iter().all(|f| f.step == 0), "nothing simulated");
    assert!(ev.scene.liquids.is_empty(), "no particles were made");
}

#[test]
fn scoop_through_the_particle_bed_lifts_some_particles() {
    // 1000 particles in an 8 × 5 cup; start left, sweep down through the bed, end above the rim.
    let task = ScoopTask::default();
    let x = [0.1, 0.5, 0.3, 0.05, 0.4, 1.2, 0.5, 8.0, 5.0];
    let (mut w, held, poses) = task.scene(&x, 2).unwrap();
    assert!(held && poses.is_some());
    let cup = w.find("cup").unwrap();
    w.fill_cup(cup, 1000, kitchen_sim::k2d::Liquid::Sugar)
        .unwrap();
    w.hold(10).unwrap();
    let spoon = w.find("spoon").unwrap();
    let before = w.particles_in_spoon(spoon).unwrap().len();
    let out = Scoop::default()
        .execute(
            &mut w,
            &ScoopParams {
                cup: "cup".into(),
                p1: [x[0], x[1]],
                p2: [x[2], x[3]],
                p3: [x[4], x[5]],
            },
        )
        .unwrap();
    assert!(out.legal);
    let lifted = w.particles_in_spoon(spoon).unwrap();
    let spoon_pose = w.object_pose(spoon).unwrap();
    assert!(
        spoon_pose.y > 5.0,
        "spoon lifted above the rim: {spoon_pose:?}"
    );
    assert!(
        lifted.len() > before + 5,
        "lifted {} particles",
        lifted.len()
    );
    // Lifted particles are above the cup, not in it.
    let in_cup = w.particles_in_cup(cup).unwrap();
    assert!(lifted.iter().all(|i| !in_cup.contains(i)));
    assert!(out.measure > 0.0, "fill fraction {}", out.measure);
}

#[test]
fn push_moves_the_disc_towards_the_push_direction() {
    let task = PushTask::default();
    for (angle, dir) in [(0.0, [1.0, 0.0]), (PI / 2.0, [0.0, 1.0]), (PI, [-1.0, 0.0])] {
        // Pusher 3 behind the disc, moving along `angle` for 0.6 s.
        let x = [-3.0 * dir[0], -3.0 * dir[1], angle, 0.6, 0.0, 0.0];
        let ev = task.evaluate(&x, 5, 10).unwrap();
        let last = ev.frames.last().unwrap();
        let disc = last.objects[0];
        let along = disc.x * dir[0] + disc.y * dir[1];
        let across = (disc.x * dir[1] - disc.y * dir[0]).abs();
        assert!(along > 0.5, "angle {angle}: moved {along} along the push");
        assert!(
            across < 0.3 * along,
            "angle {angle}: drifted {across} sideways"
        );
        // The score is 2 − distance to the goal.
        let d = (disc.x.powi(2) + disc.y.powi(2)).sqrt();
        assert!((ev.outcome.score - (2.0 - d)).abs() < 1e-9);
    }
}

#[test]
fn same_seed_same_score_bit_for_bit() {
    let pour = quick_pour();
    let x = [0.3, 3.0, 8.0, 2.5, 6.0, 4.5, 4.0, 4.0];
    let a = pour.score(&x, 11).unwrap();
    let b = pour.score(&x, 11).unwrap();
    assert_eq!(a.to_bits(), b.to_bits());

    let push = PushTask::default();
    let x = [-2.0, 0.5, 0.1, 1.0, 3.0, 1.0];
    let a = push.score(&x, 3).unwrap();
    let b = push.score(&x, 3).unwrap();
    assert_eq!(a.to_bits(), b.to_bits());
    // The seed drives the push's velocity noise, so another seed gives another score.
    let c = push.score(&x, 4).unwrap();
    assert_ne!(a.to_bits(), c.to_bits());

    let scoop = ScoopTask {
        particles: 300,
        ..ScoopTask::default()
    };
    let x = [0.1, 0.5, 0.3, 0.05, 0.4, 1.2, 0.5, 6.0, 5.0];
    let a = scoop.score(&x, 9).unwrap();
    let b = scoop.score(&x, 9).unwrap();
    assert_eq!(a.to_bits(), b.to_bits());
}

#[test]
fn layouts_match_the_spec() {
    let pour = PourTask::default();
    assert_eq!(pour.dim(), 8);
    assert_eq!(pour.param_idx(), &[0, 1, 2, 3]);
    assert_eq!(pour.context_idx(), &[4, 5, 6, 7]);
    assert_eq!(pour.bounds()[4], (4.0, 8.0), "paper's target width range");
    let scoop = ScoopTask::default();
    assert_eq!(scoop.dim(), 9);
    assert_eq!(scoop.bounds()[5], (0.0, 1.5));
    assert_eq!(scoop.context_idx(), &[7, 8]);
    let push = PushTask::default();
    assert_eq!(push.dim(), 6);
    assert_eq!(push.param_idx(), &[0, 1, 2, 3]);
    assert_eq!(push.bounds()[2], (0.0, 2.0 * PI));
}
