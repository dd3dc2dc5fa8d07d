//! The two NN hyperparameter-tuning objectives of thesis ch. 6 E3 (spec ch. 6 §7 "NN
//! hyperparameter tuning", §8 E3, Table 6.3): maximise the validation score of a one-hidden-layer
//! `tanh` network trained by Levenberg–Marquardt, as a function of four training
//! hyperparameters.
//!
//! * Inputs (the objective's box): hidden units `∈ [1, 100]` (floored), initial damping
//!   `μ ∈ [10⁻⁶, 100]`, `μ`-decrease factor `∈ [0.01, 1]`, `μ`-increase factor `∈ [1.01, 20]`.
//! * Network: `n_in → H tanh → K` with a linear output (Boston, `K = 1`) or a softmax output
//!   (cancer, `K = 2`). Inputs are min–max scaled to `[−1, 1]` over the whole data set
//!   (MATLAB `mapminmax`), and so are the regression targets. Weights start from a
//!   Nguyen–Widrow draw of a fixed seed ([`Mlp::nguyen_widrow`]).
//! * Training ([`train_lm`]): Levenberg–Marquardt on the mean squared error (MATLAB `trainlm`
//!   semantics: step `δ = −(JᵀJ + μI)⁻¹Jᵀe`; accept and set `μ ← μ·μ_dec` if the training MSE
//!   drops, else `μ ← μ·μ_inc` and retry; stop at `μ > 10¹⁰`, `‖Jᵀe‖ < 10⁻¹⁵`, 10 consecutive
//!   validation failures, or the epoch cap). The network's forward pass is a `candle` tensor
//!   program; its Jacobian is written in closed form straight into a faer matrix. The damped
//!   normal equations of the smaller Gram matrix (`JᵀJ` or `JJᵀ`, the two give the same step
//!   by the push-through identity; lower triangle only) are solved with faer by a Cholesky
//!   factorisation per `μ` retry, switching to one symmetric eigendecomposition per epoch for
//!   epochs with many retries ([`DampedSolver`]).
//! * Boston housing (506 × 13): interleaved 80/10/10 split (MATLAB `divideint`), score
//!   `20 − best validation MSE` in the original target units (k$²).
//! * Breast cancer, original Wisconsin (699 × 9, features `∈ {1..10}` scaled to `[0.1, 1]`,
//!   the 16 missing "bare nuclei" values imputed by the column mean \[A\]): a fixed seeded random
//!   70/20/10 split, one-hot targets, score `1 − validation classification error` of the network
//!   at its best validation MSE.
//!
//! Deviations from the thesis' MATLAB runs, all \[A\]: the 120 s wall-clock cap is replaced by
//! an epoch cap ([`LmConfig::max_epochs`]) so that a score is a deterministic function of its
//! input; the output layer starts uniform in `[−0.5, 0.5]`; the cancer split is a seeded random
//! split (MATLAB's default `dividerand` is not reproducible either). The scores therefore match
//! the thesis' only qualitatively (spec §8 says so too).

use crate::datasets::{self, Dataset, DatasetError};
use bo_acquisition::objective::{check_input, EvalError, Objective};
use candle_core::{Device, Tensor};
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::solvers::Solve;
use faer::{Accum, Mat, MatRef, Side};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// Why a network could not be built or trained.
#[derive(Debug, Error)]
pub enum NnError {
    /// A parameter or an input is outside its allowed range.
    #[error("{what} = {value} is invalid: {reason}")]
    InvalidInput {
        /// The parameter.
        what: &'static str,
        /// Its value, formatted.
        value: String,
        /// What is allowed.
        reason: &'static str,
    },
    /// Arrays whose shapes do not fit together.
    #[error("shape mismatch in {what}: expected {expected}, got {got}")]
    Shape {
        /// What was checked.
        what: &'static str,
        /// Expected size.
        expected: usize,
        /// Actual size.
        got: usize,
    },
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// The eigendecomposition of the Gram matrix failed.
    #[error("Levenberg–Marquardt step: {0}")]
    Solve(String),
    /// A shipped data set could not be parsed.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

type Result<T> = std::result::Result<T, NnError>;

fn invalid(what: &'static str, value: impl ToString, reason: &'static str) -> NnError {
    NnError::InvalidInput {
        what,
        value: value.to_string(),
        reason,
    }
}

/// The output layer of the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputKind {
    /// Linear output, regression (Boston).
    Linear,
    /// Softmax over `K` classes, one-hot targets (cancer).
    Softmax,
}

/// A one-hidden-layer `tanh` network `n_in → hidden → n_out` (ch. 6 §7), its parameters in one
/// vector laid out as `[W1 (hidden × n_in, row-major), b1 (hidden), W2 (n_out × hidden,
/// row-major), b2 (n_out)]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    /// Input width.
    pub n_in: usize,
    /// Hidden units `H`.
    pub hidden: usize,
    /// Output width `K`.
    pub n_out: usize,
    /// Output layer.
    pub output: OutputKind,
    /// All parameters (see the type docs for the layout).
    pub params: Vec<f64>,
}

impl Mlp {
    /// Number of parameters `H·n_in + H + K·H + K`.
    pub fn n_params_for(n_in: usize, hidden: usize, n_out: usize) -> usize {
        hidden * n_in + hidden + n_out * hidden + n_out
    }

