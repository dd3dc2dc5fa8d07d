//! The continuous 2-D pick-and-place problem, solved by the incremental, focused and adaptive
//! algorithms; plans are checked by the independent validator and by the geometry.

use tamp_stream::algorithms::{
    solve_adaptive, solve_focused, solve_incremental, FocusedOptions, IncrementalOptions,
    TampSolution,
};
use tamp_stream::domains::pick_place_2d::{inside, overlap, World2d};
use tamp_stream::stream::Value;

/// Replays the plan geometrically: picks and places keep blocks apart, targets end in the
/// goal region, and every step's configuration matches its pose and grasp.
fn check_geometry(world: &World2d, sol: &TampSolution) {
    let plan = sol.plan().expect("solved");
    let mut poses = world.init_poses.clone();
    let mut held: Option<usize> = None;
    for s in &plan.steps {
        let block = |v: &Value| v.as_sym().unwrap()[1..].parse::<usize>().unwrap() - 1;
        match s.step.action.as_str() {
            "pick" | "place" => {
                let b = block(&s.values[0]);
                let p = s.values[1].as_real().unwrap()[0];
                let g = s.values[2].as_real().unwrap()[0];
                let q = s.values[3].as_real().unwrap();
                assert!((q[0] - (p + g)).abs() < 1e-12, "kinematics violated");
                assert!(
                    g.abs() <= world.widths[b] / 2.0 + 1e-12,
                    "grasp off the block"
                );
                if s.step.action == "pick" {
                    assert_eq!(held, None);
                    assert!((poses[b] - p).abs() < 1e-12, "picked from the wrong pose");
                    held = Some(b);
                } else {
                    assert_eq!(held, Some(b));
                    for (o, &x) in poses.iter().enumerate() {
                        if o != b && x.is_finite() {
                            assert!(
                                !overlap(p, world.widths[b], x, world.widths[o]),
                                "collision"
                            );
                        }
                    }
                    poses[b] = p;
                    held = None;
                }
                if s.step.action == "pick" {
                    poses[b] = f64::NAN;
                }
            }
            "move" => {}
            other => panic!("unexpected action {other}"),
        }
    }
    assert_eq!(held, None);
    for (b, (&pose, &width)) in poses
        .iter()
        .zip(&world.widths)
        .take(world.targets)
        .enumerate()
    {
        assert!(inside(pose, width, world.goal), "block {b} not in the goal");
    }
}

#[test]
fn both_algorithms_solve_and_focused_evaluates_less() {
    for seed in 0..2 {
        let world = World2d::random(2, seed);
        let p = world.problem().unwrap();
        let reg = world.registry();
        let inc = solve_incremental(
            &p,
            &reg,
            &IncrementalOptions {
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        let foc = solve_focused(
            &p,
            &reg,
            &FocusedOptions {
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        let ada = solve_adaptive(
            &p,
            &reg,
            &FocusedOptions {
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        for sol in [&inc, &foc, &ada] {
            let report = sol
                .validate(&p)
                .expect("independent validator accepts the plan");
            assert!((report.cost - sol.plan().unwrap().cost).abs() < 1e-9);
            check_geometry(&world, sol);
        }
        assert!(
            foc.stats.evaluations * 2 < inc.stats.evaluations,
            "focused {} vs incremental {} evaluations",
            foc.stats.evaluations,
            inc.stats.evaluations
        );
    }
}

#[test]
fn deterministic_for_a_seed() {
    let world = World2d::random(2, 5);
    let p = world.problem().unwrap();
    let reg = world.registry();
    let opts = FocusedOptions {
        seed: 3,
        ..Default::default()
    };
    let a = solve_focused(&p, &reg, &opts).unwrap();
    let b = solve_focused(&p, &reg, &opts).unwrap();
    assert_eq!(a.outcome, b.outcome);
    assert_eq!(a.stats.evaluations, b.stats.evaluations);
    let inc = IncrementalOptions {
        seed: 3,
        ..Default::default()
    };
    let a = solve_incremental(&p, &reg, &inc).unwrap();
    let b = solve_incremental(&p, &reg, &inc).unwrap();
    assert_eq!(a.outcome, b.outcome);
}
