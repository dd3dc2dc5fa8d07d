//! Additive kernels over a partition of the input dimensions (thesis ch. 6 §1.5, ch. 8 §1.2).

use super::se_ard::check_positive_indexed;
use super::{Kernel, Laplace, SeArd};
use crate::error::{GpError, Result};
use faer::{Mat, MatMut, MatRef};
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Largest group that is projected into a stack buffer; larger non-contiguous groups use a
/// heap buffer per call.
const STACK: usize = 16;

/// `k(x, x') = Σ_m k^{(m)}(x_{A_m}, x'_{A_m})` for disjoint groups `A_1..A_M` covering
/// `{0..d−1}` (thesis ch. 6 §1.5, ch. 8 §1.2).
///
/// Component `m` is a full kernel on the sub-vector `x[groups[m]]` (coordinates in the order
/// listed in `groups[m]`); its signal variance is the group's own scale `s_m²`. Log-parameters
/// are the concatenation of the components' log-parameters in group order (see
/// [`Additive::param_range`]). The per-component methods (`eval_component`, ...) are what the
/// per-group posteriors `μ^{(m)}`, `σ^{(m)2}` of Add-GP-UCB and Add-MES need.
///
/// Deserialisation re-validates the groups like [`Additive::new`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    try_from = "AdditiveSpec<K>",
    bound(
        serialize = "K: Serialize",
        deserialize = "K: Kernel + Deserialize<'de>"
    )
)]
pub struct Additive<K> {
    groups: Vec<Vec<usize>>,
    components: Vec<K>,
    /// Total input dimension `d`.
    #[serde(skip)]
    dim: usize,
    /// `param_offsets[m]..param_offsets[m+1]` are component `m`'s parameters.
    #[serde(skip)]
    param_offsets: Vec<usize>,
    /// `Some(start)` when group `m` is the ascending run `start..start+len` (projection is
    /// then a plain sub-slice, no copy).
    #[serde(skip)]
    runs: Vec<Option<usize>>,
}

/// Serialised form of [`Additive`], validated by [`Additive::new`] on load.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AdditiveSpec<K> {
    groups: Vec<Vec<usize>>,
    components: Vec<K>,
}

impl<K: Kernel> TryFrom<AdditiveSpec<K>> for Additive<K> {
    type Error = GpError;
    fn try_from(spec: AdditiveSpec<K>) -> Result<Self> {
        Self::new(spec.groups, spec.components)
    }
}

fn bad_groups(reason: String) -> GpError {
    GpError::InvalidArgument {
        what: "additive groups",
        reason,
    }
}

/// Checks that `groups` are non-empty, disjoint and cover `0..d` with `d = Σ |A_m|`; returns d.
fn validate_groups(groups: &[Vec<usize>]) -> Result<usize> {
    if groups.is_empty() {
        return Err(bad_groups("need at least one group".into()));
    }
    let d: usize = groups.iter().map(Vec::len).sum();
    let mut owner: Vec<Option<usize>> = vec![None; d];
    for (m, g) in groups.iter().enumerate() {
        if g.is_empty() {
            return Err(bad_groups(format!("group {m} is empty")));
        }
        for &i in g {
            if i >= d {
                return Err(bad_groups(format!(
                    "group {m} contains dimension {i}, but the groups hold {d} dims in total \
                     and must cover 0..{d} exactly once"
                )));
            }
            if let Some(first) = owner[i] {
                return Err(bad_groups(format!(
                    "dimension {i} appears in group {first} and again in group {m}"
                )));
            }
            owner[i] = Some(m);
        }
    }
    Ok(d)
}

/// The sub-vector `x[group]`: a sub-slice for an ascending run, else copied into `buf`/`heap`.
#[inline]
fn gather<'a>(
    group: &[usize],
    run: Option<usize>,
    x: &'a [f64],
    buf: &'a mut [f64; STACK],
    heap: &'a mut Vec<f64>,
) -> &'a [f64] {
    if let Some(start) = run {
        return &x[start..start + group.len()];
    }
    if group.len() <= STACK {
        for (b, &i) in buf.iter_mut().zip(group) {
            *b = x[i];
        }
        &buf[..group.len()]
    } else {
        heap.clear();
        heap.extend(group.iter().map(|&i| x[i]));
        heap
    }
}