    /// A network with the given parameters; errors name a zero width or a parameter vector of
    /// the wrong length.
    pub fn new(
        n_in: usize,
        hidden: usize,
        n_out: usize,
        output: OutputKind,
        params: Vec<f64>,
    ) -> Result<Self> {
        for (what, v) in [
            ("Mlp::n_in", n_in),
            ("Mlp::hidden", hidden),
            ("Mlp::n_out", n_out),
        ] {
            if v == 0 {
                return Err(invalid(what, v, "must be at least 1"));
            }
        }
        if output == OutputKind::Softmax && n_out < 2 {
            return Err(invalid(
                "Mlp::n_out",
                n_out,
                "a softmax needs at least 2 outputs",
            ));
        }
        let expected = Self::n_params_for(n_in, hidden, n_out);
        if params.len() != expected {
            return Err(NnError::Shape {
                what: "Mlp parameter vector",
                expected,
                got: params.len(),
            });
        }
        if let Some(i) = params.iter().position(|p| !p.is_finite()) {
            return Err(invalid(
                "Mlp::params",
                format!("[{i}] = {}", params[i]),
                "must be finite",
            ));
        }
        Ok(Self {
            n_in,
            hidden,
            n_out,
            output,
            params,
        })
    }

    /// Nguyen–Widrow initialisation (MATLAB `initnw`) for inputs in `[−1, 1]`: hidden weight
    /// rows uniform in `[−1, 1]` rescaled to norm `β = 0.7·H^{1/n_in}`, hidden biases uniform in
    /// `[−β, β]`; output weights and biases uniform in `[−0.5, 0.5]` \[A\]. Every number comes
    /// from `ChaCha8Rng::seed_from_u64(seed)`.
    pub fn nguyen_widrow(
        n_in: usize,
        hidden: usize,
        n_out: usize,
        output: OutputKind,
        seed: u64,
    ) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let beta = 0.7 * (hidden as f64).powf(1.0 / n_in.max(1) as f64);
        let mut params = Vec::with_capacity(Self::n_params_for(n_in, hidden, n_out));
        for _ in 0..hidden {
            let row: Vec<f64> = (0..n_in).map(|_| rng.random_range(-1.0..1.0)).collect();
            let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
            params.extend(row.iter().map(|v| beta * v / norm));
        }
        params.extend((0..hidden).map(|_| rng.random_range(-beta..beta)));
        params.extend((0..n_out * hidden + n_out).map(|_| rng.random_range(-0.5..0.5)));
        Self::new(n_in, hidden, n_out, output, params)
    }

    fn tensors(&self, dev: &Device) -> Result<[Tensor; 4]> {
        let (h, p, k) = (self.hidden, self.n_in, self.n_out);
        let mut at = 0;
        let mut take = |len: usize| {
            let s = self.params[at..at + len].to_vec();
            at += len;
            s
        };
        Ok([
            Tensor::from_vec(take(h * p), (h, p), dev)?,
            Tensor::from_vec(take(h), h, dev)?,
            Tensor::from_vec(take(k * h), (k, h), dev)?,
            Tensor::from_vec(take(k), k, dev)?,
        ])
    }

    /// Hidden activations `tanh(X W1ᵀ + b1)` (n × H) and outputs (n × K; softmax applied for
    /// [`OutputKind::Softmax`]) of the rows of `x` (n × n_in).
    fn forward_t(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let dev = x.device();
        let [w1, b1, w2, b2] = self.tensors(dev)?;
        let hid = x.matmul(&w1.t()?)?.broadcast_add(&b1)?.tanh()?;
        let z = hid.matmul(&w2.t()?)?.broadcast_add(&b2)?;
        let out = match self.output {
            OutputKind::Linear => z,
            OutputKind::Softmax => candle_nn::ops::softmax_last_dim(&z)?,
        };
        Ok((hid, out))
    }

    /// Network outputs for the rows of `x` (row-major, `n × n_in`), row-major `n × K`.
    pub fn forward(&self, x: &[f64]) -> Result<Vec<f64>> {
        let n = rows_of(x.len(), self.n_in, "Mlp::forward input")?;
        let xt = Tensor::from_vec(x.to_vec(), (n, self.n_in), &Device::Cpu)?;
        Ok(self.forward_t(&xt)?.1.flatten_all()?.to_vec1::<f64>()?)
    }

    /// The Jacobian of the outputs with respect to [`Mlp::params`], times `scale`, written into
    /// `jac` (`(n·K) × P`, row `i·K + c` = `scale · ∂out_{ic}/∂θ`), from the inputs `x`
    /// (row-major `n × n_in`) and the hidden activations `hid` (`n × H`) and outputs `out`
    /// (`n × K`) of [`Mlp::forward_t`] at them. `g` is scratch of `n·K·H` values.
    ///
    /// Closed form for the one-hidden-layer net: with `S_i = ∂out_i/∂z_i` (identity, or
    /// `diag(p) − ppᵀ` for softmax) and `D = 1 − h²`, `∂out_c/∂W2_{kj} = S_{ck} h_j`,
    /// `∂out_c/∂b2_k = S_{ck}`, `∂out_c/∂W1_{jl} = g_{cj} x_l` and `∂out_c/∂b1_j = g_{cj}` with
    /// `g_{cj} = (Σ_k S_{ck} W2_{kj}) D_j`. Written column by column straight into faer's
    /// column-major storage: the training loop's Gram products read `jac` as it is, with no
    /// intermediate tensors or copies (session 14; the candle broadcast form it replaces
    /// allocated four `(n·K) × P`-sized buffers per epoch).
    fn jacobian_into(
        &self,
        x: &[f64],
        hid: &[f64],
        out: &[f64],
        scale: f64,
        g: &mut Vec<f64>,
        mut jac: faer::MatMut<'_, f64>,
    ) {
        let (p, h, k) = (self.n_in, self.hidden, self.n_out);
        let n = x.len() / p;
        let rows = n * k;
        debug_assert_eq!((jac.nrows(), jac.ncols()), (rows, self.params.len()));
        let w2 = &self.params[h * p + h..h * p + h + k * h];
        // S_{i,c,m}: the output Jacobian of sample i.
        let s = |i: usize, c: usize, m: usize| match self.output {
            OutputKind::Linear => f64::from(u8::from(c == m)),
            OutputKind::Softmax => {
                let (pc, pm) = (out[i * k + c], out[i * k + m]);
                if c == m {
                    pc - pc * pm
                } else {
                    -(pc * pm)
                }
            }
        };
        g.clear();
        g.resize(rows * h, 0.0);
        for i in 0..n {
            for c in 0..k {
                for j in 0..h {
                    let sw: f64 = (0..k).map(|m| s(i, c, m) * w2[m * h + j]).sum();
                    let hij = hid[i * h + j];
                    g[(i * k + c) * h + j] = sw * (1.0 - hij * hij);
                }
            }
        }
        // W1_{jl} at column j·p + l, then b1, W2, b2.
        for j in 0..h {
            for l in 0..p {
                let col = column(jac.as_mut(), j * p + l);
                for i in 0..n {
                    let xil = x[i * p + l];
                    for c in 0..k {
                        let r = i * k + c;
                        col[r] = g[r * h + j] * xil * scale;
                    }
                }
            }
        }
        for j in 0..h {
            let col = column(jac.as_mut(), h * p + j);
            for r in 0..rows {
                col[r] = g[r * h + j] * scale;
            }
        }
        let w2_at = h * p + h;
        for m in 0..k {
            for j in 0..h {
                let col = column(jac.as_mut(), w2_at + m * h + j);
                for i in 0..n {
                    for c in 0..k {
                        col[i * k + c] = s(i, c, m) * hid[i * h + j] * scale;
                    }
                }
            }
        }
        let b2_at = w2_at + k * h;
        for m in 0..k {
            let col = column(jac.as_mut(), b2_at + m);
            for i in 0..n {
                for c in 0..k {
                    col[i * k + c] = s(i, c, m) * scale;
                }
            }
        }
    }

    /// Hidden activations (`n × H`) and outputs (`n × K`), both row-major, of the rows of
    /// `xt`, as plain vectors.
    fn forward_vecs(&self, xt: &Tensor) -> Result<(Vec<f64>, Vec<f64>)> {
        let (hid, out) = self.forward_t(xt)?;
        Ok((
            hid.flatten_all()?.to_vec1::<f64>()?,
            out.flatten_all()?.to_vec1::<f64>()?,
        ))
    }

    /// The Jacobian `(n·K) × P` of the outputs at the rows of `x` (row-major), row-major.
    pub fn jacobian(&self, x: &[f64]) -> Result<Vec<f64>> {
        let n = rows_of(x.len(), self.n_in, "Mlp::jacobian input")?;
        let xt = Tensor::from_vec(x.to_vec(), (n, self.n_in), &Device::Cpu)?;
        let (hid, out) = self.forward_vecs(&xt)?;
        let np = self.params.len();
        let rows = n * self.n_out;
        let mut jac = Mat::zeros(rows, np);
        self.jacobian_into(x, &hid, &out, 1.0, &mut Vec::new(), jac.as_mut());
        Ok((0..rows)
            .flat_map(|r| (0..np).map(move |c| (r, c)))
            .map(|(r, c)| jac[(r, c)])
            .collect())
    }
}

