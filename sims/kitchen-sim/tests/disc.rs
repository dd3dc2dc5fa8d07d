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
    // A gain the explicit per-step controller cannot follow: 30 · (1/120) / 0.25 = 1.
    let stiff = DiscPushParams {
        lateral_gain: 30.0,
        ..DiscPushParams::default()
    };
    let e = DiscPushWorld::free_space(stiff).unwrap_err();
    assert!(e.to_string().contains("lateral gain"), "{e}");
    let ok = DiscPushParams {
        lateral_gain: 29.0,
        ..DiscPushParams::default()
    };
    assert!(DiscPushWorld::free_space(ok).is_ok());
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

/// Two-means clustering (Lloyd's algorithm from the two points farthest apart along the first
/// coordinate): centres, sizes and `separation = ‖c₁ − c₂‖ / rms distance to own centre`.
fn two_means(d: &[[f64; 2]]) -> ([[f64; 2]; 2], [usize; 2], f64) {
    let lo = d.iter().fold(d[0], |a, &b| if b[0] < a[0] { b } else { a });
    let hi = d.iter().fold(d[0], |a, &b| if b[0] > a[0] { b } else { a });
    let mut c = [lo, hi];
    let dist = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    let mut label = vec![0usize; d.len()];
    for _ in 0..100 {
        for (l, p) in label.iter_mut().zip(d) {
            *l = usize::from(dist(*p, c[1]) < dist(*p, c[0]));
        }
        for (k, ck) in c.iter_mut().enumerate() {
            let members: Vec<_> = d.iter().zip(&label).filter(|(_, &l)| l == k).collect();
            let n = members.len().max(1) as f64;
            *ck = [
                members.iter().map(|(p, _)| p[0]).sum::<f64>() / n,
                members.iter().map(|(p, _)| p[1]).sum::<f64>() / n,
            ];
        }
    }
    let sizes = [
        label.iter().filter(|&&l| l == 0).count(),
        label.iter().filter(|&&l| l == 1).count(),
    ];
    let within = d
        .iter()
        .zip(&label)
        .map(|(p, &l)| dist(*p, c[l]).powi(2))
        .sum::<f64>()
        / d.len() as f64;
    (c, sizes, dist(c[0], c[1]) / within.sqrt())
}

/// Of the points whose projection on the line through the centres falls between them, the
/// fraction in the middle third of that segment.
fn middle_fraction(d: &[[f64; 2]], c: [[f64; 2]; 2]) -> f64 {
    let u = [c[1][0] - c[0][0], c[1][1] - c[0][1]];
    let len2 = u[0] * u[0] + u[1] * u[1];
    let t: Vec<f64> = d
        .iter()
        .map(|p| ((p[0] - c[0][0]) * u[0] + (p[1] - c[0][1]) * u[1]) / len2)
        .collect();
    let between = t.iter().filter(|&&t| (0.0..=1.0).contains(&t)).count();
    let middle = t
        .iter()
        .filter(|&&t| (1.0 / 3.0..=2.0 / 3.0).contains(&t))
        .count();
    middle as f64 / between.max(1) as f64
}

fn noisy_deltas(w: &DiscPushWorld, a: &DiscPushAction, n: u64) -> Vec<[f64; 2]> {
    (0..n)
        .map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(2017);
            rng.set_stream(i);
            w.transition([0.0, 0.0], a, Some(&mut rng), None)
                .unwrap()
                .delta
        })
        .collect()
}

#[test]
fn the_thesis_example_push_is_multi_modal_and_a_centred_push_is_not() {
    use rand_distr::{Distribution, Normal};
    // Calibration of the statistic on unimodal clouds: a Gaussian gives a separation of about
    // 2.7 (1.60 σ between half-means over 0.60 σ within), a uniform square about 3.5, and the
    // middle third of the segment between the centres holds a large share of the points.
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let normal = Normal::new(0.0, 1.0).unwrap();
    let gauss: Vec<[f64; 2]> = (0..200)
        .map(|_| [normal.sample(&mut rng), 0.3 * normal.sample(&mut rng)])
        .collect();
    let uniform: Vec<[f64; 2]> = (0..200)
        .map(|_| [rand::Rng::random::<f64>(&mut rng), 0.0])
        .collect();
    for cloud in [&gauss, &uniform] {
        let (c, _, sep) = two_means(cloud);
        assert!(sep < 3.8, "unimodal cloud separated by {sep}");
        assert!(middle_fraction(cloud, c) > 0.25);
    }

    let w = DiscPushWorld::free_space(DiscPushParams::default()).unwrap();
    let n = 200;
    // The thesis' example (Fig. 5-6): a = (z, x, Δt) = (0, 0.3, 2.0).
    let d = noisy_deltas(&w, &push(0.0, 0.3, 2.0), n);
    let (c, sizes, sep) = two_means(&d);
    let mid = middle_fraction(&d, c);
    let small = sizes[0].min(sizes[1]) as f64 / n as f64;
    assert!(
        sep > 4.5,
        "clusters {c:?} (sizes {sizes:?}) separated by only {sep}"
    );
    assert!(small > 0.2, "the smaller cluster holds only {small}");
    assert!(mid < 0.15, "{mid} of the points lie between the clusters");
    // The modes: carried straight on by the face, or left behind by a pusher that slipped past.
    let (near, far) = if c[0][0] < c[1][0] {
        (c[0], c[1])
    } else {
        (c[1], c[0])
    };
    assert!(far[0] > 0.7 && far[1].abs() < 0.05, "face mode at {far:?}");
    assert!(near[0] < 0.45 && near[1] < 0.0, "corner mode at {near:?}");
    // The noise-free push of the same action lands in the face mode.
    let exact = w
        .transition([0.0, 0.0], &push(0.0, 0.3, 2.0), None, None)
        .unwrap();
    assert!((exact.delta[0] - far[0]).abs() < 0.15, "{:?}", exact.delta);

    // Control: a centred push never reaches the face edge, one cloud.
    let d0 = noisy_deltas(&w, &push(0.0, 0.0, 2.0), n);
    let (c0, sizes0, sep0) = two_means(&d0);
    assert!(
        sep0 < 3.0,
        "centred push split into {c0:?} {sizes0:?}, {sep0}"
    );
    assert!(middle_fraction(&d0, c0) > 0.25);
    eprintln!(
        "x = 0.3: centres {c:?}, sizes {sizes:?}, separation {sep:.2}, middle {mid:.3}; \
         x = 0: separation {sep0:.2}"
    );
}
