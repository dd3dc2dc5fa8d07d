//! The Sobol' generator (ch. 8 §7, TuRBO candidates): published first points, the Joe–Kuo
//! data (primitive polynomials, odd initial numbers), Gray-code order against the
//! generator-matrix definition, stratification of 1-D and 2-D projections (also scrambled),
//! Owen scrambling (nets with Sobol's t-value bound, uniformity, non-linearity), and lower
//! L2-star discrepancy than uniform random points.

use ebo_ensemble::sobol::{direction_numbers, joe_kuo_row, owen_scramble, Sobol, MAX_DIM};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn first_points_match_the_published_values() {
    // Joe & Kuo / SciPy `Sobol(d=3, scramble=False)`: the first ten points (Gray-code order).
    let published = [
        [0.0, 0.0, 0.0],
        [0.5, 0.5, 0.5],
        [0.75, 0.25, 0.25],
        [0.25, 0.75, 0.75],
        [0.375, 0.375, 0.625],
        [0.875, 0.875, 0.125],
        [0.625, 0.125, 0.875],
        [0.125, 0.625, 0.375],
        [0.1875, 0.3125, 0.9375],
        [0.6875, 0.8125, 0.4375],
    ];
    let mut s = Sobol::new(3).unwrap();
    for p in published {
        assert_eq!(s.next_point().unwrap(), p.to_vec());
    }
    // The 2-D sequence is the 3-D one's first two coordinates.
    let mut s2 = Sobol::new(2).unwrap();
    let pts = s2.points(8).unwrap();
    for (p, q) in pts.iter().zip(&published) {
        assert_eq!(p[..], q[..2]);
    }
}

#[test]
fn bad_dimensions_are_errors() {
    assert!(Sobol::new(0).is_err());
    assert!(Sobol::new(MAX_DIM + 1).is_err());
    assert!(Sobol::scrambled(MAX_DIM + 1, &mut ChaCha8Rng::seed_from_u64(0)).is_err());
    assert!(direction_numbers(MAX_DIM).is_err());
    const { assert!(MAX_DIM >= 60, "the rover benchmark needs 60 dimensions") };
}

/// `x^k mod p` over GF(2) for the bit-mask polynomial `p` of degree `s`.
fn order_of_x(p: u32, s: u32) -> u32 {
    let mut r = 1u32;
    for k in 1..=(1u32 << s) {
        r <<= 1;
        if r & (1 << s) != 0 {
            r ^= p;
        }
        if r == 1 {
            return k;
        }
    }
    0
}

#[test]
fn joe_kuo_data_are_primitive_polynomials_with_odd_initial_numbers() {
    let mut seen = std::collections::HashSet::new();
    let mut last_degree = 0;
    for j in 1..MAX_DIM {
        let (s, a, m) = joe_kuo_row(j).unwrap();
        assert_eq!(m.len(), s as usize, "coordinate {j}");
        assert!(a < 1 << (s - 1), "coordinate {j}: a = {a}");
        let p = (1u32 << s) | (a << 1) | 1;
        assert_eq!(
            order_of_x(p, s),
            (1 << s) - 1,
            "coordinate {j}: not primitive"
        );
        assert!(seen.insert(p), "coordinate {j}: polynomial repeated");
        assert!(s >= last_degree, "degrees are non-decreasing");
        last_degree = s;
        for (k, &mk) in m.iter().enumerate() {
            assert!(
                mk % 2 == 1 && mk < 1 << (k + 1),
                "coordinate {j}: m_{} = {mk}",
                k + 1
            );
        }
    }
    assert!(joe_kuo_row(0).is_none());
}