/// Column `c` of a column-major matrix as a slice (faer's owned matrices are column-major with
/// unit row stride).
fn column(m: faer::MatMut<'_, f64>, c: usize) -> &mut [f64] {
    m.col_mut(c)
        .try_as_col_major_mut()
        .expect("faer matrices store columns contiguously")
        .as_slice_mut()
}

fn rows_of(len: usize, width: usize, what: &'static str) -> Result<usize> {
    if width == 0 || len % width != 0 || len == 0 {
        return Err(NnError::Shape {
            what,
            expected: width,
            got: len,
        });
    }
    Ok(len / width)
}

/// A training/validation/test split of a data set, prepared for the network: scaled inputs
/// (row-major), targets (`n × K`, row-major) in the units the loss is measured in.
#[derive(Debug, Clone, PartialEq)]
pub struct PreparedData {
    /// Input width.
    pub n_in: usize,
    /// Output width `K`.
    pub n_out: usize,
    /// Output layer.
    pub output: OutputKind,
    /// Training inputs.
    pub x_train: Vec<f64>,
    /// Training targets.
    pub t_train: Vec<f64>,
    /// Validation inputs.
    pub x_val: Vec<f64>,
    /// Validation targets.
    pub t_val: Vec<f64>,
    /// Test inputs (held out, unused by the score, kept for completeness).
    pub x_test: Vec<f64>,
    /// Test targets.
    pub t_test: Vec<f64>,
    /// For a linear output trained on `[−1, 1]`-scaled targets: `(a, b)` with
    /// `original = a·scaled + b`, so residuals are measured in the original units.
    pub target_map: (f64, f64),
}

