//! Bad input to Kitchen2D gives errors that name the value (issue 6 "Bad input"), never a
//! panic or a NaN score.

use kitchen_sim::k2d::objects::{CupSpec, ObjectKind};
use kitchen_sim::k2d::primitives::{
    Fill, FillParams, Pick, PickParams, Place, PlaceParams, Pour, PourParams, Primitive,
};
use kitchen_sim::k2d::tasks::{PourTask, PushTask, ScoopTask, ScoreTask};
use kitchen_sim::k2d::{K2dError, Liquid, Pose, World, WorldSettings};

const GOOD_POUR: [f64; 8] = [0.5, 2.5, 9.0, 3.0, 5.0, 4.0, 3.5, 4.0];

#[test]
fn parameters_outside_their_ranges_are_named() {
    let task = PourTask::default();
    let mut x = GOOD_POUR;
    x[1] = 11.0;
    match task.score(&x, 0) {
        Err(K2dError::OutOfRange {
            index: 1,
            name: "rel_x",
            value,
            lo,
            hi,
            ..
        }) => {
            assert_eq!((value, lo, hi), (11.0, -10.0, 10.0));
        }
        other => panic!("expected OutOfRange for rel_x, got {other:?}"),
    }
    let mut x = GOOD_POUR;
    x[4] = 9.0;
    let e = task.score(&x, 0).unwrap_err();
    assert!(e.to_string().contains("target_width"), "{e}");
    let e = ScoopTask::default()
        .score(&[0.5, 0.5, 0.5, 0.5, 0.5, 1.6, 0.5, 6.0, 5.0], 0)
        .unwrap_err();
    assert!(matches!(e, K2dError::OutOfRange { index: 5, .. }), "{e}");
    let e = PushTask::default()
        .score(&[0.0, 0.0, 7.0, 1.0, 0.0, 0.0], 0)
        .unwrap_err();
    assert!(matches!(e, K2dError::OutOfRange { index: 2, .. }), "{e}");
}

#[test]
fn nan_and_wrong_lengths_are_errors() {
    let task = PourTask::default();
    let mut x = GOOD_POUR;
    x[3] = f64::NAN;
    assert!(matches!(
        task.score(&x, 0),
        Err(K2dError::NonFinite {
            index: 3,
            name: "dangle",
            ..
        })
    ));
    assert!(matches!(
        task.score(&GOOD_POUR[..7], 0),
        Err(K2dError::DimensionMismatch {
            expected: 8,
            got: 7,
            ..
        })
    ));
    let e = PushTask::default()
        .score(&[f64::INFINITY, 0.0, 0.0, 1.0, 0.0, 0.0], 0)
        .unwrap_err();
    assert!(matches!(e, K2dError::NonFinite { index: 0, .. }));
}

#[test]
fn impossible_cups_are_rejected() {
    let e = CupSpec::new(0.0, 4.0).unwrap_err();
    assert!(e.to_string().contains("cup width = 0"), "{e}");
    // Built by hand, bypassing the constructor: the world still refuses it.
    let mut w = World::new(WorldSettings::default(), 0).unwrap();
    let flat = CupSpec {
        width: 0.8,
        height: 3.0,
        wall: 0.5,
    };
    let e = w
        .add_object("cup", ObjectKind::Cup(flat), Pose::default())
        .unwrap_err();
    assert!(
        matches!(e, K2dError::InvalidParameter { what: "cup width", value, .. } if value == 0.8)
    );
    let nan_cup = CupSpec {
        width: 4.0,
        height: f64::NAN,
        wall: 0.5,
    };
    assert!(w
        .add_object("cup", ObjectKind::Cup(nan_cup), Pose::default())
        .is_err());
    // Two objects of one name, and an id the world never handed out.
    w.add_object(
        "mug",
        ObjectKind::Cup(CupSpec::new(4.0, 4.0).unwrap()),
        Pose::new(8.0, 0.0, 0.0),
    )
    .unwrap();
    let e = w
        .add_object(
            "mug",
            ObjectKind::Cup(CupSpec::new(4.0, 4.0).unwrap()),
            Pose::default(),
        )
        .unwrap_err();
    assert_eq!(e, K2dError::DuplicateObject("mug".into()));
    assert!(matches!(
        w.object_pose(kitchen_sim::k2d::ObjectId(99)),
        Err(K2dError::UnknownObjectId(99))
    ));
    // Too many particles for the cup.
    let cup = w
        .add_object(
            "cup",
            ObjectKind::Cup(CupSpec::new(3.0, 3.0).unwrap()),
            Pose::default(),
        )
        .unwrap();
    let e = w.fill_cup(cup, 5000, Liquid::Water).unwrap_err();
    assert!(
        matches!(
            e,
            K2dError::CupTooSmall {
                requested: 5000,
                ..
            }
        ),
        "{e}"
    );
    assert!(w.particles().is_empty(), "a failed fill adds nothing");
}

