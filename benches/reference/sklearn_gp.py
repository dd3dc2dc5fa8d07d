"""scikit-learn reference timings for the gp-core benches (benches/benches/gp.rs), same sizes,
same data, same kernel and bounds, run on the same machine so the two sets of numbers can be
compared directly (docs/performance-gp.md). Not part of the test suite.

    pip install scikit-learn && python3 benches/reference/sklearn_gp.py [--quick]

Data: our benches draw points from a seeded ChaCha stream; the distribution (uniform on the unit
cube) and the target function sum_j sin(3 x_j + j) are the same here, the points themselves are not.
"""
import sys
import time

import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel


def targets(x):
    return np.sin(3.0 * x + np.arange(x.shape[1])).sum(axis=1)


def best_of(reps, f):
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best


def main():
    quick = "--quick" in sys.argv
    rng = np.random.default_rng(7)
    print(f"scikit-learn {sklearn.__version__}, numpy {np.__version__}")
    d, m = 10, 10_000
    cand = rng.random((m, d))
    for n in [1000, 2000] if quick else [1000, 2000, 4000]:
        x = rng.random((n, d))
        y = targets(x)
        kernel = ConstantKernel(1.0, "fixed") * RBF([0.5] * d, "fixed") + WhiteKernel(1e-2, "fixed")

        def run():
            gp = GaussianProcessRegressor(kernel, optimizer=None, alpha=0.0).fit(x, y)
            gp.predict(cand, return_std=True)

        print(f"fit+predict m=10000 d=10 n={n}: {best_of(3, run):.3f} s")
    d = 6
    for n in [200, 500]:
        x = rng.random((n, d))
        y = targets(x)
        kernel = ConstantKernel(1.0, (1e-4, 1e4)) * RBF([0.5] * d, (1e-3, 1e2)) + WhiteKernel(
            1e-2, (1e-6, 10.0)
        )

        def run():
            GaussianProcessRegressor(kernel, n_restarts_optimizer=5, alpha=0.0, random_state=0).fit(x, y)

        print(f"ML-II d=6 5 restarts n={n}: {best_of(1 if quick else 3, run):.3f} s")


if __name__ == "__main__":
    main()
