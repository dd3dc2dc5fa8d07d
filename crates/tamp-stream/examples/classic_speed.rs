//! Prints grounding size and search speed on the classic domains.
//! `cargo run -p tamp-stream --example classic_speed --release`
use std::time::Instant;
use tamp_stream::domains::classic::*;
use tamp_stream::planner::PddlTask;
use tamp_stream::search::{HeuristicKind, SearchOptions};

fn main() {
    let cases: Vec<(&str, &str, String)> = vec![
        ("blocksworld-12", BLOCKSWORLD, blocksworld_problem(12, 1)),
        ("blocksworld-20", BLOCKSWORLD, blocksworld_problem(20, 1)),
        ("gripper-30", GRIPPER, gripper_problem(30)),
        (
            "logistics-6-2-12",
            LOGISTICS,
            logistics_problem(6, 2, 12, 1),
        ),
        (
            "blocksworld-derived-10",
            BLOCKSWORLD_DERIVED,
            blocksworld_derived_problem(10, 1),
        ),
    ];
    for (name, d, p) in &cases {
        let task = PddlTask::parse(d, p).unwrap();
        for (label, opts) in [
            ("gbfs-ff", SearchOptions::default()),
            (
                "gbfs-ff-lazy",
                SearchOptions {
                    lazy: true,
                    ..Default::default()
                },
            ),
            (
                "gbfs-add-nohelp",
                SearchOptions {
                    heuristic: HeuristicKind::Add,
                    helpful_actions: false,
                    ..Default::default()
                },
            ),
            (
                "astar-blind",
                SearchOptions {
                    heuristic: HeuristicKind::Blind,
                    max_expansions: 200_000,
                    ..SearchOptions::optimal()
                },
            ),
            (
                "astar-hmax",
                SearchOptions {
                    max_expansions: 200_000,
                    ..SearchOptions::optimal()
                },
            ),
        ] {
            let t = Instant::now();
            let sol = task.solve(&opts).unwrap();
            let dt = t.elapsed().as_secs_f64();
            println!(
                "{name:24} {label:16} facts {:5} actions {:6} ground {:.3}s search {:.3}s expanded {:7} evaluated {:7} -> {:.0} exp/s  {}",
                sol.ground.facts, sol.ground.actions, sol.ground.seconds, sol.search.seconds, sol.search.expanded, sol.search.evaluated,
                sol.search.expanded as f64 / sol.search.seconds.max(1e-9), match sol.outcome.plan() { Some(p) => format!("cost {}", p.cost), None => sol.outcome.describe() }
            );
            let _ = dt;
        }
    }
}
