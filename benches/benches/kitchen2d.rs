//! Kitchen2D evaluation speed (issue 6 "Speed"): one pour (500 particles), one scoop (1000
//! particles) and one top-down push, each a full score-function evaluation from a fresh
//! world. Results feed `docs/performance-sims.md` (evaluations per minute).
//!
//! The inputs are fixed legal points that simulate the whole primitive (an illegal point
//! returns −1 without simulating and would time nothing): a pour that tilts by 3 rad, a scoop
//! through the bed, a 1 s push.

use criterion::{criterion_group, criterion_main, Criterion, SamplingMode};
use kitchen_sim::k2d::tasks::{PourTask, PushTask, ScoopTask, ScoreTask};
use std::hint::black_box;
use std::time::Duration;

const POUR_X: [f64; 8] = [0.5, 2.5, 9.0, 3.0, 5.0, 4.0, 3.5, 4.0];
const SCOOP_X: [f64; 9] = [0.1, 0.5, 0.3, 0.05, 0.4, 1.2, 0.5, 8.0, 5.0];
const PUSH_X: [f64; 6] = [-3.0, 0.0, 0.0, 1.0, 4.0, 0.0];

fn bench_kitchen2d(c: &mut Criterion) {
    let mut g = c.benchmark_group("kitchen2d");
    // Flat sampling: ten samples of one evaluation each (a pour takes seconds).
    g.sampling_mode(SamplingMode::Flat);
    g.sample_size(10);
    g.warm_up_time(Duration::from_millis(100));
    g.measurement_time(Duration::from_secs(20));
    let pour = PourTask::default();
    g.bench_function("pour_500_particles", |b| {
        b.iter(|| black_box(pour.score(black_box(&POUR_X), 1).expect("legal pour")))
    });
    let scoop = ScoopTask::default();
    g.bench_function("scoop_1000_particles", |b| {
        b.iter(|| black_box(scoop.score(black_box(&SCOOP_X), 1).expect("legal scoop")))
    });
    g.measurement_time(Duration::from_secs(3));
    let push = PushTask::default();
    g.bench_function("push_topdown", |b| {
        b.iter(|| black_box(push.score(black_box(&PUSH_X), 1).expect("legal push")))
    });
    g.finish();
}

criterion_group!(benches, bench_kitchen2d);
criterion_main!(benches);
