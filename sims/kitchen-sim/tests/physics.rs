//! Physical sanity of the pushing world: straight pushes, no motion without contact, the
//! friction emulation against its closed form, bounded energy, explosions reported.

use kitchen_sim::prelude::*;
use kitchen_sim::push::task::{hand_spec, object_spec, HAND_GROUND, OBJECT_GROUND};

fn disc_at(p: [f64; 2]) -> BodySpec {
    object_spec("disc", Shape::Disc { radius: 1.0 }, p)
}

/// One hand pushing one object along +x.
fn straight_scene(object: BodySpec, hand_x: f64, speed: f64, steps: usize) -> Scene {
    Scene {
        objects: vec![object],
        hands: vec![(
            // Half-extents (0.3, 1): the long face points along ±x.
            hand_spec("hand", [0.3, 1.0], [hand_x, 0.0], 0.0),
            HandCommand {
                target_linvel: [speed, 0.0],
                target_angvel: 0.0,
                steps,
            },
        )],
        gain: 30.0,
        settle_steps: 100,
    }
}

#[test]
fn straight_push_moves_the_object_along_the_push() {
    for object in [
        disc_at([0.0, 0.0]),
        object_spec(
            "box",
            Shape::Rect {
                half_extents: [0.5, 0.5],
            },
            [0.0, 0.0],
        ),
    ] {
        let scene = straight_scene(object, -2.0, 5.0, 100);
        let r = simulate(&scene, &WorldParams::box2d_like(), None).unwrap();
        let p = r.object_position(0);
        // One second at up to 5 m/s from 0.7 m away: the object travels metres, along +x.
        assert!(p[0] > 2.0, "object moved only to {p:?}");
        assert!(p[1].abs() < 1e-3 * p[0], "sideways drift {p:?}");
        // The hand stays behind the object.
        assert!(r.final_states[1].position[0] < p[0]);
    }
}

#[test]
fn nothing_moves_without_contact() {
    // The hand moves away from the object: the object must not move at all (bit-exact).
    let scene = straight_scene(disc_at([0.0, 0.0]), -3.0, -5.0, 150);
    let r = simulate(&scene, &WorldParams::box2d_like(), None).unwrap();
    let s = r.final_states[0];
    assert_eq!(s.position, [0.0, 0.0]);
    assert_eq!(s.angle, 0.0);
    assert_eq!(s.linvel, [0.0, 0.0]);
    assert!(r.final_states[1].position[0] < -5.0, "the hand did move");

    // A world with resting bodies and no wrench stays exactly where it is.
    let mut world = PushWorld::new(WorldParams::box2d_like()).unwrap();
    let a = world.add_body(disc_at([0.0, 0.0])).unwrap();
    let b = world
        .add_body(hand_spec("hand", [1.0, 0.3], [3.0, 1.0], 0.4))
        .unwrap();
    let (sa, sb) = (world.state(a).unwrap(), world.state(b).unwrap());
    for _ in 0..200 {
        world.step(&[]).unwrap();
    }
    assert_eq!(world.state(a).unwrap(), sa);
    assert_eq!(world.state(b).unwrap(), sb);
    assert_eq!(world.kinetic_energy(), 0.0);
}

#[test]
fn masses_match_the_engine() {
    let mut world = PushWorld::new(WorldParams::box2d_like()).unwrap();
    let a = world.add_body(disc_at([0.0, 0.0])).unwrap();
    let b = world
        .add_body(hand_spec("hand", [1.0, 0.3], [5.0, 0.0], 0.0))
        .unwrap();
    world.step(&[]).unwrap();
    for id in [a, b] {
        let (m, i) = world.engine_mass_properties(id).unwrap();
        let (m0, i0) = (world.mass(id).unwrap(), world.inertia(id).unwrap());
        assert!((m - m0).abs() < 1e-5 * m0, "mass {m} vs {m0}");
        assert!((i - i0).abs() < 1e-5 * i0, "inertia {i} vs {i0}");
    }
    // Box2D's numbers: disc 0.05·π, hand 0.1·2·0.6.
    assert!((world.mass(a).unwrap() - 0.05 * std::f64::consts::PI).abs() < 1e-12);
    assert!((world.mass(b).unwrap() - 0.12).abs() < 1e-12);
}