#[test]
fn direction_numbers_satisfy_the_bratley_fox_recurrence() {
    // m_k = 2a_1 m_{k−1} ⊕ 4a_2 m_{k−2} ⊕ … ⊕ 2^{s−1}a_{s−1} m_{k−s+1} ⊕ 2^s m_{k−s} ⊕ m_{k−s},
    // with v_k = m_k / 2^k.
    for j in 1..MAX_DIM {
        let (s, a, m0) = joe_kuo_row(j).unwrap();
        let s = s as usize;
        let mut m: Vec<u64> = m0.iter().map(|&v| u64::from(v)).collect();
        while m.len() < 32 {
            let k = m.len();
            let mut x = m[k - s] ^ (m[k - s] << s);
            for i in 1..s {
                if (a >> (s - 1 - i)) & 1 == 1 {
                    x ^= m[k - i] << i;
                }
            }
            m.push(x);
        }
        let v = direction_numbers(j).unwrap();
        for k in 0..32 {
            assert_eq!(
                u64::from(v[k]),
                m[k] << (31 - k),
                "coordinate {j}, k = {}",
                k + 1
            );
        }
    }
}

#[test]
fn gray_code_order_equals_the_generator_matrix_definition() {
    // x_n (Gray order) = ⊕_k bit_k(g) v_k with g = n ⊕ (n >> 1).
    let d = MAX_DIM;
    let mut s = Sobol::new(d).unwrap();
    let v: Vec<[u32; 32]> = (0..d).map(|j| direction_numbers(j).unwrap()).collect();
    for n in 0u32..300 {
        let p = s.next_point().unwrap();
        let g = n ^ (n >> 1);
        for j in 0..d {
            let mut x = 0u32;
            for (k, vk) in v[j].iter().enumerate() {
                if (g >> k) & 1 == 1 {
                    x ^= vk;
                }
            }
            assert_eq!(p[j], f64::from(x) / 4_294_967_296.0, "n {n} coordinate {j}");
        }
    }
}

fn one_per_cell(vals: &[f64], cells: usize) -> bool {
    let mut count = vec![0usize; cells];
    for &v in vals {
        count[(v * cells as f64).floor() as usize] += 1;
    }
    count.iter().all(|&c| c == 1)
}

fn check_nets(make: &dyn Fn() -> Sobol) {
    for k in 1..=10usize {
        let n = 1usize << k;
        let mut s = make();
        let pts = s.points(n).unwrap();
        for j in 0..s.dim() {
            let col: Vec<f64> = pts.iter().map(|p| p[j]).collect();
            assert!(col.iter().all(|v| (0.0..1.0).contains(v)));
            assert!(one_per_cell(&col, n), "2^{k} points, coordinate {j}");
        }
        // Coordinates 0 and 1 form a (0, k, 2)-net: one point in every elementary box
        // 2^−a × 2^−(k−a).
        for a in 0..=k {
            let (ca, cb) = (1usize << a, 1usize << (k - a));
            let mut count = vec![0usize; n];
            for p in &pts {
                let ia = (p[0] * ca as f64).floor() as usize;
                let ib = (p[1] * cb as f64).floor() as usize;
                count[ia * cb + ib] += 1;
            }
            assert!(
                count.iter().all(|&c| c == 1),
                "2^{k} points, box 2^-{a}×2^-{}",
                k - a
            );
        }
    }
}