impl PreparedData {
    /// Prepares `data` (regression with [`OutputKind::Linear`], or classification with
    /// [`OutputKind::Softmax`] and class indices `0..K` as targets) with the given split of
    /// row indices. Inputs are min–max scaled to `[−1, 1]` per column over all rows (a constant
    /// column maps to 0); regression targets likewise.
    pub fn new(data: &Dataset, output: OutputKind, split: &Split) -> Result<Self> {
        let n = data.n_rows();
        let p = data.n_features();
        if n == 0 || p == 0 {
            return Err(invalid(
                "Dataset",
                format!("{n} × {p}"),
                "needs rows and features",
            ));
        }
        split.validate(n)?;
        let mut lo = vec![f64::INFINITY; p];
        let mut hi = vec![f64::NEG_INFINITY; p];
        for (i, row) in data.features.iter().enumerate() {
            if row.len() != p {
                return Err(NnError::Shape {
                    what: "Dataset feature row",
                    expected: p,
                    got: row.len(),
                });
            }
            for (j, &v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(invalid(
                        "Dataset feature",
                        format!("[{i}][{j}] = {v}"),
                        "must be finite",
                    ));
                }
                lo[j] = lo[j].min(v);
                hi[j] = hi[j].max(v);
            }
        }
        let scale = |v: f64, lo: f64, hi: f64| {
            if hi > lo {
                2.0 * (v - lo) / (hi - lo) - 1.0
            } else {
                0.0
            }
        };
        let (n_out, target_map, targets): (usize, (f64, f64), Vec<Vec<f64>>) = match output {
            OutputKind::Linear => {
                let tlo = data.targets.iter().copied().fold(f64::INFINITY, f64::min);
                let thi = data
                    .targets
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max);
                if !(tlo.is_finite() && thi.is_finite() && thi > tlo) {
                    return Err(invalid(
                        "Dataset targets",
                        format!("[{tlo}, {thi}]"),
                        "need a finite, non-constant range",
                    ));
                }
                let a = (thi - tlo) / 2.0;
                (
                    1,
                    (a, tlo + a),
                    data.targets.iter().map(|&t| vec![t]).collect(),
                )
            }
            OutputKind::Softmax => {
                let k = data.class_names.len().max(2);
                let mut rows = Vec::with_capacity(n);
                for (i, &t) in data.targets.iter().enumerate() {
                    if !(t >= 0.0 && t.fract() == 0.0 && (t as usize) < k) {
                        return Err(invalid(
                            "Dataset class target",
                            format!("[{i}] = {t}"),
                            "must be a class index 0..K",
                        ));
                    }
                    let mut row = vec![0.0; k];
                    row[t as usize] = 1.0;
                    rows.push(row);
                }
                (k, (1.0, 0.0), rows)
            }
        };
        let gather = |idx: &[usize]| {
            let x: Vec<f64> = idx
                .iter()
                .flat_map(|&i| (0..p).map(move |j| (i, j)))
                .map(|(i, j)| scale(data.features[i][j], lo[j], hi[j]))
                .collect();
            let t: Vec<f64> = idx
                .iter()
                .flat_map(|&i| targets[i].iter().copied())
                .collect();
            (x, t)
        };
        let (x_train, t_train) = gather(&split.train);
        let (x_val, t_val) = gather(&split.val);
        let (x_test, t_test) = gather(&split.test);
        Ok(Self {
            n_in: p,
            n_out,
            output,
            x_train,
            t_train,
            x_val,
            t_val,
            x_test,
            t_test,
            target_map,
        })
    }

    /// Training rows.
    pub fn n_train(&self) -> usize {
        self.t_train.len() / self.n_out
    }

    /// Validation rows.
    pub fn n_val(&self) -> usize {
        self.t_val.len() / self.n_out
    }
}

/// Row indices of a training/validation/test split.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Split {
    /// Training rows.
    pub train: Vec<usize>,
    /// Validation rows.
    pub val: Vec<usize>,
    /// Test rows.
    pub test: Vec<usize>,
}

impl Split {
    /// MATLAB `divideint`-style interleaved split: in every block of `train + val + test`
    /// consecutive rows, the first `train` go to training, the next `val` to validation, the
    /// rest to test (80/10/10 is `interleaved(n, 8, 1, 1)`).
    pub fn interleaved(n: usize, train: usize, val: usize, test: usize) -> Result<Self> {
        let block = train + val + test;
        if train == 0 || val == 0 || n < block {
            return Err(invalid(
                "Split::interleaved",
                format!("n = {n}, {train}/{val}/{test}"),
                "need train ≥ 1, val ≥ 1 and n ≥ one block",
            ));
        }
        let mut s = Split {
            train: vec![],
            val: vec![],
            test: vec![],
        };
        for i in 0..n {
            let r = i % block;
            if r < train {
                s.train.push(i)
            } else if r < train + val {
                s.val.push(i)
            } else {
                s.test.push(i)
            }
        }
        Ok(s)
    }

    /// A seeded random split with fractions `train_frac`, `val_frac` (the rest is test):
    /// a Fisher–Yates permutation from `ChaCha8Rng::seed_from_u64(seed)`, then consecutive
    /// chunks of `round(n·frac)` rows.
    pub fn random(n: usize, train_frac: f64, val_frac: f64, seed: u64) -> Result<Self> {
        if !(train_frac > 0.0 && val_frac > 0.0 && train_frac + val_frac <= 1.0) {
            return Err(invalid(
                "Split::random fractions",
                format!("{train_frac}, {val_frac}"),
                "need positive fractions summing to at most 1",
            ));
        }
        let n_tr = (n as f64 * train_frac).round() as usize;
        let n_va = (n as f64 * val_frac).round() as usize;
        if n_tr == 0 || n_va == 0 || n_tr + n_va > n {
            return Err(invalid(
                "Split::random n",
                n,
                "too few rows for these fractions",
            ));
        }
        let mut idx: Vec<usize> = (0..n).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for i in (1..n).rev() {
            let j = rng.random_range(0..=i);
            idx.swap(i, j);
        }
        Ok(Split {
            train: idx[..n_tr].to_vec(),
            val: idx[n_tr..n_tr + n_va].to_vec(),
            test: idx[n_tr + n_va..].to_vec(),
        })
    }