/// Steps until a body launched at `v0` stops, and the distance it covers, under a constant
/// deceleration `a` applied as the world does: `v_{k+1} = max(v_k − a dt, 0)` before the
/// position update `x_{k+1} = x_k + v_{k+1} dt` (semi-implicit Euler).
fn discrete_stop(v0: f64, a: f64, dt: f64) -> (usize, f64) {
    let (mut v, mut x, mut k) = (v0, 0.0, 0);
    while v > 0.0 {
        v = (v - a * dt).max(0.0);
        x += v * dt;
        k += 1;
    }
    (k, x)
}

#[test]
fn friction_stops_a_coasting_object_at_the_coulomb_distance() {
    let params = WorldParams::box2d_like();
    for (spec, v0, w0) in [
        (disc_at([0.0, 0.0]), 4.0, 3.0),
        (hand_spec("hand", [1.0, 0.3], [0.0, 0.0], 0.3), 5.3, -2.0),
    ] {
        let mut world = PushWorld::new(params).unwrap();
        let id = world.add_body(spec.clone()).unwrap();
        let (m, inertia) = (world.mass(id).unwrap(), world.inertia(id).unwrap());
        let dir = [0.6, 0.8];
        world
            .set_velocity(id, [v0 * dir[0], v0 * dir[1]], w0)
            .unwrap();
        let a = spec.ground.max_force / m;
        let alpha = spec.ground.max_torque / inertia;
        let (k_lin, d_lin) = discrete_stop(v0, a, params.dt);
        let (k_ang, d_ang) = discrete_stop(w0.abs(), alpha, params.dt);
        // Continuous Coulomb model: v0²/(2a); the discrete sum is within one step of it.
        let d_cont = v0 * v0 / (2.0 * a);
        assert!((d_lin - d_cont).abs() <= v0 * params.dt + 1e-12);
        let mut stopped_at = None;
        for k in 1..=k_lin.max(k_ang) + 5 {
            world.step(&[]).unwrap();
            let s = world.state(id).unwrap();
            if stopped_at.is_none() && s.linvel == [0.0, 0.0] {
                stopped_at = Some(k);
            }
        }
        let s = world.state(id).unwrap();
        assert_eq!(stopped_at, Some(k_lin), "linear stop step");
        assert_eq!(s.angvel, 0.0);
        let travelled = s.position[0].hypot(s.position[1]);
        // f32 physics: agree with the discrete closed form to single precision.
        assert!(
            (travelled - d_lin).abs() < 1e-4 * d_lin.max(1.0),
            "travelled {travelled}, expected {d_lin} (continuous {d_cont})"
        );
        let dir_out = [s.position[0] / travelled, s.position[1] / travelled];
        assert!((dir_out[0] - dir[0]).abs() < 1e-5 && (dir_out[1] - dir[1]).abs() < 1e-5);
        let turned = (s.angle - spec.angle).abs();
        assert!(
            (turned - d_ang).abs() < 1e-3 * d_ang.max(1.0),
            "turned {turned}, expected {d_ang}"
        );
    }
    assert_eq!(OBJECT_GROUND.max_force, 5.0);
    assert_eq!(HAND_GROUND.max_force, 2.0);
}