impl<K: Kernel> Additive<K> {
    /// An additive kernel with component `components[m]` on the dimensions `groups[m]`.
    ///
    /// Fails with [`GpError::InvalidArgument`] naming the problem when there are no groups,
    /// the group and component counts differ, a group is empty, a dimension is repeated or
    /// out of range (the groups must cover `0..d` exactly once, `d = Σ_m |A_m|`), or a
    /// component's input dimension differs from its group's size.
    pub fn new(groups: Vec<Vec<usize>>, components: Vec<K>) -> Result<Self> {
        if groups.len() != components.len() {
            return Err(bad_groups(format!(
                "{} groups but {} components",
                groups.len(),
                components.len()
            )));
        }
        let dim = validate_groups(&groups)?;
        for (m, (g, c)) in groups.iter().zip(&components).enumerate() {
            if c.dim() != g.len() {
                return Err(bad_groups(format!(
                    "component {m} has input dimension {} but group {m} has {} dims",
                    c.dim(),
                    g.len()
                )));
            }
        }
        let mut param_offsets = vec![0];
        for c in &components {
            param_offsets.push(param_offsets.last().copied().unwrap_or(0) + c.n_params());
        }
        let runs = groups
            .iter()
            .map(|g| {
                let start = g[0];
                g.iter()
                    .enumerate()
                    .all(|(o, &i)| i == start + o)
                    .then_some(start)
            })
            .collect();
        Ok(Self {
            groups,
            components,
            dim,
            param_offsets,
            runs,
        })
    }

    /// Number of groups `M`.
    pub fn n_groups(&self) -> usize {
        self.groups.len()
    }

    /// The groups `A_1..A_M` (dimension indices).
    pub fn groups(&self) -> &[Vec<usize>] {
        &self.groups
    }

    /// Component kernel `m` (acting on `x[groups[m]]`). Panics if `m ≥ n_groups()`.
    pub fn component(&self, m: usize) -> &K {
        &self.components[m]
    }

    /// All component kernels, in group order.
    pub fn components(&self) -> &[K] {
        &self.components
    }

    /// The positions of component `m`'s parameters within [`Kernel::log_params`].
    pub fn param_range(&self, m: usize) -> Range<usize> {
        self.param_offsets[m]..self.param_offsets[m + 1]
    }

    /// The sub-vector `x[groups[m]]` of a full-length point.
    pub fn project(&self, m: usize, x: &[f64]) -> Vec<f64> {
        self.groups[m].iter().map(|&i| x[i]).collect()
    }

    /// The columns `groups[m]` of a point set (one point per row).
    pub fn project_rows(&self, m: usize, x: MatRef<'_, f64>) -> Mat<f64> {
        let g = &self.groups[m];
        Mat::from_fn(x.nrows(), g.len(), |i, j| x[(i, g[j])])
    }

    /// `k^{(m)}(a_{A_m}, b_{A_m})` for full-length points `a`, `b`.
    pub fn eval_component(&self, m: usize, a: &[f64], b: &[f64]) -> f64 {
        let (mut ba, mut bb) = ([0.0; STACK], [0.0; STACK]);
        let (mut ha, mut hb) = (Vec::new(), Vec::new());
        let (g, run) = (&self.groups[m], self.runs[m]);
        let sa = gather(g, run, a, &mut ba, &mut ha);
        let sb = gather(g, run, b, &mut bb, &mut hb);
        self.components[m].eval(sa, sb)
    }

    /// `k^{(m)}(a_{A_m}, a_{A_m})`, the prior variance of component `m` at `a`.
    pub fn diag_component(&self, m: usize, a: &[f64]) -> f64 {
        let mut ba = [0.0; STACK];
        let mut ha = Vec::new();
        let sa = gather(&self.groups[m], self.runs[m], a, &mut ba, &mut ha);
        self.components[m].diag(sa)
    }

    /// Returns `k^{(m)}(a, b)` and writes `∂k^{(m)}/∂a` into `grad` (full length `d`, zero
    /// outside group `m`).
    pub fn eval_component_grad_a(&self, m: usize, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        grad[..self.dim].iter_mut().for_each(|g| *g = 0.0);
        self.add_component_grad_a(m, a, b, grad)
    }