    fn validate(&self, n: usize) -> Result<()> {
        if self.train.is_empty() || self.val.is_empty() {
            return Err(invalid(
                "Split",
                format!("{} train, {} val", self.train.len(), self.val.len()),
                "needs training and validation rows",
            ));
        }
        if let Some(&i) = self
            .train
            .iter()
            .chain(&self.val)
            .chain(&self.test)
            .find(|&&i| i >= n)
        {
            return Err(invalid(
                "Split row index",
                i,
                "is not a row of the data set",
            ));
        }
        Ok(())
    }
}

/// Levenberg–Marquardt settings (MATLAB `trainlm` defaults where the spec is silent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmConfig {
    /// Epoch cap (MATLAB: 1000); replaces the thesis' 120 s cap \[A\].
    pub max_epochs: usize,
    /// Consecutive validation failures that stop training (10, spec §7).
    pub max_fail: usize,
    /// Stop when `‖Jᵀe‖` falls below this (1e−15, spec §7).
    pub min_grad: f64,
    /// Stop when `μ` exceeds this (MATLAB: 1e10).
    pub mu_max: f64,
}

impl Default for LmConfig {
    fn default() -> Self {
        Self {
            max_epochs: 1000,
            max_fail: 10,
            min_grad: 1e-15,
            mu_max: 1e10,
        }
    }
}

/// The four tuned hyperparameters (spec ch. 6 §7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmHyper {
    /// Hidden units `H ≥ 1`.
    pub hidden: usize,
    /// Initial damping `μ > 0`.
    pub mu: f64,
    /// Factor applied to `μ` after an accepted step, in `(0, 1]`.
    pub mu_dec: f64,
    /// Factor applied to `μ` after a rejected step, `> 1`.
    pub mu_inc: f64,
}

impl LmHyper {
    /// Checks the ranges: `H ≥ 1`, `μ > 0`, `μ_dec ∈ (0, 1]`, `μ_inc > 1`, all finite.
    pub fn validate(&self) -> Result<()> {
        if self.hidden == 0 {
            return Err(invalid("LmHyper::hidden", 0, "need at least 1 hidden unit"));
        }
        if !(self.mu.is_finite() && self.mu > 0.0) {
            return Err(invalid(
                "LmHyper::mu",
                self.mu,
                "must be positive and finite",
            ));
        }
        if !(self.mu_dec > 0.0 && self.mu_dec <= 1.0) {
            return Err(invalid(
                "LmHyper::mu_dec",
                self.mu_dec,
                "must lie in (0, 1]",
            ));
        }
        if !(self.mu_inc.is_finite() && self.mu_inc > 1.0) {
            return Err(invalid(
                "LmHyper::mu_inc",
                self.mu_inc,
                "must be finite and > 1",
            ));
        }
        Ok(())
    }
}

/// Why training stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// `max_fail` consecutive validation failures.
    ValidationStop,
    /// The epoch cap.
    MaxEpochs,
    /// `μ` exceeded `mu_max`.
    MuMax,
    /// The gradient norm fell below `min_grad`.
    MinGrad,
    /// The Jacobian or the residuals stopped being finite (an overflowing network): the best
    /// network so far is kept, as MATLAB's `trainlm` ends on a NaN performance.
    NonFinite,
}

/// What a training run reports.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainReport {
    /// Validation MSE of the initial network.
    pub initial_val_mse: f64,
    /// Best validation MSE reached (the returned network's).
    pub best_val_mse: f64,
    /// Validation classification error of the returned network (softmax only).
    pub best_val_error: Option<f64>,
    /// Training MSE at the end.
    pub final_train_mse: f64,
    /// Epochs run.
    pub epochs: usize,
    /// Why it stopped.
    pub stop: StopReason,
}

/// Residuals `out − t` (flattened) in the loss units.
fn residuals(net: &Mlp, data: &PreparedData, x: &Tensor, t: &[f64]) -> Result<Vec<f64>> {
    let out = net.forward_t(x)?.1.flatten_all()?.to_vec1::<f64>()?;
    Ok(loss_residuals(data, &out, t))
}

/// `a·out + b − t` elementwise, with `(a, b)` the data's target map.
fn loss_residuals(data: &PreparedData, out: &[f64], t: &[f64]) -> Vec<f64> {
    let (a, b) = data.target_map;
    out.iter().zip(t).map(|(o, t)| a * o + b - t).collect()
}

/// One forward pass over the training rows: the hidden activations and outputs the Jacobian
/// needs, and the residuals `out − t` the loss needs.
struct TrainForward {
    hid: Vec<f64>,
    out: Vec<f64>,
    e: Vec<f64>,
}

fn train_forward(net: &Mlp, data: &PreparedData, xt: &Tensor) -> Result<TrainForward> {
    let (hid, out) = net.forward_vecs(xt)?;
    let e = loss_residuals(data, &out, &data.t_train);
    Ok(TrainForward { hid, out, e })
}

fn mse(e: &[f64]) -> f64 {
    e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64
}

