"""Baselines for the finger's inverse kinematics: MLPs (torch) and an RBF interpolator (scipy).

Both learn the one-way map r -> theta from exactly the training tuples the
PSOM gets (they ignore the grid order: that is the point of the comparison,
sec. 3.1 "Information from Topology").  Inputs and outputs are normalised to
zero mean and unit variance per component with the training set's statistics.

MLPs: tanh hidden layers and a linear output layer, as in the paper; float64;
full-batch L-BFGS with a strong-Wolfe line search until its gradient or
change tolerance stops it (or ``max_iter`` iterations); the best training
loss of several fixed seeds is kept.  The training loss reported is the mean
squared error of the normalised outputs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["MLP_ARCHITECTURES", "Normaliser", "merge_duplicates", "MLPBaseline", "RBFBaseline", "fit_mlp", "fit_mlps",
           "fit_rbf"]

#: name -> hidden layer sizes (the paper's 3-50-3 and 3-100-3, and one with two hidden layers).
MLP_ARCHITECTURES = {
    "mlp-3-50-3": (50,),
    "mlp-3-100-3": (100,),
    "mlp-3-30-30-3": (30, 30),
}

#: torch's intra-op threads for training and recall: one, since these nets are
#: tiny and extra threads only spin on a shared machine (the brief allows 2 at most).
TORCH_THREADS = 1


def merge_duplicates(X, Y, decimals=6):
    """Average the targets ``Y`` of coincident inputs ``X`` (rounded to ``decimals``).

    The singular fully adducted pose maps several gyration angles to one
    fingertip position, so an n x n x n training set holds n identical
    inputs with different targets there.

    Returns
    -------
    X_unique : (U, k), Y_mean : (U, l), floor : float
        ``floor`` is the least mean squared error any function of ``X`` can
        reach on (X, Y) (the spread of Y within the coincident groups).
    """
    X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
    _, first, inverse = np.unique(np.round(X, decimals), axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse)
    Ym = np.zeros((len(first), Y.shape[1]))
    np.add.at(Ym, inverse, Y)
    Ym /= counts[:, None]
    floor = float(np.mean((Y - Ym[inverse]) ** 2))
    return X[first], Ym, floor


@dataclass
class Normaliser:
    """Per-component z-scores from a training set."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, X):
        X = np.asarray(X, dtype=float)
        std = X.std(axis=0)
        return cls(X.mean(axis=0), np.where(std > 0, std, 1.0))

    def apply(self, X):
        return (np.asarray(X, dtype=float) - self.mean) / self.std

    def invert(self, Z):
        return np.asarray(Z, dtype=float) * self.std + self.mean


@dataclass
class MLPBaseline:
    """A trained MLP ``r -> theta``; ``predict(r)`` gives joint angles in degrees."""

    name: str
    model: object
    x_norm: Normaliser
    y_norm: Normaliser
    info: dict = field(default_factory=dict)

    def predict(self, r):
        import torch

        if torch.get_num_threads() > TORCH_THREADS:  # as in training (the model may come from a worker)
            torch.set_num_threads(TORCH_THREADS)
        with torch.no_grad():
            z = self.model(torch.from_numpy(self.x_norm.apply(r)))
        return self.y_norm.invert(z.numpy())


def _mlp(hidden, seed):
    import torch

    with torch.random.fork_rng(devices=[]):  # seeded initial weights; the caller's global torch RNG kept
        torch.manual_seed(seed)
        layers, width = [], 3
        for h in hidden:
            layers += [torch.nn.Linear(width, h), torch.nn.Tanh()]
            width = h
        layers.append(torch.nn.Linear(width, 3))
        return torch.nn.Sequential(*layers).double()


