//! The ch. 5 disc-pushing transition sampler with obstacles.

use kitchen_sim::push::disc::{
    DiscPushAction, DiscPushParams, DiscPushWorld, DISC_PUSH_MIN_SAMPLED_DURATION, MAP_M2_START,
};
use kitchen_sim::SimError;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn push(z: f64, x: f64, dt: f64) -> DiscPushAction {
    DiscPushAction {
        direction: z,
        offset: x,
        duration: dt,
    }
}

#[test]
fn centred_push_goes_straight_and_rotates_with_the_direction() {
    let w = DiscPushWorld::free_space(DiscPushParams::default()).unwrap();
    let out = w
        .transition([0.0, 0.0], &push(0.0, 0.0, 2.0), None, None)
        .unwrap();
    assert!(out.delta[0] > 0.3, "pushed only {:?}", out.delta);
    assert!(out.delta[1].abs() < 1e-6 * out.delta[0]);
    assert!(!out.collided);
    // The same push along z: the displacement rotates with z (the thesis' data reuse).
    for z in [0.7f64, 2.0, 4.5] {
        let o = w
            .transition([1.0, -2.0], &push(z, 0.0, 2.0), None, None)
            .unwrap();
        let expect = [
            z.cos() * out.delta[0] - z.sin() * out.delta[1],
            z.sin() * out.delta[0] + z.cos() * out.delta[1],
        ];
        let err = (o.delta[0] - expect[0]).hypot(o.delta[1] - expect[1]);
        assert!(err < 1e-3, "z = {z}: {:?} vs {expect:?}", o.delta);
    }
    // An offset push deflects the disc sideways (away from the offset) and less far forward.
    let off = w
        .transition([0.0, 0.0], &push(0.0, 0.5, 2.0), None, None)
        .unwrap();
    assert!(off.delta[1] < -0.02 && off.delta[0] < out.delta[0]);
    // A longer push goes farther; a zero-length push does nothing.
    let long = w
        .transition([0.0, 0.0], &push(0.0, 0.0, 3.0), None, None)
        .unwrap();
    assert!(long.delta[0] > out.delta[0]);
    let none = w
        .transition([0.0, 0.0], &push(0.0, 0.0, 0.0), None, None)
        .unwrap();
    assert_eq!(none.delta, [0.0, 0.0]);
}

#[test]
fn transitions_are_deterministic_without_noise_and_seeded_with_it() {
    let w = DiscPushWorld::map_m2(DiscPushParams::default()).unwrap();
    let a = push(0.8, 0.3, 2.0);
    let s = MAP_M2_START;
    let o1 = w.transition(s, &a, None, None).unwrap();
    let o2 = w.transition(s, &a, None, None).unwrap();
    assert_eq!(o1, o2);
    let run = |seed| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        w.transition(s, &a, Some(&mut rng), None)
            .unwrap()
            .next_state
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
    // Execution noise spreads the outcomes around the noise-free one.
    let spread: f64 = (0..20)
        .map(|i| {
            let n = run(100 + i);
            (n[0] - o1.next_state[0]).hypot(n[1] - o1.next_state[1])
        })
        .fold(0.0, f64::max);
    assert!(spread > 1e-3 && spread < 1.0, "spread {spread}");
}

#[test]
fn obstacles_stop_the_disc_and_are_reported() {
    let w = DiscPushWorld::map_m2(DiscPushParams::default()).unwrap();
    // Wall [8, 12] × [0, 18]; the disc (radius 1) at x = 6.6 pushed along +x hits it at x = 7.
    let out = w
        .transition([6.6, 5.0], &push(0.0, 0.0, 3.0), None, None)
        .unwrap();
    assert!(out.collided);
    assert!(out.next_state[0] <= 7.0 + 0.011, "{:?}", out.next_state);
    assert!(out.next_state[0] > 6.9);
    // Pushed away from the wall: no collision.
    let away = w
        .transition(
            [6.6, 5.0],
            &push(std::f64::consts::PI, 0.0, 2.0),
            None,
            None,
        )
        .unwrap();
    assert!(!away.collided && away.delta[0] < -0.3);
    // The outer wall counts too.
    let edge = w
        .transition(
            [1.3, 15.0],
            &push(std::f64::consts::PI, 0.0, 2.0),
            None,
            None,
        )
        .unwrap();
    assert!(edge.collided);
}

#[test]
fn the_pusher_passes_through_obstacles() {
    let params = DiscPushParams::default();
    let m2 = DiscPushWorld::map_m2(params).unwrap();
    let free = DiscPushWorld::free_space(params).unwrap();
    // Disc just right of the wall, pushed along +x: the pusher starts inside the wall.
    let s = [13.2, 5.0];
    let a = push(0.0, 0.0, 2.0);
    let o = m2.transition(s, &a, None, None).unwrap();
    let f = free.transition(s, &a, None, None).unwrap();
    assert!(!o.collided);
    assert!((o.delta[0] - f.delta[0]).abs() < 1e-4 && (o.delta[1] - f.delta[1]).abs() < 1e-4);
}

#[test]
fn bad_states_and_actions_are_errors() {
    let w = DiscPushWorld::map_m2(DiscPushParams::default()).unwrap();
    let a = push(0.0, 0.0, 1.0);
    assert!(matches!(
        w.transition([10.0, 5.0], &a, None, None),
        Err(SimError::InvalidState { .. })
    ));
    assert!(matches!(
        w.transition([40.0, 5.0], &a, None, None),
        Err(SimError::InvalidState { .. })
    ));
    assert!(matches!(
        w.transition([f64::NAN, 5.0], &a, None, None),
        Err(SimError::InvalidState { .. })
    ));
    let e = w
        .transition([3.0, 3.0], &push(0.0, 1.5, 1.0), None, None)
        .unwrap_err();
    assert!(e.to_string().contains("x[1] = 1.5"), "{e}");
    assert!(DiscPushAction::from_slice(&[0.0, 0.0, 3.5]).is_err());
    let p = DiscPushParams {
        object_mass: 0.0,
        ..DiscPushParams::default()
    };
    assert!(DiscPushWorld::free_space(p).is_err());
    // Parameters changed after construction (a public field) are re-checked per transition.
    let mut w2 = DiscPushWorld::map_m2(DiscPushParams::default()).unwrap();
    w2.params.noise.offset_sd = f64::NAN;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let e = w2
        .transition([3.0, 3.0], &a, Some(&mut rng), None)
        .unwrap_err();
    assert!(e.to_string().contains("offset noise sd"), "{e}");
}

#[test]
fn dataset_does_not_depend_on_the_thread_count() {
    let params = DiscPushParams::default();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| DiscPushWorld::generate_dataset(params, 6, 42).unwrap())
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one.len(), 6);
    for s in &one {
        assert!((-1.0..=1.0).contains(&s.offset));
        assert!((DISC_PUSH_MIN_SAMPLED_DURATION..=3.0).contains(&s.duration));
        assert!(
            s.delta[0] >= 0.0,
            "pushes along z = 0 never pull back: {s:?}"
        );
    }
}