fn class_error(net: &Mlp, x: &Tensor, t: &[f64]) -> Result<f64> {
    let out = net.forward_t(x)?.1.to_vec2::<f64>()?;
    let k = net.n_out;
    let argmax = |r: &[f64]| {
        (0..r.len())
            .max_by(|&i, &j| r[i].total_cmp(&r[j]))
            .unwrap_or(0)
    };
    let wrong = out
        .iter()
        .enumerate()
        .filter(|(i, r)| argmax(r) != argmax(&t[i * k..(i + 1) * k]))
        .count();
    Ok(wrong as f64 / out.len() as f64)
}

/// Cholesky solves of `G + μI` an epoch makes before it switches to one symmetric
/// eigendecomposition of `G` for its remaining `μ` retries. On the 2-core VM (faer, one
/// thread, session 13) the eigendecomposition costs 9-25 Choleskys at n = 300-722, and most
/// epochs accept their first or second step: paying for Choleskys first and switching once
/// they have cost about one eigendecomposition (the ski-rental rule) is never much worse
/// than the better of the two.
pub(crate) const CHOLESKY_SOLVES_BEFORE_EIGEN: usize = 8;

/// Solves the damped normal equations `(G + μI) w = r` of one Levenberg–Marquardt epoch for
/// every `μ` retry (MATLAB `trainlm`'s `(JJ + μI) \ je`). The first
/// [`CHOLESKY_SOLVES_BEFORE_EIGEN`] retries factor `G + μI` by Cholesky; after them, or as soon
/// as `G + μI` is not numerically positive definite, one symmetric eigendecomposition
/// `G = U Λ Uᵀ` serves every further retry as `U (Uᵀr ⊘ (max(λ, 0) + μ))`. Only the lower
/// triangle of `G` is read. Where the eigensolver does not converge the epoch stays on the
/// Cholesky path, and the training skips the eigen path for its remaining epochs
/// ([`DampedSolver::eigen_failed`]): the failing eigensolver runs to its iteration limit before
/// it gives up, and the next epoch's Gram matrix is close to this one.
pub(crate) struct DampedSolver {
    /// `G` (lower triangle read).
    gram: Mat<f64>,
    /// `r`.
    rhs: Mat<f64>,
    /// Whether this epoch may use the eigen path.
    try_eigen: bool,
    /// Cholesky solves made so far.
    cholesky_solves: usize,
    /// `(U, max(λ, 0), Uᵀr)` once built.
    eigen: Option<(Mat<f64>, Vec<f64>, Mat<f64>)>,
    /// The eigensolver was tried and did not converge.
    eigen_failed: bool,
}

impl DampedSolver {
    /// `None` when `G`'s lower triangle or `r` holds a non-finite entry; the eigen path only
    /// when `try_eigen`.
    pub(crate) fn new(gram: Mat<f64>, rhs: &Mat<f64>, try_eigen: bool) -> Option<Self> {
        let lower_finite =
            (0..gram.ncols()).all(|c| (c..gram.nrows()).all(|r| gram[(r, c)].is_finite()));
        let rhs_finite =
            (0..rhs.ncols()).all(|c| (0..rhs.nrows()).all(|r| rhs[(r, c)].is_finite()));
        if !lower_finite || !rhs_finite {
            return None;
        }
        Some(Self {
            gram,
            rhs: rhs.clone(),
            try_eigen,
            cholesky_solves: 0,
            eigen: None,
            eigen_failed: false,
        })
    }

    /// Whether the eigensolver was tried in this epoch and did not converge.
    pub(crate) fn eigen_failed(&self) -> bool {
        self.eigen_failed
    }

    /// Whether the eigen path is built (the solves from now on use it).
    #[cfg(test)]
    pub(crate) fn uses_eigen(&self) -> bool {
        self.eigen.is_some()
    }

    /// Builds the eigen path if allowed and not built yet; whether it is available.
    fn ensure_eigen(&mut self) -> bool {
        if self.eigen.is_none() && self.try_eigen && !self.eigen_failed {
            match self.gram.self_adjoint_eigen(Side::Lower) {
                Ok(evd) => {
                    let u = evd.U().to_owned();
                    let s_diag = evd.S().column_vector();
                    let lam = (0..u.ncols()).map(|i| s_diag[i].max(0.0)).collect();
                    let proj = u.transpose() * &self.rhs;
                    self.eigen = Some((u, lam, proj));
                }
                Err(_) => self.eigen_failed = true,
            }
        }
        self.eigen.is_some()
    }

    /// `(G + μI)⁻¹ r`; `None` if `G + μI` is not numerically positive definite and the eigen
    /// path is not available (the caller raises `μ`).
    pub(crate) fn solve(&mut self, mu: f64) -> Option<Mat<f64>> {
        let cholesky_first =
            self.eigen.is_none() && self.cholesky_solves < CHOLESKY_SOLVES_BEFORE_EIGEN;
        if cholesky_first || !self.ensure_eigen() {
            if let Some(w) = self.cholesky_solve(mu) {
                return Some(w);
            }
            // Not positive definite at this μ: the eigen path (λ clamped at 0) still solves.
            if !self.ensure_eigen() {
                return None;
            }
        }
        Some(self.eigen_solve(mu))
    }

    /// `(G + μI)⁻¹ r` by a Cholesky factorisation of the lower triangle, counted.
    fn cholesky_solve(&mut self, mu: f64) -> Option<Mat<f64>> {
        self.cholesky_solves += 1;
        let g = &self.gram;
        let damped = Mat::from_fn(g.nrows(), g.ncols(), |r, c| match r.cmp(&c) {
            std::cmp::Ordering::Less => 0.0,
            std::cmp::Ordering::Equal => g[(r, c)] + mu,
            std::cmp::Ordering::Greater => g[(r, c)],
        });
        let llt = damped.llt(Side::Lower).ok()?;
        Some(llt.solve(&self.rhs))
    }