    /// `k^{(m)}(A_i, B_j)` for full-length point sets `a` (p×d) and `b` (q×d) into `out`.
    pub fn cross_component(
        &self,
        m: usize,
        a: MatRef<'_, f64>,
        b: MatRef<'_, f64>,
        out: MatMut<'_, f64>,
    ) {
        match self.runs[m] {
            Some(start) => {
                let len = self.groups[m].len();
                self.components[m].cross(a.subcols(start, len), b.subcols(start, len), out);
            }
            None => {
                let (pa, pb) = (self.project_rows(m, a), self.project_rows(m, b));
                self.components[m].cross(pa.as_ref(), pb.as_ref(), out);
            }
        }
    }

    /// Gram matrix of component `m` alone on the rows of `x` (full-length points).
    pub fn gram_component(&self, m: usize, x: MatRef<'_, f64>) -> Mat<f64> {
        match self.runs[m] {
            Some(start) => self.components[m].gram(x.subcols(start, self.groups[m].len())),
            None => self.components[m].gram(self.project_rows(m, x).as_ref()),
        }
    }

    /// Adds `∂k^{(m)}(a, b)/∂a` into the group-`m` entries of `grad`; returns `k^{(m)}(a, b)`.
    fn add_component_grad_a(&self, m: usize, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        let (mut ba, mut bb, mut bg) = ([0.0; STACK], [0.0; STACK], [0.0; STACK]);
        let (mut ha, mut hb) = (Vec::new(), Vec::new());
        let (g, run) = (&self.groups[m], self.runs[m]);
        let sa = gather(g, run, a, &mut ba, &mut ha);
        let sb = gather(g, run, b, &mut bb, &mut hb);
        if let Some(start) = run {
            return self.components[m].eval_grad_a(sa, sb, &mut grad[start..start + g.len()]);
        }
        let mut hg = Vec::new();
        let sub: &mut [f64] = if g.len() <= STACK {
            &mut bg[..g.len()]
        } else {
            hg.resize(g.len(), 0.0);
            &mut hg
        };
        let k = self.components[m].eval_grad_a(sa, sb, sub);
        for (&i, &v) in g.iter().zip(sub.iter()) {
            grad[i] = v;
        }
        k
    }
}

impl Additive<SeArd> {
    /// The common ch. 6 §1.5 [C] layout: component `m` is an SE kernel on group `m` with
    /// signal variance `signal_vars[m]` and one lengthscale `lengthscales[m]` for all of the
    /// group's dims. (The component is an [`SeArd`] initialised isotropically, so ML-II may
    /// later untie the lengthscales within a group.)
    pub fn se_groups(
        groups: Vec<Vec<usize>>,
        signal_vars: &[f64],
        lengthscales: &[f64],
    ) -> Result<Self> {
        check_per_group(&groups, signal_vars, "signal_vars")?;
        check_per_group(&groups, lengthscales, "lengthscales")?;
        let components = groups
            .iter()
            .zip(signal_vars.iter().zip(lengthscales))
            .map(|(g, (&s2, &l))| SeArd::isotropic(s2, l, g.len()))
            .collect::<Result<Vec<_>>>()?;
        Self::new(groups, components)
    }
}

impl Additive<Laplace> {
    /// The EBO `ExactLaplace` layout (ch. 8 §3.3): component `m` is a product Laplace kernel
    /// `s_m² exp(−Σ_{d∈A_m} λ_d |x_d − x'_d|)` with `signal_vars[m]` and the per-dimension
    /// rates `rates[d]` (full length `d`, indexed by input dimension). ch. 8 uses
    /// `s_m² = 1/K_g` so that `k(x, x) = 1`.
    pub fn laplace_groups(
        groups: Vec<Vec<usize>>,
        signal_vars: &[f64],
        rates: &[f64],
    ) -> Result<Self> {
        check_per_group(&groups, signal_vars, "signal_vars")?;
        let d = validate_groups(&groups)?;
        if rates.len() != d {
            return Err(GpError::DimensionMismatch {
                what: "Laplace rates (one per input dimension)",
                expected: d,
                got: rates.len(),
            });
        }
        for (i, &r) in rates.iter().enumerate() {
            check_positive_indexed("rates", i, r)?;
        }
        let components = groups
            .iter()
            .zip(signal_vars)
            .map(|(g, &s2)| Laplace::new(s2, g.iter().map(|&i| rates[i]).collect()))
            .collect::<Result<Vec<_>>>()?;
        Self::new(groups, components)
    }
}