#[test]
fn energy_stays_bounded_and_decays_after_actuation() {
    use rand::{Rng, SeedableRng};
    let task = Push14::new().with_noise_sd(0.0).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..6 {
        let mut x: Vec<f64> = task
            .bounds()
            .iter()
            .map(|&(lo, hi)| rng.random_range(lo..=hi))
            .collect();
        // Short pushes keep the test fast.
        x[4] = rng.random_range(2.0..6.0);
        x[10] = rng.random_range(2.0..6.0);
        let (_, r) = task.rollout(&x, None, Some(1)).unwrap();
        // No body can be driven faster than a hand's contact point: |v| + |ω|·(hand radius).
        // A perfectly elastic hit at most doubles that; the energy bound uses the doubled speed.
        let hand_radius = 1.0f64.hypot(0.3);
        let u1 = x[2].hypot(x[3]) + x[12].abs() * hand_radius;
        let u2 = x[8].hypot(x[9]) + x[13].abs() * hand_radius;
        let u = 2.0 * u1.max(u2);
        let total_mass: f64 = r.bodies.iter().map(|b| b.mass()).sum();
        let bound = 0.5 * total_mass * u * u
            + r.bodies.iter().map(|b| 0.5 * b.inertia()).sum::<f64>() * (2.0 * 5.0f64).powi(2);
        assert!(
            r.max_kinetic_energy <= bound,
            "kinetic energy {} > bound {bound}",
            r.max_kinetic_energy
        );
        // Once no hand is actuated, friction only takes energy away.
        let last_push = (10.0 * x[4]).floor().max((10.0 * x[10]).floor()) as usize;
        let tail: Vec<f64> = r
            .frames
            .iter()
            .filter(|f| f.step >= last_push)
            .map(|f| f.kinetic_energy)
            .collect();
        for w in tail.windows(2) {
            assert!(
                w[1] <= w[0] * (1.0 + 1e-4) + 1e-9,
                "energy rose while coasting: {} -> {}",
                w[0],
                w[1]
            );
        }
        // Everything comes to rest within the 100 coasting steps (bodies left in contact keep a
        // round-off residue from the contact solver).
        let last = *tail.last().unwrap();
        assert!(last < 1e-12, "still moving at the end: energy {last}");
    }
}

#[test]
fn nan_and_explosions_are_errors_not_values() {
    let mut world = PushWorld::new(WorldParams::box2d_like()).unwrap();
    let id = world.add_body(disc_at([0.0, 0.0])).unwrap();
    assert!(matches!(
        world.set_velocity(id, [f64::NAN, 0.0], 0.0),
        Err(SimError::InvalidParameter { .. })
    ));
    let bad = Wrench {
        force: [0.0, f64::INFINITY],
        torque: 0.0,
    };
    let e = world.step(&[(id, bad)]).unwrap_err();
    assert!(e.to_string().contains("force y"), "{e}");

    // A finite but absurd velocity: the step is refused as an explosion, and so is every
    // later step.
    world.set_velocity(id, [1e5, 0.0], 0.0).unwrap();
    let e = world.step(&[]).unwrap_err();
    match &e {
        SimError::Exploded { body, detail, .. } => {
            assert_eq!(body, "disc");
            assert!(detail.contains("m/s"), "{detail}");
        }
        other => panic!("expected an explosion, got {other:?}"),
    }
    assert_eq!(world.step(&[]).unwrap_err(), e);

    // Through a task: a speed limit below the hands' speed turns the rollout into an error.
    let mut task = Push14::new();
    task.world.max_speed = 1.0;
    let x = [
        -1.4, 1.5, 8.0, 3.0, 5.0, 5.1, 1.0, -3.4, -4.4, 6.0, 6.0, 0.0, 0.0, 0.0,
    ];
    assert!(matches!(
        task.reward(&x, None),
        Err(SimError::Exploded { .. })
    ));

    // Bad world and body parameters.
    let mut p = WorldParams::box2d_like();
    p.dt = 0.0;
    assert!(PushWorld::new(p).is_err());
    let mut spec = disc_at([0.0, 0.0]);
    spec.density = -1.0;
    let e = world.add_body(spec).unwrap_err();
    assert!(e.to_string().contains("density = -1"), "{e}");
    assert!(matches!(
        world.state(BodyId(99)),
        Err(SimError::UnknownBody(99))
    ));
}
