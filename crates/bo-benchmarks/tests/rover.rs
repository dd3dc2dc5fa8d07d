//! Rover 60-D: the spec's straight-line value, obstacles cost, normalisation round trip.

use bo_acquisition::objective::{EvalError, Objective};
use bo_benchmarks::rover::{
    in_collision, in_collision_brute_force, path_cost, unit_from_waypoints, waypoints_from_unit,
    CubicBezier, EndpointMode, Rover60, ROVER_FREE_COST, ROVER_GOAL, ROVER_START,
};
use bo_benchmarks::rover_obstacles::{ROVER_OBSTACLE_CENTRES, ROVER_OBSTACLE_SIDE};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn straight_waypoints() -> Vec<[f64; 2]> {
    (0..30)
        .map(|i| {
            let t = i as f64 / 29.0;
            [
                ROVER_START[0] + t * (ROVER_GOAL[0] - ROVER_START[0]),
                ROVER_START[1] + t * (ROVER_GOAL[1] - ROVER_START[1]),
            ]
        })
        .collect()
}

#[test]
fn obstacle_list_has_the_specs_count_and_bounds() {
    assert_eq!(ROVER_OBSTACLE_CENTRES.len(), 113);
    assert_eq!(ROVER_OBSTACLE_SIDE, 0.05);
    for c in ROVER_OBSTACLE_CENTRES {
        assert!(c.iter().all(|v| (0.0..1.0).contains(v)), "{c:?}");
    }
    // First and last entries of the spec's list.
    assert_eq!(ROVER_OBSTACLE_CENTRES[0], [0.43143755, 0.20876147]);
    assert_eq!(ROVER_OBSTACLE_CENTRES[112], [0.04959159, 0.535785]);
}

#[test]
fn straight_line_has_the_specs_value() {
    let rover = Rover60::new();
    let x = unit_from_waypoints(&straight_waypoints());
    let f = rover.eval(&x).unwrap();
    assert!((f - (-2.504)).abs() < 0.03, "straight-line reward {f}");
    // The fit reproduces the line, so the end penalties vanish and the cost is the obstacle
    // integral plus 0.05 × length.
    let curve = CubicBezier::fit(&straight_waypoints());
    let (c0, c1) = (curve.eval(0.0), curve.eval(1.0));
    assert!((c0[0] - 0.05).abs() < 1e-12 && (c1[1] - 0.95).abs() < 1e-12);
    let length = 0.9 * 2f64.sqrt();
    let in_obstacles = (5.0 - f - ROVER_FREE_COST * length) / 20.0;
    assert!(
        in_obstacles > 0.3 && in_obstacles < length,
        "{in_obstacles}"
    );
    // The thesis' way-point penalty variant agrees here: first/last way-points are s and g.
    let thesis = Rover60 {
        endpoint_mode: EndpointMode::Waypoints,
        ..Rover60::new()
    };
    assert!((thesis.eval(&x).unwrap() - f).abs() < 1e-12);
}

#[test]
fn least_squares_cubic_reproduces_a_cubic() {
    // Points sampled from a cubic Bézier at its chord-length parameters are fitted exactly
    // only if those parameters coincide with the curve's own; a straight cubic at uniform
    // speed has that property.
    let truth = CubicBezier {
        control: [[0.1, 0.2], [0.3, 0.4], [0.5, 0.6], [0.7, 0.8]],
    };
    let pts: Vec<[f64; 2]> = (0..30).map(|i| truth.eval(i as f64 / 29.0)).collect();
    let fit = CubicBezier::fit(&pts);
    for t in [0.0, 0.3, 0.77, 1.0] {
        let (a, b) = (fit.eval(t), truth.eval(t));
        assert!((a[0] - b[0]).abs() < 1e-10 && (a[1] - b[1]).abs() < 1e-10);
    }
    // Degenerate input (all points equal) gives a finite curve at that point.
    let same = vec![[0.4, 0.6]; 30];
    let c = CubicBezier::fit(&same);
    assert!((c.eval(0.5)[0] - 0.4).abs() < 1e-9);
    // Two clusters of repeated points: fewer than four distinct parameters.
    let mut two = vec![[0.2, 0.2]; 15];
    two.extend(vec![[0.8, 0.8]; 15]);
    let c = CubicBezier::fit(&two);
    let (a, b) = (c.eval(0.0), c.eval(1.0));
    assert!(a.iter().chain(&b).all(|v| v.is_finite()));
    assert!((a[0] - 0.2).abs() < 1e-6 && (b[0] - 0.8).abs() < 1e-6);
}