/// One positive, finite value per group.
fn check_per_group(groups: &[Vec<usize>], values: &[f64], name: &'static str) -> Result<()> {
    if values.len() != groups.len() {
        return Err(GpError::DimensionMismatch {
            what: name,
            expected: groups.len(),
            got: values.len(),
        });
    }
    for (m, &v) in values.iter().enumerate() {
        check_positive_indexed(name, m, v)?;
    }
    Ok(())
}

impl<K: Kernel> Kernel for Additive<K> {
    fn dim(&self) -> usize {
        self.dim
    }

    fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        (0..self.n_groups())
            .map(|m| self.eval_component(m, a, b))
            .sum()
    }

    fn diag(&self, a: &[f64]) -> f64 {
        (0..self.n_groups())
            .map(|m| self.diag_component(m, a))
            .sum()
    }

    fn eval_grad_a(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        // Every dimension belongs to exactly one group, so the groups overwrite all of grad.
        (0..self.n_groups())
            .map(|m| self.add_component_grad_a(m, a, b, grad))
            .sum()
    }

    fn n_params(&self) -> usize {
        self.param_offsets[self.n_groups()]
    }

    fn log_params(&self) -> Vec<f64> {
        self.components
            .iter()
            .flat_map(|c| c.log_params())
            .collect()
    }

    fn set_log_params(&mut self, p: &[f64]) -> Result<()> {
        if p.len() != self.n_params() {
            return Err(GpError::DimensionMismatch {
                what: "log_params",
                expected: self.n_params(),
                got: p.len(),
            });
        }
        let old = self.log_params();
        for m in 0..self.n_groups() {
            let range = self.param_range(m);
            if let Err(e) = self.components[m].set_log_params(&p[range]) {
                // Restore the components already changed (their old values were valid), so a
                // failure leaves the kernel as it was.
                for r in 0..m {
                    let range = self.param_range(r);
                    self.components[r].set_log_params(&old[range])?;
                }
                return Err(match e {
                    GpError::InvalidHyperparameter {
                        name,
                        value,
                        reason,
                    } => GpError::InvalidHyperparameter {
                        name: format!("group[{m}].{name}"),
                        value,
                        reason,
                    },
                    other => other,
                });
            }
        }
        Ok(())
    }

    fn log_param_bounds(&self) -> Vec<(f64, f64)> {
        self.components
            .iter()
            .flat_map(|c| c.log_param_bounds())
            .collect()
    }

    fn param_names(&self) -> Vec<String> {
        self.components
            .iter()
            .enumerate()
            .flat_map(|(m, c)| {
                c.param_names()
                    .into_iter()
                    .map(move |n| format!("group[{m}].{n}"))
            })
            .collect()
    }

    fn eval_grad_params(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        let (mut ba, mut bb) = ([0.0; STACK], [0.0; STACK]);
        let (mut ha, mut hb) = (Vec::new(), Vec::new());
        let mut k = 0.0;
        for m in 0..self.n_groups() {
            let (g, run) = (&self.groups[m], self.runs[m]);
            let sa = gather(g, run, a, &mut ba, &mut ha);
            let sb = gather(g, run, b, &mut bb, &mut hb);
            k += self.components[m].eval_grad_params(sa, sb, &mut grad[self.param_range(m)]);
        }
        k
    }

    /// Sum of the components' (possibly GEMM-form) cross-covariances on projected columns.
    fn cross(&self, a: MatRef<'_, f64>, b: MatRef<'_, f64>, mut out: MatMut<'_, f64>) {
        self.cross_component(0, a, b, out.as_mut());
        if self.n_groups() > 1 {
            let mut tmp = Mat::<f64>::zeros(a.nrows(), b.nrows());
            for m in 1..self.n_groups() {
                self.cross_component(m, a, b, tmp.as_mut());
                out += &tmp;
            }
        }
    }

    fn gram(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        let mut k = self.gram_component(0, x);
        for m in 1..self.n_groups() {
            k += self.gram_component(m, x);
        }
        k
    }

    /// Concatenation of the components' contractions on their projected columns (each
    /// component's own fast path applies).
    fn gram_grad_contract(&self, x: MatRef<'_, f64>, w: MatRef<'_, f64>) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.n_params());
        for m in 0..self.n_groups() {
            let part = match self.runs[m] {
                Some(start) => {
                    self.components[m].gram_grad_contract(x.subcols(start, self.groups[m].len()), w)
                }
                None => self.components[m].gram_grad_contract(self.project_rows(m, x).as_ref(), w),
            };
            out.extend(part);
        }
        out
    }
}
