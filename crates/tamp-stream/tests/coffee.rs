//! The coffee task (spec §4.7) parses and is solved with simple geometric streams over a 1-D
//! table; the plan has the expected shape and passes the independent validator.

use rand::Rng;
use std::collections::BTreeMap;
use std::sync::Arc;
use tamp_stream::algorithms::{solve_focused, FocusedOptions, TampSolution};
use tamp_stream::domains::coffee::{Scene, SceneObject};
use tamp_stream::stream::{StreamRegistry, Value};

/// A swept control: the x-interval it passes through, the lowest height it reaches, and the
/// objects it is meant to touch.
#[derive(Debug)]
struct Control {
    x_lo: f64,
    x_hi: f64,
    y_lo: f64,
    ignore: Vec<String>,
}

fn control(x_a: f64, x_b: f64, y_lo: f64, ignore: &[&str]) -> Value {
    Value::opaque(Control {
        x_lo: x_a.min(x_b),
        x_hi: x_a.max(x_b),
        y_lo,
        ignore: ignore.iter().map(|s| s.to_string()).collect(),
    })
}

/// Geometric streams for a scene. `pour_collision_margin` widens the pour sweep.
fn registry(scene: &Scene) -> StreamRegistry {
    let objs: Arc<BTreeMap<String, SceneObject>> = Arc::new(
        scene
            .objects
            .iter()
            .map(|o| (o.name.to_string(), o.clone()))
            .collect(),
    );
    let faucet = scene.faucet_x;
    let size = {
        let objs = objs.clone();
        move |v: &Value| -> Option<(f64, f64)> {
            objs.get(v.as_sym()?).map(|o| (o.width, o.height))
        }
    };
    let xy = |v: &Value| -> Option<(f64, f64)> {
        let r = v.as_real()?;
        Some((r[0], r[1]))
    };
    let mut reg = StreamRegistry::new();
    reg.sampler("sample-grasp", |_, rng| {
        Some(vec![Value::real([rng.random_range(0.0..=1.0)])])
    });
    {
        let size = size.clone();
        reg.function("grasp-control", move |x| {
            let (_, h) = size(&x[1])?;
            let (px, py) = xy(&x[2])?;
            let y = py + h * x[3].as_real()?[0];
            let name = x[1].as_sym()?;
            Some(vec![
                Value::real([px, y + 5.0]),
                control(px - 0.3, px + 0.3, y, &[name]),
            ])
        });
    }
    reg.function("fill-pose", move |_| Some(vec![Value::real([faucet, 8.0])]));
    {
        let size = size.clone();
        // Stand-in for the learned pour sampler: draws a relative x; only 2 <= |dx| <= 5 pours.
        reg.sampler("sample-pour", move |x, rng| {
            let (w_o, _) = size(&x[1])?;
            let (_, h_t) = size(&x[3])?;
            let (tx, ty) = xy(&x[4])?;
            let dx: f64 = rng.random_range(-8.0..8.0);
            if !(2.0..=5.0).contains(&dx.abs()) {
                return None;
            }
            let q = [tx + dx, ty + h_t + 3.0];
            let names = [x[1].as_sym()?, x[3].as_sym()?];
            Some(vec![
                Value::real(q),
                control(tx, q[0] + dx.signum() * w_o / 2.0, ty + h_t + 1.0, &names),
            ])
        });
    }
    {
        let size = size.clone();
        // Stand-in for the learned scoop sampler: 70 % of the draws scoop enough sugar.
        reg.sampler("sample-scoop", move |x, rng| {
            let (w_t, h_t) = size(&x[3])?;
            let (tx, ty) = xy(&x[4])?;
            if rng.random_range(0.0..1.0) > 0.7 {
                return None;
            }
            let depth: f64 = rng.random_range(0.2..0.8);
            let names = [x[1].as_sym()?, x[3].as_sym()?];
            Some(vec![
                Value::real([tx, ty + h_t + 3.0]),
                Value::real([tx, ty + h_t + 4.0]),
                control(
                    tx - w_t / 2.0 + 0.3,
                    tx + w_t / 2.0 - 0.3,
                    ty + depth * h_t,
                    &names,
                ),
            ])
        });
    }
    {
        let size = size.clone();
        reg.function("dump-control", move |x| {
            let (_, h_t) = size(&x[3])?;
            let (tx, ty) = xy(&x[4])?;
            let names = [x[1].as_sym()?, x[3].as_sym()?];
            Some(vec![
                Value::real([tx + 0.8, ty + h_t + 3.0]),
                Value::real([tx + 0.8, ty + h_t + 4.0]),
                control(tx - 0.2, tx + 1.3, ty + h_t + 0.5, &names),
            ])
        });
    }
    {
        let size = size.clone();
        reg.function("stir-control", move |x| {
            let (w_t, h_t) = size(&x[3])?;
            let (tx, ty) = xy(&x[4])?;
            let names = [x[1].as_sym()?, x[3].as_sym()?];
            Some(vec![
                Value::real([tx, ty + h_t + 4.0]),
                Value::real([tx, ty + h_t + 5.0]),
                control(tx - w_t / 2.0 + 0.2, tx + w_t / 2.0 - 0.2, ty + 0.5, &names),
            ])
        });
    }
    {
        let size = size.clone();
        reg.function("push-control", move |x| {
            let (w_b, _) = size(&x[1])?;
            let (px, _) = xy(&x[2])?;
            let (p2x, _) = xy(&x[3])?;
            let name = x[1].as_sym()?;
            Some(vec![
                Value::real([px + w_b / 2.0 + 0.5, 0.5]),
                Value::real([p2x + w_b / 2.0 + 0.5, 0.5]),
                control(
                    px.min(p2x) - w_b / 2.0,
                    px.max(p2x) + w_b / 2.0 + 1.0,
                    0.0,
                    &[name],
                ),
            ])
        });
    }
    {
        let size = size.clone();
        reg.function("stack-pose", move |x| {
            let (_, h_b) = size(&x[1])?;
            let (bx, by) = xy(&x[2])?;
            Some(vec![Value::real([bx, by + h_b])])
        });
    }
    reg.function("plan-motion", move |x| {
        let (a, _) = xy(&x[1])?;
        let (b, _) = xy(&x[2])?;
        Some(vec![control(a, b, 12.0, &[])])
    });
    {
        let size = size.clone();
        reg.function("plan-motion-holding", move |x| {
            let (a, _) = xy(&x[1])?;
            let (b, _) = xy(&x[4])?;
            let (_, h) = size(&x[2])?;
            let name = x[2].as_sym()?;
            Some(vec![control(a, b, 12.0 - h, &[name])])
        });
    }
    reg.test("test-collision", move |x| {
        let (Some(c), Some((w, h)), Some((px, py)), Some(name)) = (
            x[0].downcast::<Control>(),
            size(&x[1]),
            xy(&x[2]),
            x[1].as_sym(),
        ) else {
            return false;
        };
        !c.ignore.iter().any(|i| i == name)
            && c.x_hi > px - w / 2.0
            && c.x_lo < px + w / 2.0
            && c.y_lo < py + h
    });
    reg
}

