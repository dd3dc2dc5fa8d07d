//! The opt-in random split-merge Metropolis–Hastings move of [`GibbsOptions::split_merge`]
//! (Jain & Neal 2004, "A split-merge Markov chain Monte Carlo procedure for the Dirichlet
//! process mixture model", with random rather than restricted-Gibbs splits), for the collapsed
//! structure posterior `p(z | D) ∝ p(D | z) Π_m Γ(|A_m| + α)/Γ(α)` of thesis §8.3 / ch. 8 §2.1.
//!
//! Single-site Gibbs moves one dimension at a time; when the data are informative, moving a
//! whole group (joining two groups, or splitting one) one dimension at a time passes through
//! states that are tens of nats worse, so the chain stays in a coarse or over-split mode. One
//! proposal here: pick an ordered pair `(i, j)` of distinct dimensions uniformly.
//! - `z_i = z_j = a` (split): `j` moves to an empty label `b` drawn uniformly from the `E`
//!   empty labels, every other member of `A_a` follows `j` with probability ½. The proposal
//!   ratio is `q(z'→z)/q(z→z') = ½ · E · 2^{|A_a|−2}` (the reverse merge is chosen w.p. ½).
//! - `z_i = a ≠ z_j = b`, with probability ½ (merge): all of `A_b` moves to `a`. The ratio is
//!   the inverse of the split's at `z'`: `2 / ((E+1) · 2^{|A_a|+|A_b|−2})`.
//! - `z_i = a ≠ z_j = b`, otherwise (exchange): `A_a ∪ A_b` is re-split with `i` in `a`, `j` in
//!   `b` and every other member on either side with probability ½; symmetric, ratio 1. This
//!   moves several dimensions between two groups at once (e.g. `{0..4},{5}` → `{0,1,2},{3,4,5}`).
//!
//! Accepting with probability `min(1, π(z')/π(z) · ratio)` keeps `π` stationary (detailed
//! balance for each ordered pair: the merge of `(i, j)` undoes exactly the splits of `(i, j)`).
//! A merge that would break a group-size cap in force is rejected, which keeps the capped
//! posterior stationary. The target is the exact conditional's (`count_self = false`,
//! [`NewGroupWeight::PerEmptyLabel`]); other settings are refused by the options check.

use super::state::GibbsState;
use super::{GibbsOptions, NewGroupWeight};
use crate::error::{GpError, Result};
use rand::{Rng, RngCore};
use std::f64::consts::LN_2;

/// `ln Γ(n + α) − ln Γ(α) = Σ_{k<n} ln(α + k)`: one group's factor of the collapsed
/// Dirichlet–multinomial prior (ch. 8 §2.1).
fn log_rising(n: usize, alpha: f64) -> f64 {
    (0..n).map(|k| (alpha + k as f64).ln()).sum()
}

/// `ln U`, `U` uniform strictly inside `(0, 1)`.
fn ln_uniform(rng: &mut impl RngCore) -> f64 {
    (((rng.next_u64() >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)).ln()
}

/// Checks that a split-merge target exists for `opts` (see the module docs).
pub(super) fn validate(opts: &GibbsOptions) -> Result<()> {
    if opts.split_merge > 0
        && (opts.count_self || opts.new_group_weight != NewGroupWeight::PerEmptyLabel)
    {
        return Err(GpError::InvalidArgument {
            what: "GibbsOptions::split_merge",
            reason: "split-merge moves target the exact collapsed posterior; they need \
                     count_self = false and new_group_weight = PerEmptyLabel"
                .into(),
        });
    }
    Ok(())
}

/// One split-merge proposal from the current state (whose likelihood is `loglik`); returns the
/// likelihood of the state after the accept/reject step and whether it moved.
pub(super) fn split_merge_step(
    state: &mut GibbsState<'_>,
    alpha: f64,
    cap: Option<usize>,
    loglik: f64,
    rng: &mut impl Rng,
) -> Result<(f64, bool)> {
    let d = state.z.len();
    if d < 2 {
        return Ok((loglik, false));
    }
    let i = rng.random_range(0..d);
    let mut j = rng.random_range(0..d - 1);
    if j >= i {
        j += 1;
    }
    let a = state.z[i];
    let mut proposal = state.z.clone();
    let empties: Vec<usize> = (0..state.counts.len())
        .filter(|&m| state.counts[m] == 0)
        .collect();
    let log_ratio = if state.z[j] == a {
        if empties.is_empty() {
            return Ok((loglik, false));
        }
        let b = empties[rng.random_range(0..empties.len())];
        proposal[j] = b;
        let mut moved = 1;
        for (k, p) in proposal.iter_mut().enumerate() {
            if k != i && k != j && *p == a && rng.random::<bool>() {
                *p = b;
                moved += 1;
            }
        }
        let n_a = state.counts[a];
        let prior =
            log_rising(n_a - moved, alpha) + log_rising(moved, alpha) - log_rising(n_a, alpha);
        prior + (empties.len() as f64).ln() + (n_a - 2) as f64 * LN_2 - LN_2
    } else if rng.random::<bool>() {
        let b = state.z[j];
        let (n_a, n_b) = (state.counts[a], state.counts[b]);
        if cap.is_some_and(|c| n_a + n_b > c) {
            return Ok((loglik, false));
        }
        for m in proposal.iter_mut().filter(|m| **m == b) {
            *m = a;
        }
        let prior = log_rising(n_a + n_b, alpha) - log_rising(n_a, alpha) - log_rising(n_b, alpha);
        prior + LN_2 - ((empties.len() + 1) as f64).ln() - (n_a + n_b - 2) as f64 * LN_2
    } else {
        // Exchange: re-split A_a ∪ A_b with i in a, j in b, every other member to either side
        // with probability ½ (symmetric proposal).
        let b = state.z[j];
        let (n_a, n_b) = (state.counts[a], state.counts[b]);
        let mut new_a = 1;
        for (k, p) in proposal.iter_mut().enumerate() {
            if k != i && k != j && (*p == a || *p == b) {
                *p = if rng.random::<bool>() { a } else { b };
                new_a += usize::from(*p == a);
            }
        }
        let new_b = n_a + n_b - new_a;
        if cap.is_some_and(|c| new_a > c || new_b > c) {
            return Ok((loglik, false));
        }
        log_rising(new_a, alpha) + log_rising(new_b, alpha)
            - log_rising(n_a, alpha)
            - log_rising(n_b, alpha)
    };
    let proposed = state.loglik_of(&proposal)?;
    if !proposed.is_finite() {
        return Ok((loglik, false));
    }
    if ln_uniform(rng) < proposed - loglik + log_ratio {
        state.reset(proposal);
        Ok((proposed, true))
    } else {
        Ok((loglik, false))
    }
}