#[test]
fn objects_not_in_the_scene_are_named() {
    let mut w = World::new(WorldSettings::default(), 0).unwrap();
    w.add_object(
        "cup",
        ObjectKind::Cup(CupSpec::new(4.0, 4.0).unwrap()),
        Pose::default(),
    )
    .unwrap();
    let e = Pick::default()
        .execute(
            &mut w,
            &PickParams {
                object: "mug".into(),
                grasp_ratio: 0.5,
            },
        )
        .unwrap_err();
    match &e {
        K2dError::UnknownObject { name, known } => {
            assert_eq!(name, "mug");
            assert_eq!(known, "cup");
        }
        other => panic!("expected UnknownObject, got {other:?}"),
    }
    // No faucet in this scene.
    let pick = Pick::default()
        .execute(
            &mut w,
            &PickParams {
                object: "cup".into(),
                grasp_ratio: 0.5,
            },
        )
        .unwrap();
    assert!(pick.success);
    let e = Fill::default()
        .execute(&mut w, &FillParams { duration: 1.0 })
        .unwrap_err();
    assert!(
        matches!(&e, K2dError::UnknownObject { name, .. } if name == "faucet"),
        "{e}"
    );
}

#[test]
fn primitives_reject_nan_and_wrong_holdings() {
    let mut w = World::new(WorldSettings::default(), 0).unwrap();
    w.add_object(
        "cup",
        ObjectKind::Cup(CupSpec::new(4.0, 4.0).unwrap()),
        Pose::default(),
    )
    .unwrap();
    let e = Pick::default()
        .execute(
            &mut w,
            &PickParams {
                object: "cup".into(),
                grasp_ratio: f64::NAN,
            },
        )
        .unwrap_err();
    assert!(
        matches!(
            e,
            K2dError::InvalidParameter {
                what: "grasp ratio",
                ..
            }
        ),
        "{e}"
    );
    let e = Place::default()
        .execute(&mut w, &PlaceParams { x: 3.0, on: None })
        .unwrap_err();
    assert!(
        matches!(
            e,
            K2dError::NotHolding {
                primitive: "place",
                ..
            }
        ),
        "{e}"
    );
    let e = Pour::default()
        .execute(
            &mut w,
            &PourParams {
                target: "cup".into(),
                rel_x: 1.0,
                rel_y: 5.0,
                dangle: 2.0,
            },
        )
        .unwrap_err();
    assert!(
        matches!(
            e,
            K2dError::NotHolding {
                primitive: "pour",
                ..
            }
        ),
        "{e}"
    );
    assert!(w.teleport_gripper(Pose::new(f64::NAN, 0.0, 0.0)).is_err());
    assert!(w
        .move_gripper_linear(Pose::new(0.0, 5.0, 0.0), 0.0)
        .is_err());
    assert!(w.add_particle([0.0, f64::NAN], Liquid::Water).is_err());
    let bad = WorldSettings {
        dt: -0.01,
        ..WorldSettings::default()
    };
    assert!(World::new(bad, 0).is_err());
}

#[test]
fn bad_task_settings_are_errors_not_silent_defaults() {
    // The settings are public fields: NaN or negative noise, or a NaN speed, must be reported,
    // not turned into "no noise" or a NaN score.
    let x = [-3.0, 0.0, 0.0, 0.5, 3.0, 0.0];
    for noise in [f64::NAN, -0.01, f64::INFINITY] {
        let task = PushTask {
            velocity_noise: noise,
            ..PushTask::default()
        };
        let e = task.score(&x, 0).unwrap_err();
        assert!(e.to_string().contains("push velocity noise"), "{e}");
    }
    let task = PushTask {
        speed: f64::NAN,
        ..PushTask::default()
    };
    let e = task.score(&x, 0).unwrap_err();
    assert!(e.to_string().contains("push speed"), "{e}");
    // A pour settings object with an invalid world is rejected before simulating.
    let mut pour = PourTask::default();
    pour.world.dt = f64::NAN;
    assert!(pour.score(&GOOD_POUR, 0).is_err());
}
