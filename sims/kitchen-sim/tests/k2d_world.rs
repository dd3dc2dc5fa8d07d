//! Kitchen2D world and primitives (issue 6 "Tests"): particle conservation, grasps that hold,
//! RRT paths re-checked at fine resolution, and the handling and liquid primitives.

use std::f64::consts::FRAC_PI_2;

use kitchen_sim::k2d::collision::{CollisionChecker, StaticCopy};
use kitchen_sim::k2d::objects::{BlockSpec, CupSpec, FaucetSpec, ObjectKind, SpoonSpec};
use kitchen_sim::k2d::primitives::{
    Dump, DumpParams, Fill, FillParams, Move, MoveParams, Pick, PickParams, Place, PlaceParams,
    Primitive, Push, PushParams, Stir, StirParams,
};
use kitchen_sim::k2d::rrt::{plan_motion, RrtSettings};
use kitchen_sim::k2d::{Liquid, Pose, StirrerSpec, World, WorldSettings};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn kitchen() -> World {
    World::new(WorldSettings::default(), 7).unwrap()
}

#[test]
fn particles_are_conserved_in_a_resting_cup_over_a_long_run() {
    let mut w = kitchen();
    let cup = w
        .add_object(
            "cup",
            ObjectKind::Cup(CupSpec::new(4.0, 4.0).unwrap()),
            Pose::default(),
        )
        .unwrap();
    w.fill_cup(cup, 500, Liquid::Water).unwrap();
    w.run(3000).unwrap();
    assert_eq!(w.particles().len(), 500);
    // None left the cup, none sits inside a wall, the bottom or the table.
    assert_eq!(w.particles_in_cup(cup).unwrap().len(), 500);
    assert!(w.particles_inside_solids(0.01).is_empty());
    for i in 0..500 {
        let p = w.particle_position(i);
        assert!(
            p[1] > 0.5 && p[1] < 4.0 && p[0].abs() < 1.5,
            "particle {i} at {p:?}"
        );
    }
}

#[test]
fn a_grasp_holds_the_cup_while_moving() {
    let mut w = kitchen();
    let cup = w
        .add_object(
            "cup",
            ObjectKind::Cup(CupSpec::new(3.5, 4.0).unwrap()),
            Pose::new(-4.0, 0.0, 0.0),
        )
        .unwrap();
    w.fill_cup(cup, 200, Liquid::Water).unwrap();
    w.run(50).unwrap();
    let pick = Pick::default()
        .execute(
            &mut w,
            &PickParams {
                object: "cup".into(),
                grasp_ratio: 0.5,
            },
        )
        .unwrap();
    assert!(pick.success, "{pick:?}");
    let held = w.held().expect("holding the cup");
    let rel0 = held.relative;
    let mv = Move::default()
        .execute(
            &mut w,
            &MoveParams {
                target: Pose::new(6.0, 9.0, 0.0),
                motion_angle: 0.0,
            },
        )
        .unwrap();
    assert!(mv.success, "{mv:?}");
    let g = w.gripper_body_pose();
    let c = w.object_pose(cup).unwrap();
    let rel = g.relative(&c);
    assert!(
        (rel.x - rel0.x).abs() < 0.02 && (rel.y - rel0.y).abs() < 0.02,
        "{rel:?} vs {rel0:?}"
    );
    assert!(rel.angle.abs() < 0.01);
    assert!(c.y > 4.0, "cup lifted off the table: {c:?}");
    // Carried gently: the liquid stayed in the cup.
    assert!(w.particles_in_cup(cup).unwrap().len() >= 195);
    // And placing it back puts it upright on the table.
    let place = Place::default()
        .execute(&mut w, &PlaceParams { x: 8.0, on: None })
        .unwrap();
    assert!(place.success, "{place:?}");
    assert!(w.held().is_none());
    assert!((w.object_pose(cup).unwrap().x - 8.0).abs() < 0.2);
}