#[test]
fn projections_are_stratified_unscrambled_and_scrambled() {
    check_nets(&|| Sobol::new(MAX_DIM).unwrap());
    for seed in 0..3 {
        check_nets(&|| Sobol::scrambled(MAX_DIM, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap());
    }
}

#[test]
fn scrambling_is_seeded_random_and_stays_in_the_unit_cube() {
    let a = Sobol::scrambled(8, &mut ChaCha8Rng::seed_from_u64(1))
        .unwrap()
        .points(4096)
        .unwrap();
    let b = Sobol::scrambled(8, &mut ChaCha8Rng::seed_from_u64(1))
        .unwrap()
        .points(4096)
        .unwrap();
    let c = Sobol::scrambled(8, &mut ChaCha8Rng::seed_from_u64(2))
        .unwrap()
        .points(4096)
        .unwrap();
    let plain = Sobol::new(8).unwrap().points(4096).unwrap();
    assert_eq!(a, b, "same seed, same points");
    assert_ne!(a, c);
    assert_ne!(a, plain);
    assert!(a.iter().flatten().all(|v| (0.0..1.0).contains(v)));
    // The first point is the random shift, not the origin; the marginal means are ≈ 1/2
    // (the first 4096 points of each coordinate hit every cell of width 1/4096 once).
    assert!(a[0].iter().any(|&v| v != 0.0));
    for j in 0..8 {
        let mean: f64 = a.iter().map(|p| p[j]).sum::<f64>() / 4096.0;
        assert!(
            (mean - 0.5).abs() < 1.0 / 4096.0,
            "coordinate {j}: mean {mean}"
        );
    }
}

/// Warnock's formula for the L2-star discrepancy squared.
fn l2_star_sq(pts: &[Vec<f64>]) -> f64 {
    let n = pts.len() as f64;
    let d = pts[0].len() as i32;
    let t1 = 3f64.powi(-d);
    let t2: f64 = pts
        .iter()
        .map(|p| p.iter().map(|x| (1.0 - x * x) / 2.0).product::<f64>())
        .sum::<f64>()
        * 2.0
        / n;
    let mut t3 = 0.0;
    for p in pts {
        for q in pts {
            t3 += p
                .iter()
                .zip(q)
                .map(|(a, b)| 1.0 - a.max(*b))
                .product::<f64>();
        }
    }
    t1 - t2 + t3 / (n * n)
}

#[test]
fn sobol_has_lower_discrepancy_than_uniform_random_points() {
    let (d, n, reps) = (4, 256, 8);
    let mut sob = 0.0;
    let mut uni = 0.0;
    for seed in 0..reps {
        let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
        sob += l2_star_sq(&Sobol::scrambled(d, &mut rng).unwrap().points(n).unwrap());
        let u: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..d).map(|_| rng.random::<f64>()).collect())
            .collect();
        uni += l2_star_sq(&u);
    }
    let plain = l2_star_sq(&Sobol::new(d).unwrap().points(n).unwrap());
    // Random points: E D₂*² = (2^−d − 3^−d)/n; Sobol' points are far below that.
    let expected_uniform = (0.5f64.powi(d as i32) - 3f64.powi(-(d as i32))) / n as f64;
    assert!(
        (uni / reps as f64 / expected_uniform - 1.0).abs() < 0.5,
        "uniform {} vs expected {expected_uniform}",
        uni / reps as f64
    );
    assert!(
        sob < 0.2 * uni,
        "Sobol {sob} vs uniform {uni} (sums over {reps} runs)"
    );
    assert!(
        plain < 0.5 * uni / reps as f64,
        "unscrambled {plain} vs uniform {uni}"
    );
}

/// Sobol's bound `t ≤ Σ_{j ≤ s} (e_j − 1)` (`e_j` the degree of coordinate `j`'s primitive
/// polynomial; `x` for the first coordinate) for the first `s` coordinates.
fn sobol_t_bound(s: usize) -> u32 {
    (1..s).map(|j| joe_kuo_row(j).unwrap().0 - 1).sum()
}

/// Calls `f` with every composition `a` of `total` into `parts.len()` non-negative parts.
fn compositions(total: usize, parts: &mut Vec<usize>, at: usize, f: &mut dyn FnMut(&[usize])) {
    if at + 1 == parts.len() {
        parts[at] = total;
        f(parts);
        return;
    }
    for a in 0..=total {
        parts[at] = a;
        compositions(total - a, parts, at + 1, f);
    }
}

/// Whether every elementary interval `Π_j [c_j 2^{−a_j}, (c_j+1) 2^{−a_j})` with
/// `Σ a_j = m − t` holds exactly `2^t` of the `2^m` points (the (t, m, s)-net definition),
/// counted over all intervals.
fn is_net(pts: &[Vec<f64>], s: usize, m: usize, t: usize) -> bool {
    let mut ok = true;
    let mut parts = vec![0usize; s];
    compositions(m - t, &mut parts, 0, &mut |a| {
        let mut count = std::collections::HashMap::new();
        for p in pts {
            let cell: Vec<u64> = (0..s)
                .map(|j| (p[j] * (1u64 << a[j]) as f64).floor() as u64)
                .collect();
            *count.entry(cell).or_insert(0usize) += 1;
        }
        ok &= count.len() == 1 << (m - t) && count.values().all(|&c| c == 1 << t);
    });
    ok
}

