"""Linear-model ANOVA in Design-Expert's layout, on top of statsmodels.

``pb_anova`` fits the main-effects model of a two-level screening design; ``fit_rsm``
fits the full quadratic of a response-surface design in coded units and reports Type III
sums of squares, lack of fit against pure error, R2, adjusted and predicted R2 (PRESS),
C.V. % and Design-Expert's adequate precision, and the equation in coded and natural units.
All functions take arrays/DataFrames and return frozen dataclasses; nothing prints.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import statsmodels.api as sm
from scipy import stats

from ..errors import AnalysisError
from ..space import ParameterSpace

ANOVA_COLUMNS = ["source", "sum_sq", "df", "mean_sq", "F", "p"]


def _check_xy(X: pd.DataFrame, y: np.ndarray, n_params: int, what: str) -> None:
    if len(y) != len(X):
        raise AnalysisError(f"{what}: {len(X)} design rows but {len(y)} responses")
    if not np.all(np.isfinite(y)):
        raise AnalysisError(f"{what}: responses contain NaN or inf; drop failed runs first")
    if len(y) <= n_params:
        raise AnalysisError(f"{what}: {len(y)} runs are too few for a model with {n_params} "
                            f"coefficients; at least {n_params + 1} are needed (more for a residual)")
    if np.ptp(y) == 0:
        raise AnalysisError(f"{what}: the response is constant ({y[0]:g}) so nothing can be fitted")


def pure_error(x: np.ndarray, y: np.ndarray, blocks: np.ndarray | None = None) -> tuple[float, int]:
    """Sum of squares and degrees of freedom of replicates (rows with equal x); with
    ``blocks``, of the residuals of a mean per point plus a block effect (so the blocks'
    differences are not counted as noise)."""
    keys = [" ".join(f"{v:.6f}" for v in r) for r in np.atleast_2d(np.asarray(x, float))]
    y = np.asarray(y, float)
    bc = block_columns(blocks)
    if bc.size:
        points = pd.get_dummies(pd.Series(keys)).to_numpy(float)
        X = np.hstack([points, bc])
        fit = sm.OLS(y, X).fit()
        df = len(y) - np.linalg.matrix_rank(X)
        return (float(fit.ssr), int(df)) if df > 0 else (0.0, 0)
    groups = pd.Series(y).groupby(pd.Series(keys))
    ss = float(groups.apply(lambda g: ((g - g.mean()) ** 2).sum()).sum())
    return ss, int((groups.size() - 1).sum())


def block_columns(blocks: np.ndarray | None) -> np.ndarray:
    """Sum-to-zero (effect) coding of block labels: n x (B-1) columns; the intercept then is
    the mean over blocks, and a prediction with the block columns at 0 is the block average.

    >>> block_columns(np.array([0, 0, 1, 1, 2, 2])).tolist()
    [[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0], [-1.0, -1.0], [-1.0, -1.0]]
    """
    if blocks is None:
        return np.zeros((0, 0))
    labels = np.asarray(blocks)
    levels = list(dict.fromkeys(labels.tolist()))
    if len(levels) < 2:
        return np.zeros((len(labels), 0))
    cols = np.zeros((len(labels), len(levels) - 1))
    for j, lv in enumerate(levels[:-1]):
        cols[labels == lv, j] = 1.0
    cols[labels == levels[-1], :] = -1.0
    return cols


def _anova_row(source, ss, df, mse_resid, df_resid):
    ms = ss / df if df else math.nan
    f = ms / mse_resid if mse_resid > 0 and df else math.nan
    p = float(stats.f.sf(f, df, df_resid)) if math.isfinite(f) else math.nan
    return {"source": source, "sum_sq": ss, "df": df, "mean_sq": ms, "F": f, "p": p}


@dataclass(frozen=True)
class ScreeningResult:
    """Main-effects ANOVA of a two-level screening design (paper Table 7)."""

    anova: pd.DataFrame
    effects: pd.Series          # high-minus-low effect of each factor (2 x coded coefficient)
    coefficients: pd.Series     # coded regression coefficients (intercept included)
    ranking: list[str]          # factors by decreasing |effect|
    significant: list[str]      # factors with p < alpha, in ranking order
    alpha: float
    r2: float
    adj_r2: float


def pb_anova(coded: pd.DataFrame, y: np.ndarray, alpha: float = 0.1, *,
             blocks: np.ndarray | None = None) -> ScreeningResult:
    """ANOVA of a main-effects model y = b0 + sum b_i x_i on coded -1/+1 columns.

    Centre points (rows with every level 0) add a curvature term (an indicator of the centre,
    as Design-Expert does); ``blocks`` (one label per row: the replicate whose seeds a row
    shares) add a block term in effect coding. Rows with equal levels give pure error.
    """
    y = np.asarray(y, float)
    names = list(coded.columns)
    _check_xy(coded, y, len(names) + 1, "screening ANOVA")
    xc = coded.astype(float).to_numpy()
    centre = np.all(np.abs(xc) < 1e-9, axis=1)
    extra, extra_names = [], []
    if centre.any() and not centre.all():
        extra.append(centre.astype(float)[:, None])
        extra_names.append(["Curvature"])
    bc = block_columns(blocks)
    if bc.size:
        extra.append(bc)
        extra_names.append([f"Block{j + 1}" for j in range(bc.shape[1])])
    X = sm.add_constant(np.hstack([xc, *extra]) if extra else xc, has_constant="add")
    if np.linalg.matrix_rank(X) < X.shape[1]:
        raise AnalysisError("the screening design is singular: some factor columns are constant "
                            "or copies of each other")
    model = sm.OLS(y, X).fit()
    df_resid = model.df_resid
    if df_resid < 1:
        raise AnalysisError("no residual degrees of freedom: add runs or drop factors")
    mse = model.mse_resid
    k = len(names)

    def drop_ss(cols):
        return sm.OLS(y, np.delete(X, cols, axis=1)).fit().ssr - model.ssr

    # Type III (partial) sums of squares: drop one column (or a term's columns) at a time.
    factor_cols = list(range(1, k + 1))
    rows = [_anova_row("Model", model.ess if not extra else drop_ss(factor_cols), k, mse, df_resid)]
    for j, name in enumerate(names):
        rows.append(_anova_row(name, drop_ss([j + 1]), 1, mse, df_resid))
    col = k + 1
    for term in extra_names:
        cols = list(range(col, col + len(term)))
        rows.append(_anova_row("Curvature" if term == ["Curvature"] else "Block", drop_ss(cols),
                               len(cols), mse, df_resid))
        col += len(term)
    rows.append({"source": "Residual", "sum_sq": model.ssr, "df": df_resid, "mean_sq": mse,
                 "F": math.nan, "p": math.nan})
    pure_ss, pure_df = pure_error(xc, y, blocks)
    if pure_df > 0 and df_resid - pure_df > 0:
        lof_ss, lof_df = model.ssr - pure_ss, int(df_resid - pure_df)
        f = (lof_ss / lof_df) / (pure_ss / pure_df) if pure_ss > 0 else math.inf
        rows.append({"source": "Lack of Fit", "sum_sq": lof_ss, "df": lof_df, "mean_sq": lof_ss / lof_df,
                     "F": f, "p": float(stats.f.sf(f, lof_df, pure_df)) if math.isfinite(f) else 0.0})
        rows.append({"source": "Pure Error", "sum_sq": pure_ss, "df": pure_df,
                     "mean_sq": pure_ss / pure_df, "F": math.nan, "p": math.nan})
    rows.append({"source": "Total", "sum_sq": model.centered_tss, "df": len(y) - 1,
                 "mean_sq": math.nan, "F": math.nan, "p": math.nan})
    anova = pd.DataFrame(rows, columns=ANOVA_COLUMNS)
    coefs = pd.Series(model.params[: k + 1], index=["Intercept", *names])
    effects = 2.0 * coefs[names]
    ranking = list(effects.abs().sort_values(ascending=False).index)
    pvals = anova.set_index("source")["p"]
    significant = [n for n in ranking if pvals[n] < alpha]
    return ScreeningResult(anova, effects, coefs, ranking, significant, alpha,
                           float(model.rsquared), float(model.rsquared_adj))


def quadratic_terms(names: list[str]) -> list[str]:
    """Term labels of the full quadratic: linear, two-factor interactions, squares."""
    inter = [f"{a}{b}" for a, b in itertools.combinations(names, 2)]
    return [*names, *inter, *[f"{n}^2" for n in names]]


def quadratic_matrix(x: np.ndarray, names: list[str]) -> pd.DataFrame:
    """Model matrix (no intercept) of the full quadratic for points x (n x k)."""
    x = np.atleast_2d(np.asarray(x, float))
    cols = {n: x[:, i] for i, n in enumerate(names)}
    for (i, a), (j, b) in itertools.combinations(enumerate(names), 2):
        cols[f"{a}{b}"] = x[:, i] * x[:, j]
    for i, n in enumerate(names):
        cols[f"{n}^2"] = x[:, i] ** 2
    return pd.DataFrame(cols)


@dataclass(frozen=True)
class RSMResult:
    """A full quadratic response surface fitted in coded units."""

    names: list[str]
    anova: pd.DataFrame
    coefficients_coded: pd.Series
    coefficients_natural: pd.Series
    r2: float
    adj_r2: float
    pred_r2: float
    press: float
    cv_percent: float
    adeq_precision: float
    std_dev: float
    mean: float
    lack_of_fit: dict
    space: ParameterSpace | None = field(repr=False)   # the coding; None: natural = coded
    model: object = field(repr=False, compare=False)
    n_blocks: int = 1
    leverage_one: tuple[int, ...] = ()   # rows (0-based) with leverage 1: no PRESS, no pred R2

    def predict_coded(self, x: np.ndarray) -> np.ndarray:
        X = sm.add_constant(quadratic_matrix(x, self.names).to_numpy(), has_constant="add")
        return X @ self.coefficients_coded.to_numpy()

    def predict_natural(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(x)
        return self.predict_coded(self.space.to_coded(x) if self.space is not None else x)

    def prediction_interval(self, x_coded: np.ndarray, alpha: float = 0.05) -> np.ndarray:
        """Rows (mean, pi_low, pi_high) of a new observation at coded points (block average)."""
        q = quadratic_matrix(x_coded, self.names).to_numpy()
        q = np.hstack([q, np.zeros((len(q), self.n_blocks - 1))])
        X = sm.add_constant(q, has_constant="add")
        fr = self.model.get_prediction(X).summary_frame(alpha=alpha)
        return fr[["mean", "obs_ci_lower", "obs_ci_upper"]].to_numpy()

    def equation(self, which: str = "coded", digits: int = 4) -> str:
        coefs = self.coefficients_coded if which == "coded" else self.coefficients_natural
        parts = [f"{coefs['Intercept']:.{digits}g}"]
        for term, v in coefs.items():
            if term == "Intercept":
                continue
            parts.append(f"{'-' if v < 0 else '+'} {abs(v):.{digits}g}*{term.replace('^2', '²')}")
        return "angle = " + " ".join(parts)


def fit_rsm(coded: pd.DataFrame, y: np.ndarray, space: ParameterSpace | None = None, *,
            blocks: np.ndarray | None = None) -> RSMResult:
    """Fit the full quadratic in coded units; Design-Expert statistics (see module doc).

    ``space`` codes the factors (its ``to_natural`` gives the natural-unit coefficients);
    without it the coded levels are the natural ones. ``blocks`` (a label per row: the
    replicate whose seeds it shares) adds a block term in effect coding; the surface and its
    predictions are then the average over blocks."""
    names = list(coded.columns)
    y = np.asarray(y, float)
    terms = quadratic_terms(names)
    _check_xy(coded, y, len(terms) + 1, "response-surface fit")
    Xdf = quadratic_matrix(coded.to_numpy(float), names)
    bc = block_columns(blocks)
    n_terms = 1 + len(terms)
    X = sm.add_constant(np.hstack([Xdf.to_numpy(), bc]) if bc.size else Xdf.to_numpy(), has_constant="add")
    if np.linalg.matrix_rank(X) < X.shape[1]:
        raise AnalysisError("the design is singular for a full quadratic (e.g. only two levels per"
                            " factor, or too few distinct points): use a CCD or another RSM design")
    model = sm.OLS(y, X).fit()
    n, p = X.shape
    df_resid = int(model.df_resid)
    if df_resid < 1:
        raise AnalysisError(f"{n} runs leave no residual degrees of freedom for {p} coefficients")
    mse = model.mse_resid
    def drop_ss(cols):
        return sm.OLS(y, np.delete(X, cols, axis=1)).fit().ssr - model.ssr

    rows = [_anova_row("Model", model.ess if not bc.size else drop_ss(list(range(1, n_terms))),
                       len(terms), mse, df_resid)]
    for j, term in enumerate(terms):
        rows.append(_anova_row(term, drop_ss([j + 1]), 1, mse, df_resid))
    if bc.size:
        rows.append(_anova_row("Block", drop_ss(list(range(n_terms, p))), p - n_terms, mse, df_resid))
    rows.append({"source": "Residual", "sum_sq": model.ssr, "df": df_resid, "mean_sq": mse,
                 "F": math.nan, "p": math.nan})
    # Lack of fit against pure error from replicated points.
    pure_ss, pure_df = pure_error(coded.to_numpy(float), y, blocks)
    lof = {"lack_of_fit_ss": math.nan, "lack_of_fit_df": 0, "pure_error_ss": pure_ss,
           "pure_error_df": pure_df, "F": math.nan, "p": math.nan}
    if pure_df > 0 and df_resid - pure_df > 0:
        lof_ss, lof_df = model.ssr - pure_ss, df_resid - pure_df
        f = (lof_ss / lof_df) / (pure_ss / pure_df) if pure_ss > 0 else math.inf
        lof.update(lack_of_fit_ss=lof_ss, lack_of_fit_df=lof_df, F=f,
                   p=float(stats.f.sf(f, lof_df, pure_df)) if math.isfinite(f) else 0.0)
        rows.append({"source": "Lack of Fit", "sum_sq": lof_ss, "df": lof_df, "mean_sq": lof_ss / lof_df,
                     "F": f, "p": lof["p"]})
        rows.append({"source": "Pure Error", "sum_sq": pure_ss, "df": pure_df,
                     "mean_sq": pure_ss / pure_df, "F": math.nan, "p": math.nan})
    rows.append({"source": "Cor Total", "sum_sq": model.centered_tss, "df": n - 1,
                 "mean_sq": math.nan, "F": math.nan, "p": math.nan})
    anova = pd.DataFrame(rows, columns=ANOVA_COLUMNS)

    # PRESS and the predicted R2 are undefined where a run has leverage 1 (it alone pins a
    # term, so leaving it out cannot predict it); Design-Expert reports them as "not defined"
    h = model.get_influence().hat_matrix_diag
    leverage_one = tuple(int(i) for i in np.flatnonzero(h >= 1 - 1e-10))
    press = math.nan if leverage_one else float(np.sum((model.resid / (1 - h)) ** 2))
    tss = model.centered_tss
    yhat = model.fittedvalues
    # Design-Expert adequate precision: range of predictions over the design points divided
    # by the average standard error of prediction, sqrt(p * sigma^2 / n).
    adeq = float((yhat.max() - yhat.min()) / math.sqrt(p * mse / n)) if mse > 0 else math.inf
    coefs = pd.Series(model.params[:n_terms], index=["Intercept", *terms])
    nat = space.to_natural(coded.to_numpy(float)) if space is not None else coded.to_numpy(float)
    natural = _natural_coefficients(nat, y, names, bc)
    return RSMResult(
        names=names, anova=anova, coefficients_coded=coefs, coefficients_natural=natural,
        r2=float(model.rsquared), adj_r2=float(model.rsquared_adj),
        pred_r2=float(1 - press / tss) if math.isfinite(press) else math.nan, press=press,
        leverage_one=leverage_one,
        cv_percent=float(math.sqrt(mse) / y.mean() * 100), adeq_precision=adeq,
        std_dev=float(math.sqrt(mse)), mean=float(y.mean()), lack_of_fit=lof,
        space=space, model=model, n_blocks=bc.shape[1] + 1 if bc.size else 1)


def _natural_coefficients(nat, y, names, bc=None) -> pd.Series:
    """The same quadratic refitted on natural units (an exact reparametrisation)."""
    q = quadratic_matrix(nat, names).to_numpy()
    X = sm.add_constant(np.hstack([q, bc]) if bc is not None and bc.size else q, has_constant="add")
    fit = sm.OLS(y, X).fit()
    terms = quadratic_terms(names)
    return pd.Series(fit.params[: 1 + len(terms)], index=["Intercept", *terms])



def stationary_point(coefs: pd.Series, names: list[str]) -> dict:
    """The stationary point of a fitted quadratic (coded units) and its kind.

    With y = b0 + x'b + x'Bx (B symmetric: the pure quadratic coefficients on the
    diagonal, half the interactions off it), x_s = -B^-1 b / 2; the eigenvalues of B say
    whether it is a maximum (all negative), a minimum (all positive) or a saddle.

    >>> c = pd.Series({"Intercept": 1.0, "a": 2.0, "b": 0.0, "ab": 0.0, "a^2": -1.0, "b^2": -1.0})
    >>> stationary_point(c, ["a", "b"])["kind"], stationary_point(c, ["a", "b"])["coded"]
    ('maximum', {'a': 1.0, 'b': 0.0})
    """
    k = len(names)
    b = np.array([coefs[n] for n in names], float)
    B = np.zeros((k, k))
    for i, a in enumerate(names):
        B[i, i] = coefs[f"{a}^2"]
        for j in range(i + 1, k):
            B[i, j] = B[j, i] = coefs[f"{a}{names[j]}"] / 2
    eig = np.linalg.eigvalsh(B)
    if np.any(np.abs(eig) < 1e-12):
        return {"kind": "none (a ridge: B is singular)", "coded": None, "predicted_angle_deg": None,
                "eigenvalues": eig.tolist()}
    xs = -0.5 * np.linalg.solve(B, b)
    kind = "maximum" if np.all(eig < 0) else "minimum" if np.all(eig > 0) else "saddle"
    y = float(coefs["Intercept"] + xs @ b + xs @ B @ xs)
    return {"kind": kind, "coded": {n: float(v) for n, v in zip(names, xs, strict=True)},
            "predicted_angle_deg": y, "eigenvalues": eig.tolist(),
            "distance_coded": float(np.linalg.norm(xs))}
