//! Solves the 2-D pick-and-place problem with each algorithm and prints plans and counts.
//! `cargo run -p tamp-stream --example pick_place_2d --release -- <targets> <seed>`

use tamp_stream::algorithms::{
    solve_adaptive, solve_focused, solve_incremental, FocusedOptions, IncrementalOptions,
};
use tamp_stream::domains::pick_place_2d::World2d;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let targets = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(2);
    let seed = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let world = World2d::random(targets, seed);
    let p = world.problem().expect("problem");
    let reg = world.registry();
    let runs = [
        (
            "incremental",
            solve_incremental(
                &p,
                &reg,
                &IncrementalOptions {
                    seed,
                    ..Default::default()
                },
            ),
        ),
        (
            "focused",
            solve_focused(
                &p,
                &reg,
                &FocusedOptions {
                    seed,
                    ..Default::default()
                },
            ),
        ),
        (
            "adaptive",
            solve_adaptive(
                &p,
                &reg,
                &FocusedOptions {
                    seed,
                    ..Default::default()
                },
            ),
        ),
    ];
    for (name, sol) in runs {
        let sol = sol.expect("no error");
        println!("== {name}: {}", sol.outcome.describe());
        if let Some(plan) = sol.plan() {
            for s in &plan.steps {
                println!("  {}  {:?}", s.step, s.values);
            }
            println!("  cost {:.3}", plan.cost);
        }
        let st = &sol.stats;
        println!(
            "  evaluations {} searches {} expanded {} iterations {} skeletons {} resets {} level {} objects {} facts {} time {:.3}s (search {:.3}s)",
            st.evaluations, st.searches, st.expanded, st.iterations, st.skeletons, st.resets, st.level, st.objects, st.facts, st.seconds, st.search_seconds
        );
        for (n, s) in &st.streams {
            println!(
                "    {n:20} calls {:5} ok {:5} outputs {:5}",
                s.calls, s.successes, s.outputs
            );
        }
    }
}
