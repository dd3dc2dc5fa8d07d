//! Helpers shared by the bo-acquisition examples (not an example itself: cargo only builds
//! `examples/*.rs` and `examples/*/main.rs`).

/// CPU time of the whole process (all threads) in ns, from `/proc/self/task/*/schedstat`
/// (Linux; 0 elsewhere): on a loaded machine it tracks the work done, which wall time does not.
pub fn cpu_ns() -> u64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0;
    };
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum()
}

/// A smooth test function on the scale of the ch. 6 E1 GP draws (s² = 5, short lengthscale).
#[allow(dead_code)] // not every example uses it
pub fn e1_objective(p: &[f64]) -> f64 {
    p.iter()
        .enumerate()
        .map(|(j, &v)| 2.0 * (9.0 * v + j as f64).sin())
        .sum()
}
