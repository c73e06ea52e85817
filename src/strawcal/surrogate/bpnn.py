"""The PSO-BP network of the paper's section 4: a small MLP whose weights and biases are
first searched by PSO and then refined by Levenberg-Marquardt with early stopping.

- inputs min-max normalised to [0, 1] on the data's ranges (Table 12), output in degrees
  (standardised internally for the optimisation and mapped back; predictions are degrees);
- layers 3-7-1 by default, ReLU hidden layer, dropout 0.2 (active only in the optional
  ``adam`` trainer: trainlm, like MATLAB's, is deterministic), L2 penalty 1e-3;
- PSO over all weights and biases (50 particles, 100 iterations, the paper's schedule,
  |v| <= 0.2 in the [-1, 1] weight box), fitness = penalised training MSE;
- trainlm: Levenberg-Marquardt on the residuals with the L2 term as extra residuals,
  mu adapted x10 / /10, stopping after 6 validation failures (MATLAB's max_fail).
Everything is torch on the CPU, in double precision, seeded.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import InputError
from .pso import PSOSettings, pso_minimize


@dataclass(frozen=True)
class BPSettings:
    hidden: tuple[int, ...] = (7,)
    dropout: float = 0.2
    l2: float = 1e-3
    pso: PSOSettings = PSOSettings()
    weight_bound: float = 1.0
    trainer: str = "lm"           # "lm" (trainlm) or "adam"
    max_epochs: int = 200
    max_fail: int = 6
    mu0: float = 1e-3


class Net:
    """A functional MLP over a flat parameter vector (so PSO can evaluate many at once)."""

    def __init__(self, n_in: int, hidden: tuple[int, ...]):
        self.sizes = [n_in, *hidden, 1]
        self.shapes = []
        for a, b in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            self.shapes += [(b, a), (b,)]
        self.n_params = int(sum(np.prod(s) for s in self.shapes))

    def unpack(self, theta: torch.Tensor) -> list[torch.Tensor]:
        """theta (..., n_params) -> list of weight/bias tensors with leading batch dims."""
        out, i = [], 0
        for s in self.shapes:
            n = int(np.prod(s))
            out.append(theta[..., i:i + n].reshape(*theta.shape[:-1], *s))
            i += n
        return out

    def forward(self, theta: torch.Tensor, x: torch.Tensor, dropout: float = 0.0,
                generator: torch.Generator | None = None) -> torch.Tensor:
        """Outputs (batch..., n_samples) for inputs x (n_samples, n_in)."""
        parts = self.unpack(theta)
        h = x
        n_layers = len(parts) // 2
        for k in range(n_layers):
            W, b = parts[2 * k], parts[2 * k + 1]
            h = torch.einsum("...oi,...ni->...no", W, h) + b.unsqueeze(-2)
            if k < n_layers - 1:
                h = torch.relu(h)
                if dropout > 0:
                    keep = (torch.rand(h.shape, generator=generator, dtype=h.dtype) >= dropout)
                    h = h * keep / (1 - dropout)
        return h[..., 0]


@dataclass
class TrainedBP:
    """A trained network plus everything needed to predict in natural units."""

    names: list[str]
    x_min: np.ndarray
    x_max: np.ndarray
    y_mean: float
    y_std: float
    hidden: tuple[int, ...]
    theta: np.ndarray
    pso_history: np.ndarray = field(default_factory=lambda: np.zeros(0))
    epoch_mse: dict[str, list[float]] = field(default_factory=dict)
    best_epoch: int = 0

    @property
    def net(self) -> Net:
        return Net(len(self.names), tuple(self.hidden))

    def normalise(self, x: np.ndarray) -> np.ndarray:
        return (np.atleast_2d(x) - self.x_min) / (self.x_max - self.x_min)

    def predict(self, x_natural: np.ndarray) -> np.ndarray:
        """Angles (deg) at natural-unit points (n, k)."""
        xn = torch.as_tensor(self.normalise(np.asarray(x_natural, float)), dtype=torch.float64)
        with torch.no_grad():
            out = self.net.forward(torch.as_tensor(self.theta), xn)
        return out.numpy() * self.y_std + self.y_mean

    def save(self, path: Path) -> None:
        """One file: tensors and metadata (loadable with ``load_bp``)."""
        torch.save({"format": "strawcal-pso-bp-1", "names": self.names,
                    "x_min": torch.as_tensor(self.x_min), "x_max": torch.as_tensor(self.x_max),
                    "y_mean": self.y_mean, "y_std": self.y_std, "hidden": list(self.hidden),
                    "theta": torch.as_tensor(self.theta)}, path)


def load_bp(path: str | Path) -> TrainedBP:
    """A network saved by ``TrainedBP.save`` (the pso-bp stage's model.pt)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"model file {str(p)!r} does not exist; give the model.pt of `strawcal pso-bp`")
    try:
        d = torch.load(p, weights_only=True)
    except Exception as exc:  # torch raises many kinds for a file that is not its format
        raise InputError(f"{str(p)!r} is not a strawcal PSO-BP model file ({type(exc).__name__}); give "
                         "the model.pt of `strawcal pso-bp`") from None
    if not isinstance(d, dict) or d.get("format") != "strawcal-pso-bp-1":
        raise InputError(f"{str(p)!r} is not a strawcal PSO-BP model file")
    try:
        return TrainedBP(list(d["names"]), d["x_min"].numpy(), d["x_max"].numpy(), float(d["y_mean"]),
                         float(d["y_std"]), tuple(d["hidden"]), d["theta"].numpy())
    except (KeyError, AttributeError, TypeError, ValueError) as exc:
        raise InputError(f"{str(p)!r} is a damaged PSO-BP model file (lacks {exc}); retrain it with "
                         "`strawcal pso-bp`") from None


def predict_points(model: TrainedBP, *, assignments: list[str] = (),
                   csv_path: str | Path | None = None) -> list[tuple[dict[str, float], float, bool]]:
    """Predictions for NAME=VALUE assignments (one point) or the rows of a CSV (one column per
    model input, by name or code): (point, angle, outside the training range) per point."""
    import pandas as pd

    from ..config import parse_value
    from ..space import ParameterSpace
    from ..tables import read_table

    code_of = ParameterSpace.code_of_key()
    if csv_path and assignments:
        raise InputError("give either NAME=VALUE points or --csv, not both")
    if csv_path:
        df = read_table(csv_path, f"--csv {csv_path}")
        both = [n for n in model.names if n in df.columns and code_of.get(n) in df.columns]
        if both:
            raise InputError(f"{csv_path}: {both[0]} is given twice, as {code_of[both[0]]} and by "
                             "its name; keep one of the two columns")
        df = df.rename(columns={code_of[n]: n for n in model.names if code_of.get(n) in df.columns})
        missing = [n for n in model.names if n not in df.columns]
        if missing:
            raise InputError(f"{csv_path}: missing column(s) {', '.join(missing)} (the model's inputs)")
        extra = [c for c in df.columns if c not in model.names]
        if extra:
            raise InputError(f"{csv_path}: column(s) {', '.join(map(str, extra))} are not inputs of this "
                             f"model ({', '.join(model.names)}); remove them")
        if len(df) == 0:
            raise InputError(f"{csv_path}: no rows to predict")
        values = df[model.names].apply(pd.to_numeric, errors="coerce")
        if values.isna().any().any() or not np.isfinite(values.to_numpy(float)).all():
            line = int(np.flatnonzero(~np.isfinite(values.to_numpy(float)).all(axis=1))[0]) + 2
            raise InputError(f"{csv_path}: line {line} holds a value that is not a finite number")
        X = values.to_numpy(float)
    else:
        vals: dict[str, Any] = {}
        for item in assignments:
            if "=" not in item:
                raise InputError(f"{item!r} must look like NAME=VALUE, e.g. G=0.05")
            k, v = item.split("=", 1)
            name = next((n for n in model.names if k.strip() in (n, code_of.get(n))), None)
            if name is None:
                raise InputError(f"{k!r} is not an input of this model; its inputs are "
                                 + ", ".join(f"{code_of.get(n, n)}={n}" for n in model.names))
            if name in vals:
                raise InputError(f"{item!r}: {name} is already given ({vals[name]!r}); give each "
                                 "input once")
            vals[name] = parse_value(v)
        missing = [n for n in model.names if n not in vals]
        if missing:
            raise InputError(f"give a value for {', '.join(missing)} (the model's inputs)")
        bad = [n for n, v in vals.items() if isinstance(v, bool) or not isinstance(v, int | float)
               or not np.isfinite(v)]
        if bad:
            raise InputError(f"{', '.join(f'{n}={vals[n]!r}' for n in bad)}: every input must be a finite number")
        X = np.array([[float(vals[n]) for n in model.names]])
    y = model.predict(X)
    return [(dict(zip(model.names, map(float, row), strict=True)), float(a),
             bool(((row < model.x_min) | (row > model.x_max)).any())) for row, a in zip(X, y, strict=True)]


def _mse(a, b) -> float:
    return float(np.mean((np.asarray(a) - np.asarray(b)) ** 2))


def train_pso_bp(x: np.ndarray, y: np.ndarray, names: list[str], split: dict[str, np.ndarray],
                 settings: BPSettings = BPSettings(), seed: int = 0,
                 x_range: tuple[np.ndarray, np.ndarray] | None = None) -> TrainedBP:
    """Train on split['train'], early-stop on split['validation'] (indices into x, y)."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    x_min, x_max = x_range if x_range is not None else (x.min(axis=0), x.max(axis=0))
    if np.any(x_max <= x_min):
        raise InputError("an input does not vary in the data; it cannot be normalised")
    tr, va = split["train"], split["validation"]
    y_mean, y_std = float(y[tr].mean()), float(y[tr].std() or 1.0)
    model = TrainedBP(list(names), np.asarray(x_min, float), np.asarray(x_max, float), y_mean,
                      y_std, tuple(settings.hidden), np.zeros(0))
    net = model.net
    X = torch.as_tensor(model.normalise(x), dtype=torch.float64)
    Y = torch.as_tensor((y - y_mean) / y_std, dtype=torch.float64)
    lam = settings.l2

    def fitness(thetas: np.ndarray) -> np.ndarray:
        th = torch.as_tensor(thetas, dtype=torch.float64)
        with torch.no_grad():
            pred = net.forward(th, X[tr])
            return ((pred - Y[tr]) ** 2).mean(-1).numpy() + lam * (thetas**2).sum(-1)

    b = settings.weight_bound
    pso = pso_minimize(fitness, -b * np.ones(net.n_params), b * np.ones(net.n_params),
                       settings.pso, rng=seed)
    theta = torch.as_tensor(pso.x, dtype=torch.float64)

    def unscaled_mse(th, idx):
        with torch.no_grad():
            p = net.forward(th, X[idx]).numpy() * y_std + y_mean
        return _mse(p, y[idx])

    test = split.get("test", np.array([], int))
    history = {"train": [], "validation": [], "test": []}

    def record(th):
        history["train"].append(unscaled_mse(th, tr))
        history["validation"].append(unscaled_mse(th, va) if len(va) else float("nan"))
        history["test"].append(unscaled_mse(th, test) if len(test) else float("nan"))

    record(theta)
    best_theta, best_val, fails, best_epoch = theta.clone(), history["validation"][0], 0, 0
    if settings.trainer == "lm":
        mu = settings.mu0
        sq = np.sqrt(lam)

        def residuals(th):
            return torch.cat([net.forward(th, X[tr]) - Y[tr], sq * th])

        for epoch in range(1, settings.max_epochs + 1):
            r = residuals(theta)
            J = torch.autograd.functional.jacobian(residuals, theta, vectorize=True)
            JtJ, Jtr = J.T @ J, J.T @ r
            cost = float(r @ r)
            improved = False
            for _ in range(12):
                step = torch.linalg.solve(JtJ + mu * torch.eye(len(theta), dtype=theta.dtype), -Jtr)
                cand = theta + step
                rc = residuals(cand)
                if float(rc @ rc) < cost:
                    theta, mu, improved = cand, max(mu / 10, 1e-12), True
                    break
                mu *= 10
            record(theta)
            val = history["validation"][-1]
            if len(va) and val < best_val - 1e-12:
                best_theta, best_val, fails, best_epoch = theta.clone(), val, 0, epoch
            elif len(va):
                fails += 1
            if not improved or fails >= settings.max_fail or mu > 1e10:
                break
        if not len(va):
            best_theta, best_epoch = theta, len(history["train"]) - 1
    else:  # adam with dropout, the regularisation the paper lists
        theta = theta.clone().requires_grad_(True)
        opt = torch.optim.Adam([theta], lr=1e-2)
        for epoch in range(1, settings.max_epochs + 1):
            opt.zero_grad()
            pred = net.forward(theta, X[tr], settings.dropout, gen)
            loss = ((pred - Y[tr]) ** 2).mean() + lam * (theta**2).sum()
            loss.backward()
            opt.step()
            record(theta.detach())
            val = history["validation"][-1]
            if val < best_val - 1e-12:
                best_theta, best_val, fails, best_epoch = theta.detach().clone(), val, 0, epoch
            else:
                fails += 1
            if fails >= settings.max_fail * 5:
                break
    model.theta = best_theta.detach().numpy().copy()
    model.pso_history = pso.history
    model.epoch_mse = history
    model.best_epoch = best_epoch
    return model


def settings_json(s: BPSettings) -> dict:
    return json.loads(json.dumps(asdict(s)))
