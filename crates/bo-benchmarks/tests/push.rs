//! The pushing adapters: same values as kitchen-sim, errors mapped, noise routed.

use bo_acquisition::objective::{from_unit, EvalError, Objective};
use bo_benchmarks::prelude::*;
use kitchen_sim::prelude::{Push14, Task};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn adapters_report_the_tasks_values() {
    let obj = push14();
    assert_eq!(obj.name(), "push14");
    assert_eq!(obj.dim(), 14);
    assert!((obj.optimum().unwrap() - 11.0727).abs() < 5e-5);
    let x = from_unit(&obj.bounds(), &[0.5; 14]);
    let plain = Push14::new().reward(&x, None).unwrap();
    assert_eq!(obj.eval(&x).unwrap().to_bits(), plain.to_bits());
    let mut a = ChaCha8Rng::seed_from_u64(1);
    let mut b = ChaCha8Rng::seed_from_u64(1);
    assert_eq!(
        obj.eval_noisy(&x, &mut a).unwrap().to_bits(),
        Push14::new().reward(&x, Some(&mut b)).unwrap().to_bits()
    );

    let p3 = push3([1.0, 2.0]).unwrap();
    assert_eq!(p3.dim(), 3);
    assert_eq!(p3.optimum(), Some(5.0));
    assert!(p3.eval(&[-3.0, -1.0, 10.0]).unwrap() <= 5.0);
    let p4 = push4_random_goal(3);
    assert_eq!(p4.dim(), 4);
    assert_eq!(p4.task().goal, kitchen_sim::push::random_goal(3));
    assert_eq!(push3_random_goal(3).task().goal, p4.task().goal);
}

#[test]
fn errors_are_mapped_to_eval_errors() {
    let obj = push14();
    assert!(matches!(
        obj.eval(&[0.0; 3]),
        Err(EvalError::DimensionMismatch {
            expected: 14,
            got: 3,
            ..
        })
    ));
    let mut x = from_unit(&obj.bounds(), &[0.5; 14]);
    x[0] = 6.0;
    assert!(matches!(
        obj.eval(&x),
        Err(EvalError::OutOfBounds { index: 0, .. })
    ));
    let p3 = push3([0.0, 0.0]).unwrap();
    let e = p3.eval(&[0.0, 0.0, 3.0]).unwrap_err();
    assert!(matches!(e, EvalError::Failed { .. }), "{e}");
    assert!(e.to_string().contains("push direction is undefined"), "{e}");
}