def fit_mlp(name, r, theta, seeds=(0, 1, 2), max_iter=5000, hidden=None):
    """Train the MLP ``name`` (a key of :data:`MLP_ARCHITECTURES`) on ``r -> theta``.

    Parameters
    ----------
    r : (N, 3) fingertip positions, mm
    theta : (N, 3) joint angles, deg
    seeds : the fixed seeds tried; the lowest training loss wins
    max_iter : L-BFGS iteration cap per seed
    hidden : tuple of int, optional
        The hidden layer sizes (default ``MLP_ARCHITECTURES[name]``).

    Returns
    -------
    MLPBaseline with ``info``: ``training_loss`` (normalised MSE of the kept
    seed), ``training_rms_deg``, ``seed``, ``iterations``, ``seed_losses``,
    ``train_seconds``.
    """
    import torch

    if torch.get_num_threads() > TORCH_THREADS:
        torch.set_num_threads(TORCH_THREADS)
    hidden = MLP_ARCHITECTURES[name] if hidden is None else tuple(hidden)
    xn, yn = Normaliser.fit(r), Normaliser.fit(theta)
    X = torch.from_numpy(xn.apply(r))
    Y = torch.from_numpy(yn.apply(theta))
    t0 = time.perf_counter()
    best = None
    losses = []
    for seed in seeds:
        model = _mlp(hidden, seed)
        opt = torch.optim.LBFGS(model.parameters(), lr=1.0, max_iter=max_iter, max_eval=int(max_iter * 1.25),
                                tolerance_grad=1e-9, tolerance_change=1e-12, history_size=10,
                                line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            loss = torch.mean((model(X) - Y) ** 2)
            loss.backward()
            return loss

        opt.step(closure)
        with torch.no_grad():
            loss = float(torch.mean((model(X) - Y) ** 2))
        n_iter = int(opt.state[opt._params[0]].get("n_iter", 0))
        losses.append(loss)
        if best is None or loss < best[0]:
            best = (loss, seed, model, n_iter)
    loss, seed, model, n_iter = best
    out = MLPBaseline(name, model, xn, yn)
    resid = out.predict(r) - theta
    out.info = {
        "training_loss": loss,
        "training_loss_floor": merge_duplicates(xn.apply(r), yn.apply(theta))[2],
        "training_rms_deg": float(np.sqrt(np.mean(resid ** 2))),
        "seed": seed,
        "iterations": n_iter,
        "converged": bool(n_iter < max_iter),
        "seed_losses": losses,
        "train_seconds": time.perf_counter() - t0,
    }
    return out


def _fit_mlp_job(job):
    """:func:`fit_mlp` of one (name, hidden, r, theta, seeds, max_iter) job (a worker process's task)."""
    name, hidden, r, theta, seeds, max_iter = job
    return fit_mlp(name, r, theta, seeds=seeds, max_iter=max_iter, hidden=hidden)


def fit_mlps(jobs, seeds=(0, 1, 2), max_iter=5000, workers=None, done=None):
    """Train several MLPs, in parallel worker processes.

    Parameters
    ----------
    jobs : list of (name, r, theta) -- as :func:`fit_mlp` takes them
    seeds, max_iter : as :func:`fit_mlp`, for every job
    workers : int, optional
        Processes (default: the CPU count, at most 2, the machine this
        project targets); 1 trains in this process.  Every fit runs on one
        torch thread from fixed seeds, so the models do not depend on it.
    done : callable, optional
        Called with each trained :class:`MLPBaseline` as it finishes.

    The architectures are looked up here (``MLP_ARCHITECTURES`` as it is in
    this process) and the data travel with each job, so the workers need
    nothing but this module.  Returns the models in the order of ``jobs``.
    """
    import os

    tasks = [(name, MLP_ARCHITECTURES[name], np.asarray(r, float), np.asarray(theta, float), seeds, max_iter)
             for name, r, theta in jobs]
    workers = min(2, os.cpu_count() or 1) if workers is None else int(workers)
    out = [None] * len(tasks)
    if workers <= 1 or len(tasks) <= 1:
        for i, t in enumerate(tasks):
            out[i] = _fit_mlp_job(t)
            if done is not None:
                done(out[i])
        return out
    import concurrent.futures as cf
    import multiprocessing as mp

    # fork where there is one: spawn would re-run a calling script that lacks the __main__ guard; a forked
    # worker only trains on one torch thread (torch resets its pools in a forked child, as its DataLoader relies on)
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    with cf.ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=mp.get_context(method)) as pool:
        futures = {pool.submit(_fit_mlp_job, t): i for i, t in enumerate(tasks)}
        for f in cf.as_completed(futures):
            out[futures[f]] = f.result()
            if done is not None:
                done(out[futures[f]])
    return out


@dataclass
class RBFBaseline:
    """scipy's RBFInterpolator ``r -> theta`` on normalised data."""

    name: str
    interp: object
    x_norm: Normaliser
    y_norm: Normaliser
    info: dict = field(default_factory=dict)

    def predict(self, r):
        return self.y_norm.invert(self.interp(self.x_norm.apply(r)))


def fit_rbf(r, theta, kernel="thin_plate_spline"):
    """scipy.interpolate.RBFInterpolator (exact interpolation, degree-1 polynomial tail).

    Coincident inputs are merged first, their targets averaged (:func:`merge_duplicates`).
    """
    from scipy.interpolate import RBFInterpolator

    t0 = time.perf_counter()
    xn, yn = Normaliser.fit(r), Normaliser.fit(theta)
    # coincident inputs (the singular pose) would make the system singular
    Xu, Yu, floor = merge_duplicates(xn.apply(r), yn.apply(theta))
    interp = RBFInterpolator(Xu, Yu, kernel=kernel)
    out = RBFBaseline("rbf", interp, xn, yn)
    resid = out.predict(r) - theta
    out.info = {
        "kernel": kernel,
        "training_loss": float(np.mean((resid / yn.std) ** 2)),
        "training_loss_floor": floor,
        "merged_duplicates": int(len(r) - len(Xu)),
        "training_rms_deg": float(np.sqrt(np.mean(resid ** 2))),
        "train_seconds": time.perf_counter() - t0,
    }
    return out
