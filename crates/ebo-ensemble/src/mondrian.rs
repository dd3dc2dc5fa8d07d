//! Mondrian partitioning of the unit cube (ch. 8 §3.2) and the fixed partition of PBO (§3.9).
//!
//! A leaf is a box `[l, h]` with length `len(v) = Σ_d (h_d − l_d)` and data
//! `D_v = {x ∈ [l − ε, h + ε]}`. While there are fewer than `N_p` leaves, leaf `j` is chosen
//! with weight `len(v_j) · max(0, |D_{v_j}| − S)`, the dimension with probability
//! `(h_d − l_d)/len(v_j)`, the cut uniformly in `[l_d, h_d]`; the children keep the points with
//! `x_d ≤ u + ε` (left) and `x_d ≥ u − ε` (right). There is no lifetime (§9 item 2): the tree
//! stops at `N_p` leaves or when no leaf holds more than `S` points.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// One leaf: its box and the indices of the observations it holds (overlap included).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Leaf {
    /// Lower corner `l`.
    pub lo: Vec<f64>,
    /// Upper corner `h`.
    pub hi: Vec<f64>,
    /// Indices into the observations of `D_v`.
    pub points: Vec<usize>,
}

impl Leaf {
    /// `len(v) = Σ_d (h_d − l_d)`.
    pub fn length(&self) -> f64 {
        self.lo.iter().zip(&self.hi).map(|(l, h)| h - l).sum()
    }

    /// `vol(v) = Π_d (h_d − l_d)`.
    pub fn volume(&self) -> f64 {
        self.lo.iter().zip(&self.hi).map(|(l, h)| h - l).product()
    }

    /// Whether `x ∈ [l − ε, h + ε]`.
    pub fn holds(&self, x: &[f64], eps: f64) -> bool {
        x.iter()
            .zip(self.lo.iter().zip(&self.hi))
            .all(|(&v, (&l, &h))| v >= l - eps && v <= h + eps)
    }
}

/// Draws `i ~ Cat(w / Σw)`; `None` if every weight is zero.
fn categorical(w: &[f64], rng: &mut impl Rng) -> Option<usize> {
    let total: f64 = w.iter().sum();
    if total <= 0.0 {
        return None;
    }
    let u = rng.random::<f64>() * total;
    let mut acc = 0.0;
    let mut last = None;
    for (i, &v) in w.iter().enumerate() {
        if v > 0.0 {
            acc += v;
            last = Some(i);
            if u < acc {
                return Some(i);
            }
        }
    }
    last
}

/// Splits leaf `v` along dimension `dim` at `u` (§3.2), distributing `v`'s points with the
/// overlap `eps`.
fn split(v: &Leaf, dim: usize, u: f64, xs: &[Vec<f64>], eps: f64) -> (Leaf, Leaf) {
    let mut left = Leaf {
        lo: v.lo.clone(),
        hi: v.hi.clone(),
        points: Vec::new(),
    };
    let mut right = left.clone();
    left.hi[dim] = u;
    right.lo[dim] = u;
    for &i in &v.points {
        let xd = xs[i][dim];
        if xd <= u + eps {
            left.points.push(i);
        }
        if xd >= u - eps {
            right.points.push(i);
        }
    }
    (left, right)
}

fn cut(v: &Leaf, rng: &mut impl Rng) -> (usize, f64) {
    let sides: Vec<f64> = v.lo.iter().zip(&v.hi).map(|(l, h)| h - l).collect();
    let dim = categorical(&sides, rng).unwrap_or(0);
    let u = v.lo[dim] + rng.random::<f64>() * (v.hi[dim] - v.lo[dim]);
    (dim, u)
}

/// The data-driven Mondrian partition of `[0,1]^d` over `xs` (unit-cube points) with at most
/// `max_leaves` leaves, split threshold `split_threshold` and overlap `eps` (ch. 8 §3.2).
pub fn mondrian_partition(
    xs: &[Vec<f64>],
    d: usize,
    max_leaves: usize,
    split_threshold: usize,
    eps: f64,
    rng: &mut impl Rng,
) -> Vec<Leaf> {
    let root = Leaf {
        lo: vec![0.0; d],
        hi: vec![1.0; d],
        points: (0..xs.len()).collect(),
    };
    let mut leaves = vec![root];
    while leaves.len() < max_leaves {
        let w: Vec<f64> = leaves
            .iter()
            .map(|v| v.length() * v.points.len().saturating_sub(split_threshold) as f64)
            .collect();
        let Some(j) = categorical(&w, rng) else {
            break;
        };
        let (dim, u) = cut(&leaves[j], rng);
        let (left, right) = split(&leaves[j], dim, u, xs, eps);
        leaves[j] = left;
        leaves.push(right);
    }
    leaves
}

/// The PBO partition (ch. 8 §3.9): exactly `n_leaves` boxes, split weight `len(v)` (data
/// ignored). Returns boxes without points; use [`assign_points`] every iteration.
pub fn fixed_partition(d: usize, n_leaves: usize, rng: &mut impl Rng) -> Vec<Leaf> {
    let mut leaves = vec![Leaf {
        lo: vec![0.0; d],
        hi: vec![1.0; d],
        points: Vec::new(),
    }];
    while leaves.len() < n_leaves {
        let w: Vec<f64> = leaves.iter().map(Leaf::length).collect();
        let j = categorical(&w, rng).unwrap_or(0);
        let (dim, u) = cut(&leaves[j], rng);
        let (left, right) = split(&leaves[j], dim, u, &[], 0.0);
        leaves[j] = left;
        leaves.push(right);
    }
    leaves
}

/// Fills each box's points with the observations in `[l − ε, h + ε]`.
pub fn assign_points(boxes: &[Leaf], xs: &[Vec<f64>], eps: f64) -> Vec<Leaf> {
    boxes
        .iter()
        .map(|b| Leaf {
            lo: b.lo.clone(),
            hi: b.hi.clone(),
            points: (0..xs.len()).filter(|&i| b.holds(&xs[i], eps)).collect(),
        })
        .collect()
}