#[test]
fn through_an_obstacle_costs_more_than_around_it() {
    // A horizontal segment of length 0.1 through an obstacle's centre versus a detour 0.06
    // above it; use the first obstacle whose detour is free and whose segment meets no other.
    let n = 200;
    let line = |c: [f64; 2], y: f64| -> Vec<[f64; 2]> {
        (0..=n)
            .map(|i| [c[0] - 0.05 + 0.1 * i as f64 / n as f64, y])
            .collect()
    };
    let (through, around) = ROVER_OBSTACLE_CENTRES
        .iter()
        .find_map(|&c| {
            let through = line(c, c[1]);
            let mut around = vec![[c[0] - 0.05, c[1]]];
            around.extend(line(c, c[1] + 0.06));
            around.push([c[0] + 0.05, c[1]]);
            let inside = through.iter().filter(|&&p| in_collision(p)).count();
            // Only this obstacle: 0.05 of the 0.1 segment, i.e. about half of the samples.
            let alone = inside.abs_diff(n / 2) <= 1;
            let free = around.iter().all(|&p| !in_collision(p));
            (alone && free).then_some((through, around))
        })
        .expect("some obstacle stands alone");
    let (cost_through, cost_around) = (path_cost(&through), path_cost(&around));
    assert!(cost_through > cost_around);
    // Closed forms: 0.05 per unit length plus 20 per unit length inside the 0.05-wide square.
    assert!((cost_through - (0.05 * 0.1 + 20.0 * 0.05)).abs() < 20.0 * 0.1 / n as f64 + 1e-9);
    assert!((cost_around - 0.05 * (0.1 + 0.12)).abs() < 1e-9);

    // End to end: a trajectory bent around the obstacles the straight line crosses scores
    // better than the straight line, if some detour of a random search avoids them.
    let rover = Rover60::new();
    let straight = rover
        .eval(&unit_from_waypoints(&straight_waypoints()))
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut best = f64::NEG_INFINITY;
    for _ in 0..300 {
        // A bent path s -> m -> g through a random middle way-point.
        let m = [rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)];
        let w: Vec<[f64; 2]> = (0..30)
            .map(|i| {
                let t = i as f64 / 29.0;
                let (a, b) = if t < 0.5 {
                    (ROVER_START, m)
                } else {
                    (m, ROVER_GOAL)
                };
                let u = if t < 0.5 { 2.0 * t } else { 2.0 * t - 1.0 };
                [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])]
            })
            .collect();
        best = best.max(rover.reward_of_waypoints(&w));
    }
    assert!(
        best > straight + 1.0,
        "best detour {best} vs straight {straight}"
    );
}

#[test]
fn value_is_invariant_to_the_normalisation_round_trip() {
    let rover = Rover60::new();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..50 {
        let x: Vec<f64> = (0..60).map(|_| rng.random_range(0.0..1.0)).collect();
        let w = waypoints_from_unit(&x);
        let back = unit_from_waypoints(&w);
        for (a, b) in x.iter().zip(&back) {
            assert!((a - b).abs() < 1e-14);
        }
        let f = rover.eval(&x).unwrap();
        assert!((f - rover.eval(&back).unwrap()).abs() < 1e-9);
        assert!((f - rover.reward_of_waypoints(&w)).abs() < 1e-12);
        assert!(f <= 5.0);
    }
}

#[test]
fn grid_lookup_matches_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..20_000 {
        let p = [rng.random_range(-0.1..1.1), rng.random_range(-0.1..1.1)];
        assert_eq!(in_collision(p), in_collision_brute_force(p), "{p:?}");
    }
    // Half-open squares: the lower-left corner is inside, the upper-right one is not.
    let c = ROVER_OBSTACLE_CENTRES[0];
    assert!(in_collision([c[0] - 0.025, c[1] - 0.025]));
    assert!(in_collision_brute_force([c[0] - 0.025, c[1] - 0.025]));
    assert!(in_collision([1.0, 0.5]) && in_collision([0.5, -1e-9]));
}

#[test]
fn noise_and_bad_input() {
    let rover = Rover60::new();
    let x = unit_from_waypoints(&straight_waypoints());
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let noisy = rover.eval_noisy(&x, &mut rng).unwrap();
    assert!((noisy - rover.eval(&x).unwrap()).abs() < 0.1);
    let quiet = Rover60 {
        waypoint_noise_sd: 0.0,
        ..Rover60::new()
    };
    assert_eq!(
        quiet.eval_noisy(&x, &mut rng).unwrap(),
        quiet.eval(&x).unwrap()
    );
    assert!(matches!(
        rover.eval(&x[..59]),
        Err(EvalError::DimensionMismatch {
            expected: 60,
            got: 59,
            ..
        })
    ));
    let mut bad = x.clone();
    bad[7] = 1.5;
    assert!(matches!(
        rover.eval(&bad),
        Err(EvalError::OutOfBounds { index: 7, .. })
    ));
    bad[7] = f64::NAN;
    assert!(rover
        .eval(&bad)
        .unwrap_err()
        .to_string()
        .contains("x[7] = NaN"));
    assert_eq!(rover.dim(), 60);
    assert_eq!(rover.optimum(), None);
}