    /// `U (Uᵀr ⊘ (λ + μ))` (the eigen path must be built).
    fn eigen_solve(&self, mu: f64) -> Mat<f64> {
        let (u, lam, proj) = self.eigen.as_ref().expect("eigen path built");
        let scaled = Mat::from_fn(lam.len(), proj.ncols(), |i, c| proj[(i, c)] / (lam[i] + mu));
        u * &scaled
    }
}

/// The lower triangle of `A Aᵀ` (the strict upper triangle is left zero): half the flops of
/// the full product, and all that [`DampedSolver`] reads.
fn lower_gram(a: MatRef<'_, f64>) -> Mat<f64> {
    let mut out = Mat::zeros(a.nrows(), a.nrows());
    triangular::matmul(
        &mut out,
        BlockStructure::TriangularLower,
        Accum::Replace,
        a,
        BlockStructure::Rectangular,
        a.transpose(),
        BlockStructure::Rectangular,
        1.0,
        faer::get_global_parallelism(),
    );
    out
}

/// Trains `net` on `data` by Levenberg–Marquardt with early stopping on the validation MSE
/// (MATLAB `trainlm` semantics, see the module docs) and returns the network of the best
/// validation MSE with its [`TrainReport`]. Deterministic: no random choice is made here.
pub fn train_lm(
    net: Mlp,
    data: &PreparedData,
    hyper: &LmHyper,
    cfg: &LmConfig,
) -> Result<(Mlp, TrainReport)> {
    hyper.validate()?;
    let bad_mu_max = cfg.mu_max.is_nan() || cfg.mu_max <= 0.0;
    let bad_min_grad = cfg.min_grad.is_nan() || cfg.min_grad < 0.0;
    if cfg.max_fail == 0 || bad_mu_max || bad_min_grad {
        return Err(invalid(
            "LmConfig",
            format!("{cfg:?}"),
            "need max_fail ≥ 1, mu_max > 0, min_grad ≥ 0",
        ));
    }
    if net.n_in != data.n_in || net.n_out != data.n_out || net.output != data.output {
        return Err(NnError::Shape {
            what: "network input/output width vs data",
            expected: data.n_in * 1000 + data.n_out,
            got: net.n_in * 1000 + net.n_out,
        });
    }
    let dev = Device::Cpu;
    let xt = Tensor::from_vec(data.x_train.clone(), (data.n_train(), data.n_in), &dev)?;
    let xv = Tensor::from_vec(data.x_val.clone(), (data.n_val(), data.n_in), &dev)?;
    let a = data.target_map.0;
    let mut net = net;
    // The current network's forward pass, kept from the accepted trial of the last epoch so
    // that an epoch's Jacobian reuses it instead of running it again.
    let mut fwd = train_forward(&net, data, &xt)?;
    let mut perf = mse(&fwd.e);
    let initial_val_mse = mse(&residuals(&net, data, &xv, &data.t_val)?);
    let mut best = (net.clone(), initial_val_mse);
    let mut fails = 0;
    let mut mu = hyper.mu;
    let mut epochs = 0;
    let np = net.params.len();
    let mut try_eigen = true;
    let rows = data.n_train() * data.n_out;
    // The Jacobian and its scratch, reused by every epoch.
    let mut j = Mat::<f64>::zeros(rows, np);
    let mut g_scratch = Vec::new();
    let stop = loop {
        if epochs >= cfg.max_epochs {
            break StopReason::MaxEpochs;
        }
        // Scaled by `a` into loss units, like the residuals.
        net.jacobian_into(
            &data.x_train,
            &fwd.hid,
            &fwd.out,
            a,
            &mut g_scratch,
            j.as_mut(),
        );
        let ecol = Mat::from_fn(rows, 1, |r, _| fwd.e[r]);
        let g = j.transpose() * &ecol; // Jᵀe
        let gnorm = (0..np).map(|i| g[(i, 0)] * g[(i, 0)]).sum::<f64>().sqrt();
        if gnorm < cfg.min_grad {
            break StopReason::MinGrad;
        }
        // Smaller Gram matrix, and the damped solver for it.
        let primal = np <= rows;
        let gram = if primal {
            lower_gram(j.transpose())
        } else {
            lower_gram(j.as_ref())
        };
        let rhs = if primal { &g } else { &ecol };
        let Some(mut solver) = DampedSolver::new(gram, rhs, try_eigen) else {
            break StopReason::NonFinite;
        };
        let mut accepted = false;
        while mu <= cfg.mu_max {
            if let Some(w) = solver.solve(mu) {
                let step = if primal { w } else { j.transpose() * &w };
                let mut trial = net.clone();
                for (p, s) in trial.params.iter_mut().zip(0..np) {
                    *p -= step[(s, 0)];
                }
                if trial.params.iter().all(|p| p.is_finite()) {
                    let fwd2 = train_forward(&trial, data, &xt)?;
                    let perf2 = mse(&fwd2.e);
                    if perf2 < perf {
                        net = trial;
                        fwd = fwd2;
                        perf = perf2;
                        mu *= hyper.mu_dec;
                        accepted = true;
                        break;
                    }
                }
            }
            mu *= hyper.mu_inc;
        }
        try_eigen &= !solver.eigen_failed();
        if !accepted {
            break StopReason::MuMax;
        }
        epochs += 1;
        let vperf = mse(&residuals(&net, data, &xv, &data.t_val)?);
        if vperf < best.1 {
            best = (net.clone(), vperf);
            fails = 0;
        } else if vperf > best.1 {
            fails += 1;
            if fails >= cfg.max_fail {
                break StopReason::ValidationStop;
            }
        }
    };
    let best_val_error = match data.output {
        OutputKind::Softmax => Some(class_error(&best.0, &xv, &data.t_val)?),
        OutputKind::Linear => None,
    };
    let report = TrainReport {
        initial_val_mse,
        best_val_mse: best.1,
        best_val_error,
        final_train_mse: perf,
        epochs,
        stop,
    };
    Ok((best.0, report))
}

