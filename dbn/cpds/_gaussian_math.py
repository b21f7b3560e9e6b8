"""Shared numerics of the Gaussian and Gaussian-mixture CPDs.

Both CPDs are adapters over one :class:`Gaussians` object: K Gaussians in R^D with one
covariance type, K = P for a Gaussian CPD and K = P * M for a mixture (flat index
``p * M + m``).  This module holds everything that does not depend on that layout:

* parameter validation (:func:`parse_gaussians`), with messages that name the parameter;
* log-densities with missing components marginalised exactly (:meth:`Gaussians.log_pdf`);
* the exact E-step with missing components (:meth:`Gaussians.expected_moments`);
* the regularised M-step (:func:`m_step`);
* data-driven starting points (:func:`data_spread`, :func:`kmeans_pp`);
* :class:`GaussianFamilyCPD`, the CPD plumbing both classes share (views, statistics,
  spec round trip, initialisation).

Covariance storage, by type: ``full`` (K, D, D); ``diag`` (K, D) variances;
``spherical`` (K,) variances; ``tied`` one (D, D) matrix shared by all K Gaussians.

Missing values are NaN components of an observation.  The marginal of a Gaussian over
the observed components o is N(x_o; mu_o, Sigma_oo), so for ``full``/``tied`` the rows
are grouped by missingness pattern and each pattern's marginal (its Cholesky factor and
the regression of the missing on the observed components) is computed once; for
``diag``/``spherical`` masking the sums is exact and needs no grouping at all.

References
----------
.. [1] R. J. A. Little and D. B. Rubin, *Statistical Analysis with Missing Data*, 2nd ed.,
   Wiley, 2002, sections 8.2 and 11.2 (EM for the multivariate normal with missing values).
.. [2] C. M. Bishop, *Pattern Recognition and Machine Learning*, Springer, 2006, section 2.3.2
   (conditional Gaussians) and section 9.2 (EM for Gaussian mixtures).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..errors import EvidenceError, ParameterError
from ..validate import boolean
from .base import CPD, DegenerateEMWarning

__all__ = [
    "COVARIANCE_TYPES",
    "EMPTY_WEIGHT",
    "GAUSSIAN_PRIOR_KEYS",
    "GaussianFamilyCPD",
    "Gaussians",
    "covariance_from_matrix",
    "data_spread",
    "group_patterns",
    "kmeans_pp",
    "m_step",
    "parse_gaussians",
    "student_t_log_pdf",
]

COVARIANCE_TYPES = ("full", "diag", "spherical", "tied")

LOG_2PI = float(np.log(2.0 * np.pi))
#: Expected counts at or below this are "no data" (the M-step keeps previous parameters).
EMPTY_WEIGHT = 1e-10
#: Elements (8 MB) per temporary block of the (rows x Gaussians x dims) products: a few
#: thousand rows per BLAS call measured faster than one huge product or many small ones.
_BLOCK = 1 << 20
#: Bytes of pattern marginals cached per Gaussians object.  One EM step reads every
#: pattern twice (likelihood, then moments), so the budget should hold all patterns of
#: a batch: ~75 kB each for 57 Gaussians in 12 dimensions.
_CACHE_BYTES = 64 << 20

Labeler = Callable[[int], str]


# ---------------------------------------------------------------------- validation
def check_covariance_type(covariance: str, child: str) -> str:
    if covariance not in COVARIANCE_TYPES:
        raise ParameterError(
            f"covariance of '{child}' must be one of {', '.join(COVARIANCE_TYPES)} "
            f"(got {covariance!r})"
        )
    return covariance


def labeler(prefix: tuple[int, ...], has_parents: bool) -> Labeler:
    """A function naming Gaussian k of a (P,) or (P, M) layout in error messages."""

    def label(k: int) -> str:
        idx = np.unravel_index(int(k), prefix)
        parts = [f"parent configuration {int(idx[0])}"] if has_parents else []
        if len(prefix) > 1:
            parts.append(f"component {int(idx[1])}")
        return ", ".join(parts)

    return label


def _at(label: Labeler, k: int) -> str:
    text = label(k)
    return f" for {text}" if text else ""


def _numeric(value, name: str, child: str) -> np.ndarray:
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ParameterError(f"{name} of '{child}' is not numeric: {exc}") from None


def _fit_shape(arr: np.ndarray, targets: Sequence[tuple[int, ...]], n_configs: int):
    """``arr`` reshaped to the first of ``targets`` it matches, or None.

    With a single parent configuration the leading (P = 1) axis may be left out, as the
    specs write a CPD without parents.
    """
    for target in targets:
        if arr.shape == target:
            return arr
        if n_configs == 1 and (1,) + arr.shape == target:
            return arr.reshape(target)
    return None


def _shape_error(name: str, child: str, got, expected: Sequence[str], what: str) -> ParameterError:
    return ParameterError(
        f"{name} of '{child}' has shape {tuple(got)}, expected {' or '.join(expected)} ({what})"
    )


def parse_gaussians(
    mean,
    cov,
    covariance: str,
    prefix: tuple[int, ...],
    child: str,
    label: Labeler,
) -> Gaussians:
    """Validate spec parameters and return the K = prod(prefix) Gaussians.

    Parameters
    ----------
    mean : array_like, shape prefix + (D,)
    cov : array_like
        ``full``: prefix + (D, D).  ``diag``: prefix + (D,) variances or prefix + (D, D)
        diagonal matrices.  ``spherical``: prefix variances or prefix + (D, D) scaled
        identities.  ``tied``: (D, D), or prefix + (D, D) identical matrices.
        With P = prefix[0] = 1 the leading axis may be left out.
    covariance : {"full", "diag", "spherical", "tied"}
    prefix : tuple of int
        (P,) for a Gaussian CPD, (P, M) for a mixture.
    child : str
        The node, for messages.
    label : callable
        Names Gaussian k in messages (see :func:`labeler`).

    Raises
    ------
    ParameterError
        Wrong shapes (naming the parameter, expected and got), non-finite values,
        non-positive variances, non-symmetric or non-positive-definite covariances.
    """
    check_covariance_type(covariance, child)
    n_configs = prefix[0]
    if len(prefix) == 1:
        what = f"one per parent configuration, P = {n_configs}"
    else:
        what = f"P = {n_configs} parent configurations x M = {prefix[1]} components"
    pre = "(" + ", ".join(str(p) for p in prefix) + ", "
    mean = _numeric(mean, "mean", child)
    if n_configs == 1 and mean.ndim == len(prefix):
        mean = mean[None]
    if mean.ndim != len(prefix) + 1 or mean.shape[:-1] != prefix or mean.shape[-1] < 1:
        raise _shape_error("mean", child, mean.shape, [pre + "D)"], what)
    D = mean.shape[-1]
    if not np.all(np.isfinite(mean)):
        raise ParameterError(f"mean of '{child}' has non-finite entries")

    cov = _numeric(cov, "cov", child)
    if not np.all(np.isfinite(cov)):
        raise ParameterError(f"cov of '{child}' has non-finite entries")
    full_shape = prefix + (D, D)
    if covariance == "full":
        fitted = _fit_shape(cov, [full_shape], n_configs)
        expected = [f"{pre}{D}, {D})"]
    elif covariance == "diag":
        fitted = _fit_shape(cov, [prefix + (D,), full_shape], n_configs)
        expected = [f"{pre}{D}) variances", f"{pre}{D}, {D}) diagonal matrices"]
    elif covariance == "spherical":
        fitted = _fit_shape(cov, [prefix, full_shape], n_configs)
        expected = [f"{tuple(prefix)} variances", f"{pre}{D}, {D}) scaled identities"]
    else:
        fitted = _fit_shape(cov, [(D, D), full_shape], n_configs)
        expected = [f"({D}, {D}) shared by all", f"{pre}{D}, {D}) identical matrices"]
    if fitted is None:
        raise _shape_error("cov", child, cov.shape, expected, f"covariance: {covariance}")
    K = int(np.prod(prefix))
    if covariance == "full":
        cov = fitted.reshape(K, D, D)
        _check_spd(cov, child, label)
    elif covariance == "tied":
        cov = _one_tied(fitted.reshape(-1, D, D), child, label)
        _check_spd(cov[None], child, lambda k: "")
    else:
        cov = _variances(fitted, fitted.shape == full_shape, covariance, K, D, child, label)
    if covariance in ("full", "tied"):
        cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))  # exactly symmetric from here on
    return Gaussians(mean.reshape(K, D), cov, covariance)


def _one_tied(mats: np.ndarray, child: str, label: Labeler) -> np.ndarray:
    """The shared (D, D) matrix of a tied covariance given as one or K identical matrices."""
    differ = np.flatnonzero(np.abs(mats - mats[0]).max(axis=(1, 2)) > 0)
    if differ.size:
        raise ParameterError(
            f"cov of '{child}': with covariance 'tied' every matrix must be the same, but "
            f"the one{_at(label, int(differ[0]))} differs from the first"
        )
    return mats[0]


def _variances(
    cov: np.ndarray, matrices: bool, covariance: str, K: int, D: int, child: str, label: Labeler
) -> np.ndarray:
    """Diag (K, D) or spherical (K,) variances, from variances or (..., D, D) matrices."""
    if matrices:
        mats = cov.reshape(K, D, D)
        diag = np.diagonal(mats, axis1=1, axis2=2)
        target = diag if covariance == "diag" else diag[:, :1]
        bad = np.flatnonzero(np.abs(mats - target[:, :, None] * np.eye(D)).max(axis=(1, 2)) > 0)
        if bad.size:
            kind = "diagonal" if covariance == "diag" else "a multiple of the identity"
            raise ParameterError(
                f"cov of '{child}'{_at(label, int(bad[0]))} must be {kind} "
                f"(covariance: {covariance})"
            )
        cov = diag if covariance == "diag" else diag[:, 0]
    var = cov.reshape(K, D) if covariance == "diag" else cov.reshape(K)
    bad = np.argwhere(var.reshape(K, -1) <= 0)
    if bad.size:
        k, d = (int(i) for i in bad[0])
        value = var.reshape(K, -1)[k, d]
        sign = "negative" if value < 0 else "zero"
        dim = f", dimension {d}" if covariance == "diag" else ""
        raise ParameterError(
            f"cov of '{child}' has a {sign} variance {value:.6g}{_at(label, k)}{dim}; "
            "variances must be > 0"
        )
    return var


def _check_spd(mats: np.ndarray, child: str, label: Labeler) -> None:
    """Raise unless every matrix of ``mats`` (K, D, D) is symmetric positive definite."""
    D = mats.shape[-1]
    diag = np.diagonal(mats, axis1=1, axis2=2)
    bad = np.argwhere(diag <= 0)
    if bad.size:
        k, d = (int(i) for i in bad[0])
        sign = "negative" if diag[k, d] < 0 else "zero"
        raise ParameterError(
            f"cov of '{child}' has a {sign} variance {diag[k, d]:.6g}{_at(label, k)}, "
            f"dimension {d}; variances must be > 0"
        )
    scale = np.abs(mats).max(axis=(1, 2))
    asym = np.abs(mats - np.swapaxes(mats, 1, 2)).max(axis=(1, 2)) > 1e-8 * np.maximum(scale, 1.0)
    if asym.any():
        k = int(np.flatnonzero(asym)[0])
        raise ParameterError(f"covariance of '{child}'{_at(label, k)} is not symmetric (cov)")
    sym = 0.5 * (mats + np.swapaxes(mats, 1, 2))
    try:
        np.linalg.cholesky(sym)
        return
    except np.linalg.LinAlgError:
        pass
    eig = np.linalg.eigvalsh(sym).min(axis=1)
    # Cholesky can fail on eigenvalues that eigvalsh rounds to a tiny positive value
    k = int(np.argmin(eig / np.maximum(scale, 1e-300)))
    raise ParameterError(
        f"covariance of '{child}'{_at(label, k)} is not positive definite "
        f"(cov has smallest eigenvalue {eig[k]:.6g}, D = {D})"
    )


def parse_prior(prior, child: str, keys: Mapping[str, float]) -> dict[str, float] | None:
    """Validate a prior mapping against its allowed ``keys`` (name -> default).

    Returns the mapping as given (floats), or None for no prior; :func:`prior_values`
    fills in the defaults.
    """
    if prior is None:
        return None
    if not isinstance(prior, Mapping):
        raise ParameterError(
            f"prior of '{child}' must be a mapping with keys {', '.join(keys)} (got {prior!r})"
        )
    out = {}
    for key, value in prior.items():
        if key not in keys:
            raise ParameterError(
                f"prior of '{child}': unknown key {key!r} (expected {', '.join(keys)})"
            )
        try:
            value = float(value)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(
                f"prior of '{child}': {key} must be a number (got {value!r})"
            ) from None
        if not np.isfinite(value) or value < 0:
            raise ParameterError(f"prior of '{child}': {key} must be finite and >= 0 (got {value})")
        out[str(key)] = value
    return out


def prior_values(prior: Mapping[str, float] | None, keys: Mapping[str, float]) -> dict[str, float]:
    """The prior with defaults filled in."""
    return {k: float((prior or {}).get(k, default)) for k, default in keys.items()}


def as_values(values, dim: int, child: str) -> np.ndarray:
    """Observations as a float array (N, dim); a 1-D array is accepted when dim = 1."""
    try:
        x = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise EvidenceError(f"values of '{child}' are not numeric: {exc}") from None
    if x.ndim == 1 and dim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[1] != dim:
        raise EvidenceError(
            f"values of '{child}' have shape {x.shape}, expected (N, {dim}) with NaN for missing"
        )
    if np.isinf(x).any():
        raise EvidenceError(f"values of '{child}' contain infinities (use NaN for missing)")
    return x


def row_weights(family_marginal, n_rows: int, n_configs: int, weight, child: str) -> np.ndarray:
    """The posterior over parent configurations times the row weights, shape (N, P)."""
    q = np.asarray(family_marginal, dtype=float)
    if q.size != n_rows * n_configs:
        raise EvidenceError(
            f"family marginal for '{child}' has shape {q.shape}, expected ({n_rows}, {n_configs}): "
            "one posterior over the parent configurations per observation"
        )
    q = q.reshape(n_rows, n_configs)
    if weight is not None:
        w = np.asarray(weight, dtype=float)
        if w.ndim and w.shape != (n_rows,):
            raise EvidenceError(f"weight for '{child}' has shape {w.shape}, expected ({n_rows},)")
        q = q * (w[:, None] if w.ndim else w)
    if not np.all(np.isfinite(q)) or np.any(q < 0):
        raise EvidenceError(
            f"family marginal and weights for '{child}' must be finite and non-negative"
        )
    return q


def zero_stats(prefix: tuple[int, ...], dim: int, covariance: str) -> dict[str, np.ndarray]:
    """Zero expected sufficient statistics for prod(prefix) Gaussians.

    Keys: ``sum_w`` prefix, ``sum_x`` prefix + (D,), ``sum_xx`` prefix + (D, D) for
    full/tied (outer products) or prefix + (D,) for diag/spherical (squares).
    """
    second = (dim, dim) if covariance in ("full", "tied") else (dim,)
    return {
        "sum_w": np.zeros(prefix),
        "sum_x": np.zeros(prefix + (dim,)),
        "sum_xx": np.zeros(prefix + second),
    }


def squeeze_configs(arr: np.ndarray, n_configs: int) -> list:
    """Array as a plain list, without the leading P axis when P = 1 (as specs write it)."""
    return np.asarray(arr[0] if n_configs == 1 else arr).tolist()


# ---------------------------------------------------------------------- the Gaussians
@dataclass(frozen=True)
class _Marginal:
    """One missingness pattern's marginal and conditional, batched over the Gaussians.

    With o the observed and m the missing indices, and K' = K (or 1 for a tied
    covariance): ``reg`` = Sigma_mo Sigma_oo^-1, (K', |m|, |o|), and ``ccov`` =
    Sigma_mm - reg Sigma_om, (K', |m|, |m|), the regression and covariance of x_m given
    x_o (Bishop PRML eq. 2.81-2.82); ``whiten`` (|o| + 1, K |o|) maps a row
    [x_o - c_o, 1] (c the centre of the means) to L_k^-1 (x_o - mu_k,o) for every k in
    one product, L_k = chol(Sigma_k,oo); ``const`` (K,) = -(log|Sigma_oo| + |o| log 2 pi) / 2.
    """

    observed: np.ndarray
    missing: np.ndarray
    reg: np.ndarray
    ccov: np.ndarray
    whiten: np.ndarray
    const: np.ndarray


class _ByteBoundedCache:
    """A dict that empties itself when its values would exceed ``limit`` bytes (simpler
    than LRU, and as good for EM, which sweeps the same patterns on every call)."""

    def __init__(self, limit: int):
        self.limit, self.used, self.data = limit, 0, {}

    def get(self, key):
        return self.data.get(key)

    def put(self, key, value, nbytes: int) -> None:
        if self.used + nbytes > self.limit:
            self.data.clear()
            self.used = 0
        self.data[key] = value
        self.used += nbytes


@dataclass(frozen=True, eq=False)
class Gaussians:
    """K Gaussians in R^D sharing one covariance type (immutable).

    Parameters
    ----------
    means : ndarray, shape (K, D)
    cov : ndarray
        (K, D, D) full, (K, D) diag variances, (K,) spherical variances, (D, D) tied.
    covariance : {"full", "diag", "spherical", "tied"}
    """

    means: np.ndarray
    cov: np.ndarray
    covariance: str
    _cache: _ByteBoundedCache = field(
        default_factory=lambda: _ByteBoundedCache(_CACHE_BYTES), repr=False
    )

    def __post_init__(self):
        for name in ("means", "cov"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def n(self) -> int:
        return self.means.shape[0]

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    def variances(self) -> np.ndarray:
        """Per-dimension variances (K, D) (diag and spherical only)."""
        if self.covariance == "diag":
            return self.cov
        return np.repeat(self.cov[:, None], self.dim, axis=1)

    def matrices(self) -> np.ndarray:
        """Covariance matrices (K, D, D) for any covariance type."""
        if self.covariance == "full":
            return self.cov
        if self.covariance == "tied":
            return np.broadcast_to(self.cov, (self.n, self.dim, self.dim))
        return self.variances()[:, :, None] * np.eye(self.dim)

    def _stacked(self) -> np.ndarray:
        """(K', D, D): the K full matrices, or the one tied matrix."""
        return self.cov if self.covariance == "full" else self.cov[None]

    def _marginal(self, observed: np.ndarray) -> _Marginal:
        key = observed.tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        o, m = np.flatnonzero(observed), np.flatnonzero(~observed)
        S = self._stacked()
        # numpy's Cholesky is LAPACK potrf batched over K (scipy.linalg batches only
        # from scipy 1.15 on); the inverse of a triangular factor is as accurate as a
        # triangular solve for the well-conditioned matrices validation admits.
        chol = np.linalg.cholesky(S[:, o[:, None], o])
        linv = np.tril(np.linalg.inv(chol))
        logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        t = S[:, m[:, None], o] @ np.swapaxes(linv, 1, 2)  # Sigma_mo L^-T
        reg = t @ linv
        ccov = S[:, m[:, None], m] - t @ np.swapaxes(t, 1, 2)
        K, k = self.n, o.size
        linv = np.broadcast_to(linv, (K, k, k))
        centre = self.means.mean(axis=0)[o]
        # the shift rides in the product as a last row against a column of ones, which
        # saves a pass over the (rows x K|o|) result
        shift = np.einsum("kij,kj->ki", linv, self.means[:, o] - centre)
        whiten = np.vstack([linv.transpose(2, 0, 1).reshape(k, K * k), -shift.reshape(1, -1)])
        const = -0.5 * (np.broadcast_to(logdet, (K,)) + k * LOG_2PI)
        out = _Marginal(o, m, reg, ccov, whiten, const)
        self._cache.put(key, out, sum(a.nbytes for a in (reg, ccov, whiten)))
        return out

    # ------------------------------------------------------------------ densities
    def log_pdf(self, x: np.ndarray) -> np.ndarray:
        """log N(x_n,o; mu_k,o, Sigma_k,oo) over the observed components o of each row.

        Parameters
        ----------
        x : ndarray, shape (N, D)
            NaN marks a missing component.

        Returns
        -------
        ndarray, shape (N, K)
            Exactly 0 for a wholly missing row.
        """
        observed = ~np.isnan(x)
        if self.covariance in ("diag", "spherical"):
            return self._log_pdf_diag(x, observed)
        return self._log_pdf_full(x, observed)

    def _log_pdf_diag(self, x: np.ndarray, observed: np.ndarray) -> np.ndarray:
        # sum_d o_nd [(x_nd - mu_kd)^2 / v_kd + log(2 pi v_kd)], expanded into three
        # masked matrix products; centring first keeps the expansion's cancellation small.
        centre, inv_t, mu_inv_t, const_t = self._diag_terms()
        o = observed.astype(float)
        x0 = np.where(observed, x - centre, 0.0)
        quad = (x0 * x0) @ inv_t - 2.0 * (x0 @ mu_inv_t) + o @ const_t
        return -0.5 * quad

    def _diag_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The parameter-only terms of :meth:`_log_pdf_diag`: the centre (D,) and the
        (D, K) matrices 1/v, mu/v and mu^2/v + log(2 pi v), mu centred.  Cached (the
        parameters are immutable): an online step evaluates one row at a time, where
        recomputing them was most of the cost."""
        hit = self._cache.get("diag")
        if hit is not None:
            return hit
        centre = self.means.mean(axis=0)
        var = self.variances()
        mu = self.means - centre
        inv = 1.0 / var
        out = (centre, inv.T, (mu * inv).T, (mu * mu * inv + np.log(var) + LOG_2PI).T)
        self._cache.put("diag", out, sum(a.nbytes for a in out))
        return out

    def _log_pdf_full(self, x: np.ndarray, observed: np.ndarray) -> np.ndarray:
        N, K = len(x), self.n
        out = np.zeros((N, K))
        centre = self.means.mean(axis=0)
        for pattern, rows in group_patterns(observed):
            if not pattern.any():
                continue  # a wholly missing row has likelihood 1
            mg = self._marginal(pattern)
            k = mg.observed.size
            xg = x if rows is None else x[rows]
            for s in _blocks(len(xg), K * k):
                xa = np.empty((s.stop - s.start, k + 1))
                xa[:, :k] = xg[s][:, mg.observed] - centre[mg.observed]
                xa[:, k] = 1.0
                y = (xa @ mg.whiten).reshape(-1, K, k)
                res = mg.const - 0.5 * np.einsum("nki,nki->nk", y, y)
                if rows is None:
                    out[s] = res
                else:
                    out[rows[s]] = res
        return out

    def quadratic(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Squared Mahalanobis distances and log-determinants over each row's observed
        components o: delta_nk = (x_o - mu_k,o)^T Sigma_k,oo^-1 (x_o - mu_k,o) and
        log|Sigma_k,oo|, both (N, K) (0 for a wholly missing row).

        What a density of the Gaussian's elliptical family (the Student t of
        :func:`student_t_log_pdf`) needs; :meth:`log_pdf` keeps its own arithmetic so
        that the Gaussian's numbers do not depend on this.
        """
        observed = ~np.isnan(x)
        N, K = len(x), self.n
        if self.covariance in ("diag", "spherical"):
            # the expansion of _log_pdf_diag, its parameter terms cached the same way
            terms = self._cache.get("quadratic")
            if terms is None:
                centre = self.means.mean(axis=0)
                var = self.variances()
                mu = self.means - centre
                inv = 1.0 / var
                terms = (centre, inv.T, (mu * inv).T, (mu * mu * inv).T, np.log(var).T)
                self._cache.put("quadratic", terms, sum(a.nbytes for a in terms))
            centre, inv_t, mu_inv_t, mu2_inv_t, logvar_t = terms
            o = observed.astype(float)
            x0 = np.where(observed, x - centre, 0.0)
            maha = (x0 * x0) @ inv_t - 2.0 * (x0 @ mu_inv_t) + o @ mu2_inv_t
            # the expansion can round a distance of ~0 to a tiny negative number
            return np.maximum(maha, 0.0), o @ logvar_t
        maha, logdet = np.zeros((N, K)), np.zeros((N, K))
        centre = self.means.mean(axis=0)
        for pattern, rows in group_patterns(observed):
            if not pattern.any():
                continue
            mg = self._marginal(pattern)
            k = mg.observed.size
            xg = x if rows is None else x[rows]
            ld = -2.0 * mg.const - k * LOG_2PI
            for s in _blocks(len(xg), K * k):
                xa = np.empty((s.stop - s.start, k + 1))
                xa[:, :k] = xg[s][:, mg.observed] - centre[mg.observed]
                xa[:, k] = 1.0
                y = (xa @ mg.whiten).reshape(-1, K, k)
                d = np.einsum("nki,nki->nk", y, y)
                if rows is None:
                    maha[s], logdet[s] = d, ld
                else:
                    maha[rows[s]], logdet[rows[s]] = d, ld
        return maha, logdet

    # ------------------------------------------------------------------ E-step
    def expected_moments(
        self, x: np.ndarray, resp: np.ndarray, ccov_resp: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Expected sufficient statistics of the complete data, weighted by ``resp``.

        For a row with observed components o and missing m, the E-step of EM replaces
        x_m by E[x_m | x_o] = mu_m + Sigma_mo Sigma_oo^-1 (x_o - mu_o) and adds the
        conditional covariance Sigma_mm - Sigma_mo Sigma_oo^-1 Sigma_om to the second
        moment (Little & Rubin 2002, section 11.2.1), per Gaussian.  Wholly missing rows
        carry no information about the parameters and are skipped (their likelihood is
        1 whatever the parameters).

        Parameters
        ----------
        x : ndarray, shape (N, D)
        resp : ndarray, shape (N, K)
            Posterior weight of Gaussian k for row n (times the row weight).
        ccov_resp : ndarray, shape (N, K), optional
            The weights of the conditional covariance term alone (default ``resp``).  A
            Student t's E-step weights the moments by r_nk u_nk but the conditional
            covariance, Sigma_mm.o / u_nk given the latent precision u_nk, by r_nk
            (Liu and Rubin 1995, section 4).

        Returns
        -------
        sum_w : ndarray (K,)
        sum_x : ndarray (K, D)
        sum_xx : ndarray (K, D, D) for full/tied, (K, D) squares for diag/spherical
        """
        observed = ~np.isnan(x)
        if self.covariance in ("diag", "spherical"):
            return self._moments_diag(x, observed, resp, ccov_resp)
        return self._moments_full(x, observed, resp, ccov_resp)

    def _moments_diag(self, x, observed, resp, ccov_resp=None):
        # independent components: E[x_d | x_o] = mu_d and Var = v_d for a missing d
        r = resp * observed.any(axis=1)[:, None]
        x0 = np.where(observed, x, 0.0)
        n_missing = r.T @ (~observed).astype(float)  # (K, D) expected missing counts
        sum_x = r.T @ x0 + n_missing * self.means
        if ccov_resp is None:
            sum_xx = r.T @ (x0 * x0) + n_missing * (self.means**2 + self.variances())
        else:
            rc = ccov_resp * observed.any(axis=1)[:, None]
            n_missing_c = rc.T @ (~observed).astype(float)
            sum_xx = r.T @ (x0 * x0) + n_missing * self.means**2 + n_missing_c * self.variances()
        return r.sum(axis=0), sum_x, sum_xx

    def _moments_full(self, x, observed, resp, ccov_resp=None):
        # Per pattern, the filled-in row is affine in the observed part:
        # xhat_k = G_k x_o + c_k, with G_k = [I; reg_k] (rows o; rows m) and
        # c_k = [0; mu_k,m - reg_k mu_k,o].  So the pattern's weighted moments follow
        # from those of x_o alone (one GEMM over the rows), never a (K, rows, D) array.
        K, D = self.means.shape
        sum_w, sum_x, sum_xx = np.zeros(K), np.zeros((K, D)), np.zeros((K, D, D))
        for pattern, rows in group_patterns(observed):
            if not pattern.any():
                continue
            mg = self._marginal(pattern)
            o, m = mg.observed, mg.missing
            k = o.size
            xg = x if rows is None else x[rows]
            rg = resp if rows is None else resp[rows]
            w, s1, s2 = rg.sum(axis=0), np.zeros((K, k)), np.zeros((K, k * k))
            for blk in _blocks(len(xg), k * k):
                xo, r = xg[blk][:, o], rg[blk]
                s1 += r.T @ xo
                s2 += r.T @ (xo[:, :, None] * xo[:, None, :]).reshape(len(xo), k * k)
            s2 = s2.reshape(K, k, k)
            sum_w += w
            if m.size == 0:
                sum_x += s1
                sum_xx += s2
                continue
            G = np.zeros((mg.reg.shape[0], D, k))
            G[:, o, :] = np.eye(k)
            G[:, m, :] = mg.reg
            G = np.broadcast_to(G, (K, D, k))
            c = np.zeros((K, D))
            c[:, m] = self.means[:, m] - np.einsum(
                "kij,kj->ki", np.broadcast_to(mg.reg, (K, m.size, k)), self.means[:, o]
            )
            gs1 = np.einsum("kdi,ki->kd", G, s1)
            cross = gs1[:, :, None] * c[:, None, :]
            sum_x += gs1 + w[:, None] * c
            sum_xx += G @ s2 @ np.swapaxes(G, 1, 2) + cross + np.swapaxes(cross, 1, 2)
            sum_xx += w[:, None, None] * c[:, :, None] * c[:, None, :]
            # the conditional covariance of the missing block (Little & Rubin 11.2.1)
            wc = w if ccov_resp is None else (ccov_resp if rows is None else ccov_resp[rows]).sum(0)
            sum_xx[:, m[:, None], m] += wc[:, None, None] * mg.ccov
        return sum_w, sum_x, sum_xx

    # ------------------------------------------------------------------ sampling
    def sample(self, k: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One draw from Gaussian ``k[n]`` per entry, shape (N, D)."""
        k = np.asarray(k, dtype=np.int64).reshape(-1)
        z = rng.standard_normal((len(k), self.dim))
        if self.covariance in ("diag", "spherical"):
            return self.means[k] + np.sqrt(self.variances()[k]) * z
        chol = np.linalg.cholesky(self._stacked())
        if self.covariance == "tied":
            return self.means[k] + z @ chol[0].T
        return self.means[k] + np.einsum("nij,nj->ni", chol[k], z)


def group_patterns(observed: np.ndarray) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """Rows grouped by missingness pattern: a list of (pattern (D,) bool, row indices).

    Row indices are None when every row is fully observed (the common case, no copy).
    """
    N, D = observed.shape
    if observed.all():
        return [(np.ones(D, dtype=bool), None)]
    if D <= 62:
        # pack each row's mask into one integer: np.unique on int64 is far faster
        # than on boolean rows
        codes = observed.astype(np.int64) @ (np.int64(1) << np.arange(D, dtype=np.int64))
        uniq, inverse = np.unique(codes, return_inverse=True)
        patterns = ((uniq[:, None] >> np.arange(D)) & 1).astype(bool)
    else:
        patterns, inverse = np.unique(observed, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(len(patterns) + 1))
    return [(patterns[g], order[bounds[g] : bounds[g + 1]]) for g in range(len(patterns))]


def _blocks(n_rows: int, per_row: int):
    """Row slices bounding temporaries at about ``_BLOCK`` elements."""
    step = max(1, _BLOCK // max(per_row, 1))
    for start in range(0, n_rows, step):
        yield slice(start, min(start + step, n_rows))


# ---------------------------------------------------------------------- Student t
def check_dof(dof, child: str) -> float | None:
    """The degrees of freedom of a Student-t CPD: None (Gaussian) or a finite number > 0."""
    if dof is None:
        return None
    try:
        nu = float(dof)
    except (TypeError, ValueError, OverflowError):
        nu = float("nan")
    if isinstance(dof, bool) or not np.isfinite(nu) or nu <= 0:
        raise ParameterError(
            f"dof of '{child}' must be a finite number > 0, the Student t's degrees of "
            f"freedom (got {dof!r}); leave it out for Gaussians",
            key="dof",
        )
    return nu


def _t_constant(k: np.ndarray, nu: float) -> np.ndarray:
    """log Gamma((nu + k) / 2) - log Gamma(nu / 2) - (k / 2) log(nu pi) for k observed
    dimensions (any shape), 0 where k = 0.

    The ratio of Gammas goes through ``betaln`` (log Gamma(a + b) / Gamma(a) =
    log Gamma(b) - log B(a, b)), which stays exact for large nu, where the difference of
    two ``gammaln`` loses ~nu eps (1e-7 at nu = 1e8)."""
    from scipy.special import betaln, gammaln

    k = np.asarray(k, dtype=float)
    half = np.where(k > 0, 0.5 * k, 1.0)
    ratio = gammaln(half) - betaln(0.5 * nu, half) - half * np.log(0.5 * nu)
    return np.where(k > 0, ratio - 0.5 * k * LOG_2PI, 0.0)


def student_t_log_pdf(g: Gaussians, x: np.ndarray, nu: float) -> np.ndarray:
    """log t_nu(x_n,o; mu_k,o, Sigma_k,oo) over the observed components o of each row:
    the multivariate Student t with location mu_k, scale matrix Sigma_k (the covariance
    storage of ``g``) and nu degrees of freedom, whose marginal over o is the t over o
    with the same nu (Kotz and Nadarajah 2004, eq. 1.1 and section 1.10):

        log Gamma((nu + k) / 2) - log Gamma(nu / 2) - (k / 2) log(nu pi)
        - (1 / 2) log|Sigma_oo| - ((nu + k) / 2) log(1 + delta / nu),

    k = |o|, delta the squared Mahalanobis distance (:meth:`Gaussians.quadratic`).  It
    tends to the Gaussian's log-density as nu -> infinity.

    Parameters
    ----------
    g : Gaussians
        K locations and scales.
    x : ndarray, shape (N, D)
        NaN marks a missing component.
    nu : float
        Degrees of freedom (> 0).

    Returns
    -------
    ndarray, shape (N, K)
        Exactly 0 for a wholly missing row.
    """
    maha, logdet = g.quadratic(x)
    k = (~np.isnan(x)).sum(axis=1)
    const = _t_constant(np.arange(g.dim + 1), nu)[k]
    out = const[:, None] - 0.5 * logdet - 0.5 * (nu + k)[:, None] * np.log1p(maha / nu)
    out[k == 0] = 0.0
    return out


def student_t_weights(g: Gaussians, x: np.ndarray, nu: float) -> np.ndarray:
    """E[u_nk | x_n,o] = (nu + k_n) / (nu + delta_nk), (N, K): the posterior mean of the
    latent precision of the Gaussian scale mixture x | u ~ N(mu_k, Sigma_k / u),
    u ~ Gamma(nu / 2, nu / 2) that a Student t is (Liu and Rubin 1995, eq. 7; Peel and
    McLachlan 2000, eq. 24).  Rows far from a component get small weights: that is how
    the t's estimates resist outliers."""
    maha, _ = g.quadratic(x)
    k = (~np.isnan(x)).sum(axis=1)
    return (nu + k)[:, None] / (nu + maha)


def student_t_sample(g: Gaussians, k: np.ndarray, nu: float, rng: np.random.Generator):
    """One draw from t_nu(mu_k, Sigma_k) per entry of ``k``, shape (N, D): a Gaussian
    draw divided by sqrt(u), u ~ Gamma(nu / 2, scale 2 / nu)."""
    k = np.asarray(k, dtype=np.int64).reshape(-1)
    z = g.sample(k, rng) - g.means[k]
    u = rng.gamma(0.5 * nu, 2.0 / nu, size=len(k))
    return g.means[k] + z / np.sqrt(u)[:, None]


def t_moments(g: Gaussians, x: np.ndarray, resp: np.ndarray, nu: float) -> dict[str, np.ndarray]:
    """The E-step of ECM for Student-t components with nu fixed (Liu and Rubin 1995,
    section 4; Peel and McLachlan 2000, section 5): ``sum_w`` (K,) = sum_n r_nk over the
    rows with an observed component, ``sum_u`` (K,) = sum_n r_nk u_nk, and ``sum_x``,
    ``sum_xx`` the moments of :meth:`Gaussians.expected_moments` weighted by r_nk u_nk
    (the conditional covariance of missing components by r_nk), u from
    :func:`student_t_weights`.  :func:`t_to_gaussian_stats` turns them into what
    :func:`m_step` reads."""
    u = student_t_weights(g, x, nu)
    seen = (~np.isnan(x)).any(axis=1)[:, None]
    sum_u, sum_x, sum_xx = g.expected_moments(x, resp * u, ccov_resp=resp)
    return {"sum_w": (resp * seen).sum(axis=0), "sum_u": sum_u, "sum_x": sum_x, "sum_xx": sum_xx}


def t_to_gaussian_stats(sum_w, sum_u, sum_x, sum_xx, covariance: str):
    """Statistics for :func:`m_step` that give the t's CM-step:
    mu_k = sum_x / sum_u and Sigma_k = (sum_xx - sum_u mu_k mu_k^T) / sum_w (Liu and
    Rubin 1995, eq. 8-9; pooled over k for ``tied`` the same way), i.e. sum_x' =
    sum_w mu_k and sum_xx' = sum_xx + (sum_w - sum_u) mu_k mu_k^T.

    Shapes: sum_w, sum_u (K,); sum_x (K, D); sum_xx (K, D, D) or (K, D)."""
    has = sum_u > 0
    mu = sum_x / np.where(has, sum_u, 1.0)[:, None]
    extra = np.where(has, sum_w - sum_u, 0.0)
    if covariance in ("full", "tied"):
        sum_xx = sum_xx + extra[:, None, None] * mu[:, :, None] * mu[:, None, :]
    else:
        sum_xx = sum_xx + extra[:, None] * mu * mu
    return np.where(has[:, None], sum_w[:, None] * mu, sum_x), sum_xx


# ---------------------------------------------------------------------- M-step
def m_step(
    previous: Gaussians,
    sum_w: np.ndarray,
    sum_x: np.ndarray,
    sum_xx: np.ndarray,
    cov_prior_weight: float,
    cov_floor: float,
    child: str,
    label: Labeler,
    known_empty: np.ndarray | None = None,
) -> Gaussians:
    """Weighted maximum-likelihood Gaussians from expected statistics, regularised.

    mu_k = sum_x / sum_w; Sigma_k = sum_xx / sum_w - mu_k mu_k^T (Bishop PRML eq.
    9.24-9.25), pooled over k for ``tied`` (weighted by sum_w), the per-dimension
    variances for ``diag`` and their mean for ``spherical``.  Then ``cov_prior_weight``
    times the identity is added (BNT's ``cov_prior_weight``, sklearn's ``reg_covar``), and
    variances / eigenvalues below ``cov_floor`` are raised to it.

    A Gaussian with no expected data keeps its previous mean and covariance; that and any
    flooring are reported with :class:`DegenerateEMWarning`.

    Parameters
    ----------
    previous : Gaussians
        The current parameters (kept where there is no data).
    sum_w : ndarray (K,)
    sum_x : ndarray (K, D)
    sum_xx : ndarray (K, D, D) or (K, D)
    known_empty : ndarray of bool (K,), optional
        Gaussians that cannot receive data (a mixture weight of exactly 0): kept like
        any empty one but not reported again on every iteration.
    """
    K, D = previous.means.shape
    sum_w = np.asarray(sum_w, dtype=float).reshape(K)
    sum_x = np.asarray(sum_x, dtype=float).reshape(K, D)
    covariance = previous.covariance
    sum_xx = np.asarray(sum_xx, dtype=float)
    sum_xx = sum_xx.reshape((K, D, D) if covariance in ("full", "tied") else (K, D))
    ok = (sum_w > EMPTY_WEIGHT) & np.isfinite(sum_w)
    ok &= np.isfinite(sum_x).all(axis=1) & np.isfinite(sum_xx.reshape(K, -1)).all(axis=1)
    safe_w = np.where(ok, sum_w, 1.0)
    means = np.where(ok[:, None], sum_x / safe_w[:, None], previous.means)
    floored: list[int] = []

    if covariance == "full":
        cov = sum_xx / safe_w[:, None, None] - means[:, :, None] * means[:, None, :]
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2)) + cov_prior_weight * np.eye(D)
        cov, low = _floor_eigenvalues(cov, cov_floor)
        floored = [int(k) for k in np.flatnonzero(low & ok)]
        cov = np.where(ok[:, None, None], cov, previous.cov)
    elif covariance == "tied":
        if ok.any():
            scatter = sum_xx[ok].sum(axis=0) - np.einsum(
                "k,ki,kj->ij", sum_w[ok], means[ok], means[ok]
            )
            cov = scatter / sum_w[ok].sum()
            cov = 0.5 * (cov + cov.T) + cov_prior_weight * np.eye(D)
            cov, low = _floor_eigenvalues(cov[None], cov_floor)
            cov = cov[0]
            floored = [-1] if low[0] else []
        else:
            cov = previous.cov
    else:
        var = sum_xx / safe_w[:, None] - means**2
        if covariance == "spherical":
            var = var.mean(axis=1)
        var = var + cov_prior_weight
        low = var < cov_floor
        var = np.maximum(var, cov_floor)
        low = low.reshape(K, -1).any(axis=1)
        floored = [int(k) for k in np.flatnonzero(low & ok)]
        cov = np.where(ok if covariance == "spherical" else ok[:, None], var, previous.cov)

    empty = np.flatnonzero(~ok & ~(False if known_empty is None else known_empty))
    if empty.size:
        where = "; ".join(label(k) or "the only Gaussian" for k in empty[:5])
        more = f" and {empty.size - 5} more" if empty.size > 5 else ""
        warnings.warn(
            DegenerateEMWarning(
                f"EM for '{child}': no expected data for {where}{more}; "
                "kept the previous mean and covariance",
                child,
            ),
            stacklevel=4,  # m_step <- _fit_gaussians <- maximize <- the caller
        )
    if floored:
        where = (
            "the tied covariance"
            if floored == [-1]
            else "; ".join(label(k) or "the only Gaussian" for k in floored[:5])
        )
        warnings.warn(
            DegenerateEMWarning(
                f"EM for '{child}': singular or near-singular covariance ({where}); "
                f"variances / eigenvalues raised to cov_floor = {cov_floor:g}",
                child,
            ),
            stacklevel=4,  # m_step <- _fit_gaussians <- maximize <- the caller
        )
    return Gaussians(means, cov, covariance)


def _floor_eigenvalues(cov: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Raise eigenvalues of each (D, D) matrix below ``floor`` to it; which were raised.

    Matrices already above the floor are returned untouched (bit for bit), so a
    reference such as ``Sigma_ML + 0.01 I`` is reproduced exactly.
    """
    eig = np.linalg.eigvalsh(cov)
    low = ~(eig.min(axis=1) >= floor)  # NaN counts as low
    if low.any():
        bad = np.nan_to_num(cov[low], nan=0.0, posinf=0.0, neginf=0.0)
        w, v = np.linalg.eigh(bad)
        fixed = (v * np.maximum(w, floor)[:, None, :]) @ np.swapaxes(v, 1, 2)
        cov = cov.copy()
        cov[low] = 0.5 * (fixed + np.swapaxes(fixed, 1, 2))
    return cov, low


# ---------------------------------------------------------------------- initialisation
def data_spread(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NaN-aware mean (D,) and a positive-definite covariance (D, D) of the rows of ``x``.

    The covariance is the pairwise-complete one (each entry over the rows where both
    components are observed), projected to positive definite by raising its
    eigenvalues to 1e-3 of the mean variance: a broad, safe starting point for EM.
    """
    observed = ~np.isnan(x)
    D = x.shape[1]
    counts = observed.sum(axis=0)
    mean = _column_means(x)
    xc = np.where(observed, x - mean, 0.0)
    o = observed.astype(float)
    pairs = o.T @ o
    cov = (xc.T @ xc) / np.maximum(pairs - 1.0, 1.0)
    var = np.diagonal(cov).copy()
    var[counts < 2] = 1.0
    scale = float(var[var > 0].mean()) if np.any(var > 0) else 1.0
    var = np.where(var > 0, var, scale)
    np.fill_diagonal(cov, var)
    cov, _ = _floor_eigenvalues(0.5 * (cov + cov.T)[None], 1e-3 * scale)
    return mean, cov[0].reshape(D, D)


def _column_means(x: np.ndarray) -> np.ndarray:
    """Means of the observed entries per column (D,); 0 for a column never observed."""
    observed = ~np.isnan(x)
    counts = observed.sum(axis=0)
    return np.where(observed, x, 0.0).sum(axis=0) / np.maximum(counts, 1)


def kmeans_pp(x: np.ndarray, n_centres: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding: ``n_centres`` data rows (D,), each drawn with probability
    proportional to its squared distance from the centres chosen so far (Arthur and
    Vassilvitskii 2007).  Missing components are filled with the column means first.

    Parameters
    ----------
    x : ndarray, shape (N, D), N >= 1
    """
    filled = np.where(np.isnan(x), _column_means(x), x)
    centres = [filled[rng.integers(len(filled))]]
    dist = ((filled - centres[0]) ** 2).sum(axis=1)
    for _ in range(1, n_centres):
        total = dist.sum()
        if total > 0:
            idx = rng.choice(len(filled), p=dist / total)
        else:
            idx = rng.integers(len(filled))
        centres.append(filled[idx])
        dist = np.minimum(dist, ((filled - filled[idx]) ** 2).sum(axis=1))
    return np.array(centres)


def observed_rows(values, dim: int, child: str) -> np.ndarray | None:
    """The rows of ``values`` with at least one observed component, or None."""
    if values is None:
        return None
    x = as_values(values, dim, child)
    x = x[~np.isnan(x).all(axis=1)]
    return x if len(x) else None


def covariance_from_matrix(cov: np.ndarray, covariance: str, prefix: tuple[int, ...]) -> np.ndarray:
    """A (D, D) starting covariance in the storage of ``covariance`` for prod(prefix)."""
    D = cov.shape[0]
    if covariance == "tied":
        return cov
    if covariance == "full":
        return np.broadcast_to(cov, prefix + (D, D)).copy()
    if covariance == "diag":
        return np.broadcast_to(np.diagonal(cov), prefix + (D,)).copy()
    return np.full(prefix, float(np.diagonal(cov).mean()))


def node_dim(child: str, node: Mapping[str, Any], x: np.ndarray | None) -> int:
    """The node's declared ``dim``, else the data's (N, D) or 1 for (N,) values."""
    dim = node.get("dim")
    if dim is None:
        if x is None:
            raise ParameterError(f"node '{child}' needs 'dim'")
        return int(x.shape[1]) if x.ndim == 2 else 1
    try:
        dim = int(dim)
    except (TypeError, ValueError):
        raise ParameterError(f"dim of '{child}' must be a positive integer (got {dim!r})") from None
    if dim < 1:
        raise ParameterError(f"dim of '{child}' must be a positive integer (got {dim})")
    return dim


def resolve_covariance(child: str, data: Mapping[str, Any], node: Mapping[str, Any]) -> str:
    """The covariance type from the cpd mapping and/or the node declaration (must agree)."""
    in_cpd, in_node = data.get("covariance"), node.get("covariance")
    if in_cpd is not None and in_node is not None and in_cpd != in_node:
        raise ParameterError(
            f"covariance of '{child}': the node declares {in_node!r} but its cpd says {in_cpd!r}"
        )
    return check_covariance_type(in_cpd or in_node or "full", child)


def resolve_dof(child: str, data: Mapping[str, Any], node: Mapping[str, Any]) -> float | None:
    """The Student t's degrees of freedom from the cpd mapping and/or the node
    declaration (must agree); None for Gaussians."""
    in_cpd, in_node = check_dof(data.get("dof"), child), check_dof(node.get("dof"), child)
    if in_cpd is not None and in_node is not None and in_cpd != in_node:
        raise ParameterError(
            f"dof of '{child}': the node declares {in_node:g} but its cpd says {in_cpd:g}",
            key="dof",
        )
    return in_cpd if in_cpd is not None else in_node


def check_keys(
    child: str, data: Mapping[str, Any], required: Sequence[str], allowed: Sequence[str]
):
    """Raise for a missing or unknown key of a cpd mapping."""
    for key in required:
        if key not in data:
            raise ParameterError(f"cpd of '{child}' needs '{key}'")
    for key in data:
        if key not in allowed:
            raise ParameterError(
                f"cpd of '{child}': unknown key {key!r} (expected {', '.join(allowed)})"
            )


# ---------------------------------------------------------------------- shared CPD plumbing
#: Prior keys of every Gaussian-family CPD and their defaults: ``cov_prior_weight`` times
#: the identity is added to each ML covariance (BNT's default is 0.01; ours 0), then
#: variances / eigenvalues are floored at ``cov_floor``.
GAUSSIAN_PRIOR_KEYS: dict[str, float] = {"cov_prior_weight": 0.0, "cov_floor": 1e-6}


class GaussianFamilyCPD(CPD):
    """What :class:`~dbn.cpds.gaussian.GaussianCPD` and :class:`~dbn.cpds.gmm.GMMCPD`
    share: K = prod(prefix) Gaussians over the child, prefix (P,) or (P, M).

    A subclass sets ``_ARRAYS`` (its spec's array keys, which are also its attribute
    names, in constructor order) and ``PRIOR_KEYS``, and implements
    :meth:`log_likelihood`, :meth:`sample`, :meth:`maximize`, :meth:`_responsibilities`
    and :meth:`_initial_arrays`.

    Heavy tails: with ``dof`` = nu (a number > 0; None, the default, for Gaussians)
    every Gaussian N(mu, Sigma) becomes a multivariate Student t with location mu,
    scale matrix Sigma and nu degrees of freedom (:func:`student_t_log_pdf`), fitted by
    ECM with nu fixed (:func:`t_moments`, :func:`t_to_gaussian_stats`).  The covariance
    types, the prior and missing values mean what they mean for Gaussians (Sigma is the
    scale; the covariance of the t is nu / (nu - 2) Sigma for nu > 2).
    """

    discrete = False
    node_options = ("covariance", "dof")
    _ARRAYS: ClassVar[tuple[str, ...]] = ("mean", "cov")
    PRIOR_KEYS: ClassVar[dict[str, float]] = GAUSSIAN_PRIOR_KEYS

    @classmethod
    def check_options(cls, options, child):
        """``covariance`` one of :data:`COVARIANCE_TYPES` (default full, not recorded);
        ``dof`` a number > 0 (:func:`check_dof`) or null."""
        out = dict(options)
        if "dof" in out:
            out["dof"] = check_dof(out["dof"], child)
        cov = out.get("covariance", "full")
        if not isinstance(cov, str) or cov not in COVARIANCE_TYPES:
            raise ParameterError(
                f"expected {', '.join(COVARIANCE_TYPES[:-1])} or {COVARIANCE_TYPES[-1]}, "
                f"got {cov!r}",
                key="covariance",
            )
        return out

    def _setup(self, prefix: tuple[int, ...], mean, cov, covariance: str, prior, dof=None) -> None:
        self.dof = check_dof(dof, self.child)
        self._prefix = tuple(int(p) for p in prefix)
        self._label = labeler(self._prefix, bool(self.parents))
        self._g = parse_gaussians(mean, cov, covariance, self._prefix, self.child, self._label)
        self.prior = parse_prior(prior, self.child, self.PRIOR_KEYS)

    def _replace(self, **attrs: Any):
        """A copy with some attributes replaced (CPDs are immutable values)."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.__dict__.update(attrs)
        return new

    # ------------------------------------------------------------------ views
    @property
    def covariance(self) -> str:
        return self._g.covariance

    @property
    def dim(self) -> int:
        return self._g.dim

    @property
    def mean(self) -> np.ndarray:
        """prefix + (D,): (P, D), or (P, M, D) for a mixture."""
        return self._g.means.reshape(self._prefix + (self.dim,))

    @property
    def cov(self) -> np.ndarray:
        """In the storage of the covariance type: prefix + (D, D) full, prefix + (D,)
        diag, prefix spherical, or (D, D) tied."""
        if self.covariance == "tied":
            return self._g.cov
        return self._g.cov.reshape(self._prefix + self._g.cov.shape[1:])

    def covariance_matrices(self) -> np.ndarray:
        """Every covariance as a matrix, prefix + (D, D), whatever the type."""
        return np.array(self._g.matrices()).reshape(self._prefix + (self.dim, self.dim))

    def _values(self, values) -> np.ndarray:
        return as_values(values, self.dim, self.child)

    # ------------------------------------------------------------------ learning
    def init_stats(self) -> dict[str, np.ndarray]:
        """Zero statistics (:func:`zero_stats`); with ``dof`` also ``sum_u``, prefix, the
        expected counts weighted by the latent precisions (:func:`t_moments`)."""
        out = zero_stats(self._prefix, self.dim, self.covariance)
        if self.dof is not None:
            out["sum_u"] = np.zeros(self._prefix)
        return out

    def _log_densities(self, g: Gaussians, x: np.ndarray) -> np.ndarray:
        """log-densities (N, K) of the rows under the components ``g``: Gaussian, or
        Student t with ``dof`` degrees of freedom."""
        return g.log_pdf(x) if self.dof is None else student_t_log_pdf(g, x, self.dof)

    def _moments(self, g: Gaussians, x: np.ndarray, resp: np.ndarray) -> dict[str, np.ndarray]:
        """The E-step's statistics of the components ``g`` (K', ...) given their
        responsibilities (N, K'), keyed as :meth:`init_stats`."""
        if self.dof is not None:
            return t_moments(g, x, resp, self.dof)
        return dict(zip(("sum_w", "sum_x", "sum_xx"), g.expected_moments(x, resp), strict=True))

    def _responsibilities(self, x: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Posterior weight (N, K) of each Gaussian per row, given q (N, P)."""
        raise NotImplementedError

    def accumulate(self, stats, family_marginal, values=None, weight=None):
        """``stats`` plus the expected statistics of N observations.

        Parameters
        ----------
        stats : dict
            As from :meth:`init_stats`.
        family_marginal : ndarray, shape (N, P)
            Posterior over the parent configurations for each row.
        values : ndarray, shape (N, D)
            Observations, NaN for a missing component: those are filled by their
            conditional expectations (the exact E-step, Little and Rubin 2002, 11.2).
            None (the node was never observed) adds nothing: unobserved rows carry no
            information on the parameters.
        weight : float or ndarray (N,), optional
            Row weights (default 1).
        """
        if values is None:
            return {k: np.array(v, dtype=float) for k, v in stats.items()}
        x = self._values(values)
        q = row_weights(family_marginal, len(x), self.n_parent_configs, weight, self.child)
        moments = self._moments(self._g, x, self._responsibilities(x, q))
        return {
            key: stats[key] + m.reshape(self._prefix + m.shape[1:]) for key, m in moments.items()
        }

    def _fit_gaussians(self, stats, prior) -> tuple[dict[str, float], Gaussians]:
        """The prior in force (defaults filled in) and the M-step's Gaussians."""
        p = prior_values(
            parse_prior(self.with_prior(prior), self.child, self.PRIOR_KEYS), self.PRIOR_KEYS
        )
        K = self._g.n
        sum_w = np.reshape(stats["sum_w"], K)
        sum_x = np.reshape(stats["sum_x"], (K, self.dim))
        sum_xx = np.reshape(stats["sum_xx"], (K,) + np.shape(stats["sum_xx"])[len(self._prefix) :])
        if self.dof is not None:
            sum_x, sum_xx = t_to_gaussian_stats(
                sum_w, np.reshape(stats["sum_u"], K), sum_x, sum_xx, self.covariance
            )
        g = m_step(
            self._g,
            sum_w,
            sum_x,
            sum_xx,
            p["cov_prior_weight"],
            p["cov_floor"],
            self.child,
            self._label,
            self._unreachable(),
        )
        return p, g

    def _unreachable(self) -> np.ndarray | None:
        """Gaussians that can get no data (K,) bool, or None (see :func:`m_step`)."""
        return None

    # ------------------------------------------------------------------ data
    def to_dict(self) -> dict[str, Any]:
        """``_ARRAYS`` as plain lists (no leading P axis when P = 1), ``covariance``, and
        ``dof`` / ``prior`` / ``frozen`` when not the defaults."""
        out: dict[str, Any] = {}
        for key in self._ARRAYS:
            arr = getattr(self, key)
            tied = key == "cov" and self.covariance == "tied"
            out[key] = arr.tolist() if tied else squeeze_configs(arr, self.n_parent_configs)
        out["covariance"] = self.covariance
        if self.dof is not None:
            out["dof"] = self.dof
        if self.prior is not None:
            out["prior"] = dict(self.prior)
        if self.frozen:
            out["frozen"] = True
        return out

    @classmethod
    def from_dict(cls, data, child, parents=(), parent_cards=(), **node):
        """Build from a spec's ``cpd:`` mapping (the array keys, ``covariance``, ``dof``,
        ``prior``, ``frozen``).  The node's declared ``dim``, ``covariance`` and ``dof``
        must agree with it."""
        check_keys(child, data, cls._ARRAYS, cls._ARRAYS + ("covariance", "dof", "prior", "frozen"))
        cpd = cls(
            child,
            *(data[key] for key in cls._ARRAYS),
            parents,
            parent_cards,
            covariance=resolve_covariance(child, data, node),
            prior=data.get("prior", node.get("prior")),
            frozen=boolean(data.get("frozen", False), "frozen"),
            dof=resolve_dof(child, data, node),
        )
        if node.get("dim") is not None and node_dim(child, node, None) != cpd.dim:
            raise ParameterError(
                f"mean of '{child}' has dimension {cpd.dim} but the node declares "
                f"dim: {node['dim']}"
            )
        return cpd

    @classmethod
    def initialize(cls, child, parents, parent_cards, rng, values=None, **node):
        """A starting CPD for EM from the spread of ``values`` (N, D) (see
        :meth:`_initial_arrays`); without data, means drawn from N(0, I) and identity
        covariances.

        ``node`` gives ``dim`` (else taken from ``values``), ``covariance`` (default
        full), ``dof`` (default None: Gaussian), ``prior``, and for a mixture
        ``components``.  Reproducible for a given
        ``rng``.
        """
        covariance = check_covariance_type(node.get("covariance") or "full", child)
        P = int(np.prod(parent_cards, dtype=np.int64)) if len(parent_cards) else 1
        x = None if values is None else np.asarray(values, dtype=float)
        dim = node_dim(child, node, x)
        x = observed_rows(x, dim, child)
        arrays = cls._initial_arrays(child, P, dim, x, rng, covariance, node)
        return cls(
            child,
            *arrays,
            parents,
            parent_cards,
            covariance=covariance,
            prior=node.get("prior"),
            dof=node.get("dof"),
        )

    @classmethod
    def _initial_arrays(cls, child, P, dim, x, rng, covariance, node) -> tuple:
        """The constructor's arrays (``_ARRAYS`` order) for :meth:`initialize`; ``x`` is
        the rows with some observed component, or None."""
        raise NotImplementedError