#[test]
fn rrt_path_is_collision_free_when_rechecked_at_fine_resolution() {
    let mut w = kitchen();
    // A tall wall between start and goal forces a detour over it.
    let wall = BlockSpec {
        width: 1.0,
        height: 12.0,
    };
    let wid = w
        .add_object("wall", ObjectKind::Block(wall), Pose::default())
        .unwrap();
    w.teleport_gripper(Pose::new(-6.0, 3.0, 0.0)).unwrap();
    let checker = StaticCopy::of_world(&w, &[]);
    let start = Pose::new(-6.0, 3.0, 0.0);
    let goal = Pose::new(6.0, 3.0, 0.3);
    assert!(
        !checker.path_free(&start, &goal),
        "the direct path is blocked"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let path = plan_motion(
        &checker,
        start,
        goal,
        0.0,
        &RrtSettings::default(),
        &mut rng,
    )
    .expect("a path over the wall");
    assert!(path.len() > 2);
    assert_eq!(path[0], start);
    assert!(path.last().unwrap().metric(&goal) < 1e-12);
    // Re-check every segment at 0.005 resolution (position, and angle times the reach).
    let mut checked = 0;
    for seg in path.windows(2) {
        let len = ((seg[1].x - seg[0].x).powi(2) + (seg[1].y - seg[0].y).powi(2)).sqrt()
            + 3.5 * (seg[1].angle - seg[0].angle).abs();
        let n = (len / 0.005).ceil().max(1.0) as usize;
        for k in 0..=n {
            let q = seg[0].lerp(&seg[1], k as f64 / n as f64);
            assert!(checker.clearance(&q) > 0.0, "collision at {q:?}");
            checked += 1;
        }
    }
    assert!(checked > 1000);
    // Executing it does not touch the wall.
    let out = Move::default()
        .execute(
            &mut w,
            &MoveParams {
                target: goal,
                motion_angle: 0.0,
            },
        )
        .unwrap();
    assert!(out.success, "{out:?}");
    let wp = w.object_pose(wid).unwrap();
    assert!(
        wp.x.abs() < 1e-3 && wp.angle.abs() < 1e-3,
        "wall moved: {wp:?}"
    );
}

#[test]
fn move_without_a_path_is_illegal() {
    let mut w = kitchen();
    // Goal inside the table.
    let out = Move::default()
        .execute(
            &mut w,
            &MoveParams {
                target: Pose::new(0.0, -1.0, 0.0),
                motion_angle: 0.0,
            },
        )
        .unwrap();
    assert!(!out.legal);
    assert_eq!(out.score, -1.0);
    assert_eq!(out.steps, 0);
}

#[test]
fn kitchen_push_moves_the_block_towards_the_goal() {
    let mut w = kitchen();
    let block = w
        .add_object(
            "block",
            ObjectKind::Block(BlockSpec::default()),
            Pose::new(5.0, 0.0, 0.0),
        )
        .unwrap();
    let out = Push::default()
        .execute(
            &mut w,
            &PushParams {
                object: "block".into(),
                goal_x: -2.0,
                gap: 0.5,
                speed: 1.0,
            },
        )
        .unwrap();
    assert!(out.legal, "{out:?}");
    let x = w.object_pose(block).unwrap().x;
    assert!(x < 0.0 && (x + 2.0).abs() < 1.0, "block at {x}");
    assert!(out.score > 1.0);
}

#[test]
fn fill_under_the_faucet_catches_liquid() {
    let mut w = kitchen();
    w.add_faucet(FaucetSpec::at(10.0), Liquid::Coffee).unwrap();
    let mug = w
        .add_object(
            "mug",
            ObjectKind::Cup(CupSpec::new(4.0, 4.0).unwrap()),
            Pose::new(-3.0, 0.0, 0.0),
        )
        .unwrap();
    let pick = Pick::default()
        .execute(
            &mut w,
            &PickParams {
                object: "mug".into(),
                grasp_ratio: 0.3,
            },
        )
        .unwrap();
    assert!(pick.success);
    assert!(
        w.particles().is_empty(),
        "the faucet runs only with something below it"
    );
    let out = Fill::default()
        .execute(&mut w, &FillParams { duration: 3.0 })
        .unwrap();
    assert!(out.legal && out.success, "{out:?}");
    let caught = w.particles_in_cup(mug).unwrap().len();
    // One particle every five steps for 3 s while the mug is below: about 60.
    assert!(caught >= 40, "caught {caught}");
    assert!(out.score > 0.9, "fraction caught {}", out.score);
}

#[test]
fn dump_empties_the_spoon_into_the_cup() {
    let mut w = kitchen();
    let cup = w
        .add_object(
            "mug",
            ObjectKind::Cup(CupSpec::new(4.5, 4.0).unwrap()),
            Pose::new(0.0, 0.0, 0.0),
        )
        .unwrap();
    let spoon = w
        .add_object(
            "spoon",
            ObjectKind::Spoon(SpoonSpec::default()),
            Pose::new(-10.0, 5.0, 0.0),
        )
        .unwrap();
    // Hold the spoon turned to −π/2 (bowl open upwards) above and left of the mug, with
    // sugar in the bowl.
    assert!(w
        .teleport_grasped(spoon, 0.5, Pose::new(-5.0, 9.0, 0.0))
        .unwrap());
    w.move_gripper_linear(Pose::new(-5.0, 9.0, -FRAC_PI_2), 1.0)
        .unwrap();
    let sp = w.object_pose(spoon).unwrap();
    let centre = sp.apply([0.0, 1.0]);
    for i in 0..6 {
        for j in 0..3 {
            let p = [
                centre[0] - 0.25 + 0.1 * i as f64,
                centre[1] - 0.6 + 0.1 * j as f64,
            ];
            w.add_particle(p, Liquid::Sugar).unwrap();
        }
    }
    w.run(100).unwrap();
    let carried = w.particles_in_spoon(spoon).unwrap().len();
    assert!(carried >= 15, "bowl holds {carried}");
    let out = Dump::default()
        .execute(
            &mut w,
            &DumpParams {
                target: "mug".into(),
                rel_x: 0.8,
            },
        )
        .unwrap();
    assert!(out.legal && out.success, "{out:?}");
    assert!(w.particles_in_cup(cup).unwrap().len() >= carried / 2);
}

#[test]
fn stir_keeps_the_liquid_in_the_cup() {
    let mut w = kitchen();
    let cup = w
        .add_object(
            "mug",
            ObjectKind::Cup(CupSpec::new(5.0, 4.0).unwrap()),
            Pose::new(0.0, 0.0, 0.0),
        )
        .unwrap();
    let stirrer = w
        .add_object(
            "stirrer",
            ObjectKind::Stirrer(StirrerSpec::default()),
            Pose::new(-10.0, 3.0, 0.0),
        )
        .unwrap();
    w.fill_cup(cup, 300, Liquid::Coffee).unwrap();
    assert!(w
        .teleport_grasped(stirrer, 0.8, Pose::new(-10.0, 12.0, 0.0))
        .unwrap());
    let out = Stir::default()
        .execute(
            &mut w,
            &StirParams {
                cup: "mug".into(),
                p1: [0.1, 0.2],
                p2: [0.9, 0.2],
                strokes: 2,
            },
        )
        .unwrap();
    assert!(out.legal, "{out:?}");
    assert!(out.score >= 0.9, "kept {}", out.score);
    // The stirrer really went into the cup.
    let sp = w.object_pose(stirrer).unwrap();
    assert!(sp.y < 2.0 && sp.x.abs() < 2.5, "stirrer at {sp:?}");
}