/// Which E3 task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NnTask {
    /// Boston housing regression, score `20 − validation MSE`.
    Boston,
    /// Breast cancer (original Wisconsin) classification, score `1 − validation error`.
    Cancer,
}

/// An E3 NN-tuning task as a maximised [`Objective`] on the 4-D box of spec ch. 6 §7
/// (see the module docs).
#[derive(Debug, Clone)]
pub struct NnTuning {
    task: NnTask,
    name: String,
    data: PreparedData,
    init_seed: u64,
    lm: LmConfig,
}

/// The box of the four hyperparameters: hidden units, `μ`, `μ_dec`, `μ_inc`.
pub const NN_BOUNDS: [(f64, f64); 4] = [(1.0, 100.0), (1e-6, 100.0), (0.01, 1.0), (1.01, 20.0)];

/// Seed of the fixed cancer split.
pub const CANCER_SPLIT_SEED: u64 = 6_003;

impl NnTuning {
    /// Boston housing with interleaved 80/10/10 split and weight-init seed `init_seed`.
    pub fn boston(init_seed: u64) -> Result<Self> {
        let d = datasets::boston_housing()?;
        let split = Split::interleaved(d.n_rows(), 8, 1, 1)?;
        Self::from_parts(NnTask::Boston, &d, OutputKind::Linear, &split, init_seed)
    }

    /// Original Wisconsin breast cancer with a fixed seeded 70/20/10 split
    /// ([`CANCER_SPLIT_SEED`]) and weight-init seed `init_seed`.
    pub fn cancer(init_seed: u64) -> Result<Self> {
        let d = datasets::breast_cancer_wisconsin()?;
        let split = Split::random(d.n_rows(), 0.7, 0.2, CANCER_SPLIT_SEED)?;
        Self::from_parts(NnTask::Cancer, &d, OutputKind::Softmax, &split, init_seed)
    }

    fn from_parts(
        task: NnTask,
        d: &Dataset,
        output: OutputKind,
        split: &Split,
        init_seed: u64,
    ) -> Result<Self> {
        Ok(Self {
            task,
            name: match task {
                NnTask::Boston => "nn-boston".into(),
                NnTask::Cancer => "nn-cancer".into(),
            },
            data: PreparedData::new(d, output, split)?,
            init_seed,
            lm: LmConfig::default(),
        })
    }

    /// Replaces the training settings (e.g. a smaller epoch cap for a quick run).
    pub fn with_lm_config(mut self, lm: LmConfig) -> Self {
        self.lm = lm;
        self
    }

    /// The task.
    pub fn task(&self) -> NnTask {
        self.task
    }

    /// The prepared data.
    pub fn data(&self) -> &PreparedData {
        &self.data
    }

    /// The upper bound of the score EST uses as its target (spec §2.4): 20 (Boston), 1 (cancer).
    pub fn score_upper_bound(&self) -> f64 {
        match self.task {
            NnTask::Boston => 20.0,
            NnTask::Cancer => 1.0,
        }
    }

    /// Maps a point of [`NN_BOUNDS`] to the hyperparameters (hidden units floored, clamped to
    /// `[1, 100]`).
    pub fn hyper_of(x: &[f64]) -> LmHyper {
        LmHyper {
            hidden: (x[0].floor() as usize).clamp(1, 100),
            mu: x[1],
            mu_dec: x[2],
            mu_inc: x[3],
        }
    }

    /// Trains the network for the hyperparameters `x` and returns the training report.
    pub fn train(&self, x: &[f64]) -> Result<TrainReport> {
        let hyper = Self::hyper_of(x);
        let net = Mlp::nguyen_widrow(
            self.data.n_in,
            hyper.hidden,
            self.data.n_out,
            self.data.output,
            self.init_seed,
        )?;
        Ok(train_lm(net, &self.data, &hyper, &self.lm)?.1)
    }

    /// The score of a training report: `20 − best validation MSE` or `1 − validation error`.
    pub fn score_of(&self, r: &TrainReport) -> f64 {
        match self.task {
            NnTask::Boston => 20.0 - r.best_val_mse,
            NnTask::Cancer => 1.0 - r.best_val_error.unwrap_or(1.0),
        }
    }
}

impl Objective for NnTuning {
    fn name(&self) -> &str {
        &self.name
    }

    fn dim(&self) -> usize {
        4
    }

    fn bounds(&self) -> Vec<(f64, f64)> {
        NN_BOUNDS.to_vec()
    }

    /// Trains the network (deterministic for a fixed `init_seed`) and returns its score.
    fn eval(&self, x: &[f64]) -> std::result::Result<f64, EvalError> {
        check_input(self, x)?;
        let r = self.train(x).map_err(|e| EvalError::Failed {
            name: self.name.clone(),
            reason: e.to_string(),
        })?;
        Ok(self.score_of(&r))
    }
}

#[cfg(test)]
mod tests;