fn assert_coffee_shape(sol: &TampSolution) {
    let plan = sol
        .plan()
        .unwrap_or_else(|| panic!("not solved: {}", sol.outcome.describe()));
    let names = plan.action_names();
    let first = |a: &str| {
        names
            .iter()
            .position(|n| *n == a)
            .unwrap_or_else(|| panic!("no {a} in {names:?}"))
    };
    let last = |a: &str| names.iter().rposition(|n| *n == a).unwrap();
    for a in ["push", "fill", "pour", "scoop", "dump", "stir", "stack"] {
        first(a);
    }
    assert_eq!(
        names.iter().filter(|n| **n == "push").count(),
        1,
        "{names:?}"
    );
    assert!(first("scoop") < first("dump"), "{names:?}");
    assert!(
        first("fill") < first("stir")
            && first("pour") < first("stir")
            && first("dump") < first("stir")
    );
    assert!(
        first("push") < last("stack"),
        "the block moves before the cup lands on it"
    );
    // No two moves in a row (CanMove).
    for w in names.windows(2) {
        assert!(
            !(w[0].starts_with("move") && w[1].starts_with("move")),
            "{names:?}"
        );
    }
    // Every action costs 1.
    assert_eq!(plan.cost, plan.steps.len() as f64);
    // The block ends at the goal x with the cup on top of it.
    let push = &plan.steps[first("push")];
    assert_eq!(push.step.args[5], "pgoal");
}

#[test]
fn coffee_domain_parses_with_the_declared_streams() {
    let scene = Scene::random(0);
    let p = scene
        .problem()
        .expect("coffee domain, streams and problem check");
    assert_eq!(p.domain.ast.actions.len(), 11);
    assert_eq!(p.streams.len(), 12);
    let collision = p
        .streams
        .iter()
        .find(|s| s.decl.name == "test-collision")
        .unwrap();
    assert!(
        collision.eager && !collision.optimistic_success,
        "collision is used under `not unsafe`"
    );
    p.check_registry(&registry(&scene))
        .expect("every stream implemented");
}

#[test]
fn coffee_task_solved_by_focused() {
    for seed in 0..2 {
        let scene = Scene::random(seed);
        let p = scene.problem().unwrap();
        let reg = registry(&scene);
        let sol = solve_focused(
            &p,
            &reg,
            &FocusedOptions {
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        assert_coffee_shape(&sol);
        sol.validate(&p).expect("validator accepts the coffee plan");
    }
}