#[test]
fn owen_scrambled_points_are_nets_with_the_unscrambled_t_value() {
    assert_eq!(
        (1..=5).map(sobol_t_bound).collect::<Vec<_>>(),
        [0, 0, 1, 3, 5]
    );
    for s in 1..=5 {
        let t = sobol_t_bound(s) as usize;
        for seed in 0..3 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let pts = Sobol::owen(s, &mut rng).unwrap().points(1 << 12).unwrap();
            let plain = Sobol::new(s).unwrap().points(1 << 12).unwrap();
            for m in t..=12 {
                let n = 1 << m;
                assert!(is_net(&pts[..n], s, m, t), "s {s} m {m} t {t} seed {seed}");
                assert!(is_net(&plain[..n], s, m, t), "unscrambled s {s} m {m}");
            }
        }
    }
    // The count can fail: 64 iid uniform points are not a (0, 6, 2)-net.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let iid: Vec<Vec<f64>> = (0..64)
        .map(|_| vec![rng.random::<f64>(), rng.random::<f64>()])
        .collect();
    assert!(!is_net(&iid, 2, 6, 0));
}

#[test]
fn owen_scrambling_is_seeded_uniform_and_in_the_unit_cube() {
    let make = |seed| {
        Sobol::owen(8, &mut ChaCha8Rng::seed_from_u64(seed))
            .unwrap()
            .points(4096)
            .unwrap()
    };
    let (a, b, c) = (make(1), make(1), make(2));
    let plain = Sobol::new(8).unwrap().points(4096).unwrap();
    assert_eq!(a, b, "same seed, same points");
    assert!(a.iter().zip(&c).all(|(p, q)| p != q), "different seeds");
    assert_ne!(a, plain);
    assert!(a.iter().chain(&c).flatten().all(|v| (0.0..1.0).contains(v)));
    for j in 0..8 {
        for pts in [&a, &c] {
            let mean: f64 = pts.iter().map(|p| p[j]).sum::<f64>() / 4096.0;
            assert!((mean - 0.5).abs() < 2e-3, "coordinate {j}: mean {mean}");
        }
    }
    // Each point is marginally U[0, 1): the scrambled origin (the first point) over 4096
    // seeds, 16 bins, counts within 5 sd of 256.
    let mut bins = [0usize; 16];
    for seed in 0..4096 {
        let p = Sobol::owen(2, &mut ChaCha8Rng::seed_from_u64(10_000 + seed))
            .unwrap()
            .next_point()
            .unwrap();
        bins[(p[1] * 16.0) as usize] += 1;
    }
    let sd = (4096.0f64 / 16.0 * 15.0 / 16.0).sqrt();
    assert!(
        bins.iter().all(|&c| (c as f64 - 256.0).abs() < 5.0 * sd),
        "{bins:?}"
    );
}

#[test]
fn owen_scrambling_is_a_nested_bijection_and_not_linear() {
    // Bijection of the 2^12 12-digit values that keeps every dyadic interval together.
    let key = 0x1234_5678_9abc_def0;
    let mut seen = std::collections::HashSet::new();
    for i in 0u32..1 << 12 {
        let x = i << 20;
        let y = owen_scramble(x, key);
        assert!(seen.insert(y >> 20), "two values share a 12-digit cell");
        // x and x + 1 (last digit) share their first 31 digits, so their images do too.
        assert_eq!(owen_scramble(x | 1, key) >> 1, y >> 1);
    }
    // The first four van der Corput points 0, 1/2, 3/4, 1/4 XOR to zero; the linear scramble
    // keeps that (L(a ⊕ b) = La ⊕ Lb, the shifts cancel), Owen's does not (its deeper digits are
    // independent flips per prefix).
    let xor4 = |pts: Vec<Vec<f64>>| {
        pts.iter()
            .map(|p| (p[0] * 4_294_967_296.0) as u32)
            .fold(0u32, |a, b| a ^ b)
    };
    let mut nonzero = 0;
    for seed in 0..100 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let lin = Sobol::scrambled(1, &mut rng).unwrap().points(4).unwrap();
        assert_eq!(xor4(lin), 0);
        let owen = Sobol::owen(1, &mut rng).unwrap().points(4).unwrap();
        nonzero += usize::from(xor4(owen) != 0);
    }
    assert!(nonzero >= 99, "{nonzero}/100");
}
