"""Gaussian-mixture CPD: a mixture of M Gaussians per configuration of the discrete parents.

p(x | parents = p) = sum_m w[p, m] N(x; mu[p, m], Sigma[p, m]).  The mixture component
is a hidden discrete variable, as in BNT and in the paper; here it is summed out inside
the CPD (log-sum-exp) for inference, and recovered as responsibilities in
:meth:`GMMCPD.accumulate`, so it adds nothing to the junction tree's cliques.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import ParameterError
from ..validate import count
from . import _gaussian_math as gm
from .base import DegenerateEMWarning, register_cpd

__all__ = ["GMMCPD"]

_ROW_TOL = 1e-6


def _same_rows(x: np.ndarray, kept: np.ndarray) -> bool:
    """Whether the rows x are bit for bit the memo's (NaN included): one comparison
    pass, several times cheaper than a digest of the rows, and exact."""
    if x.shape != kept.shape:
        return False
    a = np.ascontiguousarray(x).view(np.uint64)
    return bool(np.array_equal(a, kept.view(np.uint64)))


#: The Gaussian prior keys plus ``weight_prior``, a Dirichlet pseudo-count added to every
#: component's expected count in the M-step of the weights.
GMM_PRIOR_KEYS = {**gm.GAUSSIAN_PRIOR_KEYS, "weight_prior": 0.0}


def _parse_weights(weights, n_configs: int, child: str) -> np.ndarray:
    try:
        w = np.array(weights, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ParameterError(f"weights of '{child}' are not numeric: {exc}") from None
    if w.ndim == 1 and n_configs == 1:
        w = w[None]
    if w.ndim != 2 or w.shape[0] != n_configs or w.shape[1] < 1:
        raise ParameterError(
            f"weights of '{child}' have shape {w.shape}, expected ({n_configs}, M): one row "
            "of mixture weights per parent configuration"
        )
    bad = np.argwhere(~np.isfinite(w) | (w < 0))
    if bad.size:
        p, m = (int(i) for i in bad[0])
        raise ParameterError(
            f"weights of '{child}': entry [{p}, {m}] = {w[p, m]} is negative or not finite"
        )
    sums = w.sum(axis=1)
    bad_rows = np.flatnonzero(np.abs(sums - 1.0) > _ROW_TOL)
    if bad_rows.size:
        raise ParameterError(
            f"weights of '{child}': rows must sum to 1 (row {int(bad_rows[0])} sums to "
            f"{sums[bad_rows[0]]:.6g}; {bad_rows.size} bad rows)"
        )
    return w / sums[:, None]


@register_cpd
class GMMCPD(gm.GaussianFamilyCPD):
    """p(x | parents = p) = sum_m ``weights[p, m]`` N(x; ``mean[p, m]``, Sigma_pm).

    Parameters
    ----------
    child : str
    weights : array_like, shape (P, M)
        Mixture weights per parent configuration (rows sum to 1); (M,) when P = 1.
    mean : array_like, shape (P, M, D)
        (M, D) when P = 1.
    cov : array_like
        ``full``: (P, M, D, D).  ``diag``: (P, M, D) variances or (P, M, D, D) diagonal
        matrices.  ``spherical``: (P, M) variances or (P, M, D, D) scaled identities.
        ``tied``: one (D, D) matrix shared by every component of every parent
        configuration (sklearn's and hmmlearn's meaning), or (P, M, D, D) identical
        matrices.  The leading P axis may be left out when P = 1.
    parents, parent_cards : sequences
        Discrete parents and their cardinalities.
    covariance : {"full", "diag", "spherical", "tied"}
    prior : mapping, optional
        ``cov_prior_weight`` (default 0; BNT uses 0.01) and ``cov_floor`` (default 1e-6)
        as for :class:`~dbn.cpds.gaussian.GaussianCPD`; ``weight_prior`` (default 0): a
        Dirichlet pseudo-count added to each component's expected count.
    frozen : bool
        Not trained by EM.
    dof : float, optional
        Degrees of freedom nu > 0: every component a multivariate Student t with
        location ``mean[p, m]`` and scale matrix Sigma_pm (a mixture of t's, Peel and
        McLachlan 2000).  None (default): Gaussian components.

    Attributes
    ----------
    weights : ndarray (P, M)
    mean : ndarray (P, M, D)
    cov : ndarray
        (P, M, D, D) full, (P, M, D) diag, (P, M) spherical, or (D, D) tied.
    dim, n_components : int
    dof : float or None

    Raises
    ------
    ParameterError
        Bad shapes, weights that are negative or do not sum to 1, and the covariance
        errors of the Gaussian CPD.

    Notes
    -----
    Expected sufficient statistics (:meth:`init_stats`): ``sum_w`` (P, M), ``sum_x``
    (P, M, D), ``sum_xx`` (P, M, D, D) for full/tied or (P, M, D) for diag/spherical.
    EM is Bishop's (PRML section 9.2.2) with the E-step for missing components of Little
    and Rubin (2002, section 11.2), per component.  With ``dof``: also ``sum_u`` (P, M),
    and ``sum_x`` / ``sum_xx`` weighted by the latent precisions, the ECM of Peel and
    McLachlan (2000, section 5) with nu fixed.
    """

    type_name = "gmm"
    has_latent = True
    node_options = ("components", "covariance", "dof")
    _ARRAYS = ("weights", "mean", "cov")
    PRIOR_KEYS = GMM_PRIOR_KEYS

    def __init__(
        self,
        child: str,
        weights,
        mean,
        cov,
        parents: Sequence[str] = (),
        parent_cards: Sequence[int] = (),
        covariance: str = "full",
        prior: Mapping[str, float] | None = None,
        frozen: bool = False,
        dof: float | None = None,
    ):
        super().__init__(child, parents, parent_cards, frozen)
        w = _parse_weights(weights, self.n_parent_configs, self.child)
        self._setup(w.shape, mean, cov, covariance, prior, dof)
        w.flags.writeable = False
        self.weights = w

    @property
    def n_components(self) -> int:
        return self._prefix[1]

    # ------------------------------------------------------------------ inference
    #: :meth:`log_likelihood` evaluates a subset of the parent configurations on request
    evaluates_subsets = True
    #: :meth:`log_likelihood` hands out a copy of its memo
    log_likelihood_fresh = True

    def _log_joint(self, x: np.ndarray, configs: np.ndarray | None = None):
        """log w_pm + log N(x_n | p, m), (N, C, M), and its log-sum-exp over m, (N, C),
        over the parent configurations ``configs`` (C of them, increasing; None: all P).

        The last result is remembered: an E-step evaluates the same rows twice (the
        likelihood factors of inference, then the responsibilities of
        :meth:`accumulate`), and the component log-densities are most of its cost.
        The memo holds a copy of the rows (compared bit for bit), the configurations,
        and the very parameter objects it was computed with (so a CPD from
        :meth:`maximize`, which copies the attributes but not those objects, never
        reads a stale one)."""
        key = None if configs is None else configs.tobytes()
        memo = self.__dict__.get("_memo")
        if (
            memo is not None
            and memo[0] == key
            and memo[1] is self._g
            and memo[2] is self.weights
            and _same_rows(x, memo[5])
        ):
            return memo[3], memo[4]
        joint, total = self._compute_log_joint(x, configs)
        joint.flags.writeable = False
        total.flags.writeable = False
        rows = np.array(x, dtype=float, order="C")  # the caller may change its array
        rows.flags.writeable = False
        self.__dict__["_memo"] = (key, self._g, self.weights, joint, total, rows)
        return joint, total

    def _memo_configs(self, x: np.ndarray) -> np.ndarray | None | bool:
        """The memo's configurations (None: all) when it holds the rows ``x`` under
        the current parameters; False when it does not."""
        memo = self.__dict__.get("_memo")
        if memo is None or memo[1] is not self._g or memo[2] is not self.weights:
            return False
        if not _same_rows(x, memo[5]):
            return False
        return None if memo[0] is None else np.frombuffer(memo[0], dtype=np.int64)

    def _components(self, configs: np.ndarray) -> np.ndarray:
        """Flat indices (C M,) of the Gaussians of the parent configurations ``configs``."""
        M = self.n_components
        return (configs[:, None] * M + np.arange(M)).reshape(-1)

    def _log_pdf(self, x: np.ndarray, configs: np.ndarray | None) -> np.ndarray:
        """log N(x_n,o | p, m) (N, C M) over ``configs`` (None: every one).  Diagonal
        covariances: the columns of the full evaluation's terms (the same arithmetic,
        so the same numbers); others: the full evaluation, sliced.  With ``dof``: the
        Student t's, of the configurations' components alone."""
        if self.dof is not None:
            g = self._g if configs is None else self._sub_gaussians(self._components(configs))
            return self._log_densities(g, x)
        if configs is None:
            return self._g.log_pdf(x)
        comp = self._components(configs)
        if self.covariance not in ("diag", "spherical"):
            return self._g.log_pdf(x)[:, comp]
        centre, inv_t, mu_inv_t, const_t = self._g._diag_terms()
        observed = ~np.isnan(x)
        x0 = np.where(observed, x - centre, 0.0)
        quad = (
            (x0 * x0) @ inv_t[:, comp]
            - 2.0 * (x0 @ mu_inv_t[:, comp])
            + observed.astype(float) @ const_t[:, comp]
        )
        return -0.5 * quad

    def _compute_log_joint(self, x: np.ndarray, configs: np.ndarray | None = None):
        # log w once per weights object (it is immutable; the online step asks per row)
        cached = self.__dict__.get("_log_w")
        if cached is None or cached[0] is not self.weights:
            with np.errstate(divide="ignore"):
                cached = (self.weights, np.log(self.weights))
            self.__dict__["_log_w"] = cached
        log_w = cached[1] if configs is None else cached[1][configs]
        C = self.n_parent_configs if configs is None else len(configs)
        joint = self._log_pdf(x, configs).reshape((len(x), C, self.n_components)) + log_w
        # log-sum-exp over the (few) components as slab operations: numpy's reductions
        # over a short last axis are several times slower
        peak = joint[:, :, 0].copy()
        for m in range(1, self.n_components):
            np.maximum(peak, joint[:, :, m], out=peak)
        peak[~np.isfinite(peak)] = 0.0
        mass = np.zeros_like(peak)
        for m in range(self.n_components):
            mass += np.exp(joint[:, :, m] - peak)
        total = peak + np.log(mass)
        # a wholly missing row has likelihood exactly 1 (the weights sum to 1 only to
        # round-off)
        total[np.isnan(x).all(axis=1)] = 0.0
        return joint, total

    def log_likelihood(self, values: np.ndarray, configs: np.ndarray | None = None) -> np.ndarray:
        """log sum_m w_pm N(x_n; mu_pm, Sigma_pm) over the observed components, (N, P),
        or (N, C) over the parent configurations ``configs`` (increasing flat indices)
        only: where the others cannot occur (a chain's unreachable states), their
        Gaussians need not be evaluated.

        Parameters
        ----------
        values : ndarray, shape (N, D)
            NaN marks a missing component; a wholly missing row gives 0.
        configs : ndarray (C,) of int, optional
        """
        if configs is not None:
            configs = np.asarray(configs, dtype=np.int64)
        return self._log_joint(self._values(values), configs)[1].copy()

    def sample(self, parent_config: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One draw per parent configuration index (N,): a component, then a Gaussian
        (a Student t with ``dof``)."""
        parent_config = np.asarray(parent_config, dtype=np.int64).reshape(-1)
        cum = np.cumsum(self.weights, axis=1)[parent_config]
        u = rng.random(len(parent_config)) * cum[:, -1]
        m = np.minimum((cum <= u[:, None]).sum(axis=1), self.n_components - 1)
        k = parent_config * self.n_components + m
        if self.dof is not None:
            return gm.student_t_sample(self._g, k, self.dof, rng)
        return self._g.sample(k, rng)

    # ------------------------------------------------------------------ learning
    def accumulate(self, stats, family_marginal, values=None, weight=None):
        """``stats`` plus the expected statistics of N observations.

        Each row's weight q_n(p) on parent configuration p is shared among that
        configuration's components by their responsibilities (Bishop PRML eq. 9.23),
        and each component's moments are taken as for one Gaussian, missing entries
        filled by their conditional expectations (Little and Rubin 2002, 11.2).

        Only the parent configurations some row gives posterior mass to are evaluated
        (the others add exactly nothing): with a grammar most (task, primitive) pairs
        are unreachable.  When the memo holds these rows over a superset of them (the
        E-step's likelihoods), that superset is used, and nothing is recomputed.

        Parameters
        ----------
        stats : mapping str -> ndarray
            Statistics so far, as from :meth:`init_stats` (shapes as in Returns).
        family_marginal : ndarray, shape (N, P)
            Posterior over the parent configurations for each row (any shape of N * P
            entries is read as (N, P)).
        values : ndarray, shape (N, D), optional
            Observations, NaN for a missing component; (N,) when D = 1.  None (the
            node was never observed) adds nothing: ``stats`` is returned as a copy.
        weight : float or ndarray (N,), optional
            Row weights (default 1).

        Returns
        -------
        dict str -> ndarray
            New statistics (``stats`` is not modified): ``sum_w`` (P, M) expected
            counts, ``sum_x`` (P, M, D) weighted sums, and ``sum_xx`` weighted second
            moments, (P, M, D, D) outer products for ``full`` and ``tied``, (P, M, D)
            squares for ``diag`` and ``spherical``.

        Raises
        ------
        EvidenceError
            If ``values`` is not (N, D) or holds infinities, ``family_marginal`` does
            not have N * P entries, ``weight`` is not scalar or (N,), or their product
            is negative or not finite.
        """
        if values is None:
            return super().accumulate(stats, family_marginal, values, weight)
        x = self._values(values)
        q = gm.row_weights(family_marginal, len(x), self.n_parent_configs, weight, self.child)
        configs = np.flatnonzero(q.any(axis=0))
        memo = self._memo_configs(x)
        if memo is not False and (memo is None or np.isin(configs, memo).all()):
            configs = memo
        elif len(configs) == self.n_parent_configs:
            configs = None
        if configs is None:
            return super().accumulate(stats, family_marginal, values, weight)
        joint, total = self._log_joint(x, configs)
        resp = q[:, configs, None] * np.exp(joint - total[:, :, None])
        comp = self._components(configs)
        sub = self._sub_gaussians(comp)
        moments = self._moments(sub, x, resp.reshape(len(x), -1))
        out = {}
        for key, m in moments.items():
            full = np.zeros((self._g.n, *m.shape[1:]))
            full[comp] = m
            out[key] = stats[key] + full.reshape(self._prefix + m.shape[1:])
        return out

    def _sub_gaussians(self, comp: np.ndarray) -> gm.Gaussians:
        """The Gaussians ``comp`` alone (their moments are those of the full set's),
        remembered per set of indices for these parameters."""
        key = comp.tobytes()
        cache = self.__dict__.get("_subs")
        if cache is None or cache[0] is not self._g:
            cache = (self._g, {})
            self.__dict__["_subs"] = cache
        if key not in cache[1]:
            g = self._g
            cov = g.cov if g.covariance == "tied" else g.cov[comp]
            if len(cache[1]) >= 4:
                cache[1].clear()
            cache[1][key] = gm.Gaussians(g.means[comp], cov, g.covariance)
        return cache[1][key]

    def _responsibilities(self, x: np.ndarray, q: np.ndarray) -> np.ndarray:
        """q_n(p) w_pm N(x_n,o | p, m) / sum_m' w_pm' N(x_n,o | p, m') on the observed
        components o of each row (Bishop PRML eq. 9.23), shape (N, P * M)."""
        joint, total = self._log_joint(x)
        return (q[:, :, None] * np.exp(joint - total[:, :, None])).reshape(len(x), self._g.n)

    def _unreachable(self) -> np.ndarray:
        # a component of weight exactly 0 has zero responsibility for ever
        return (self.weights == 0).reshape(-1)

    def maximize(self, stats, prior=None) -> GMMCPD:
        """Weights from the expected counts (plus ``weight_prior``), and each component's
        weighted ML mean and covariance, regularised (see the class).

        A component without expected data keeps its mean and covariance, a parent
        configuration without any keeps its weights; both are reported with a
        :class:`~dbn.cpds.base.DegenerateEMWarning`.
        """
        if self.frozen:
            return self
        p, g = self._fit_gaussians(stats, prior)
        counts = np.reshape(stats["sum_w"], self._prefix) + p["weight_prior"]
        totals = counts.sum(axis=1)
        empty = ~(totals > gm.EMPTY_WEIGHT)
        new_w = counts / np.where(empty, 1.0, totals)[:, None]
        weights = np.where(empty[:, None], self.weights, new_w)
        if empty.any() and self.n_components > 1:
            warnings.warn(
                DegenerateEMWarning(
                    f"EM for '{self.child}': no expected data for parent configuration(s) "
                    f"{np.flatnonzero(empty)[:10].tolist()}; kept their mixture weights",
                    self.child,
                ),
                stacklevel=2,
            )
        weights.flags.writeable = False
        return self._replace(weights=weights, _g=g)

    # ------------------------------------------------------------------ data
    @classmethod
    def check_options(cls, options, child):
        """``covariance`` as for a Gaussian; ``components`` a positive integer, recorded
        (default 1)."""
        out = super().check_options(options, child)
        out["components"] = count(out.get("components", 1), "components")
        return out

    @classmethod
    def from_dict(cls, data, child, parents=(), parent_cards=(), **node) -> GMMCPD:
        """Build from a spec's ``cpd:`` mapping (keys weights, mean, cov, covariance, prior,
        frozen).  The node's declared ``dim``, ``components`` and ``covariance`` must
        agree with the arrays."""
        cpd = super().from_dict(data, child, parents, parent_cards, **node)
        if node.get("components") is not None and node["components"] != cpd.n_components:
            raise ParameterError(
                f"weights of '{child}' have {cpd.n_components} components but the node "
                f"declares components: {node['components']}"
            )
        return cpd

    @classmethod
    def _initial_arrays(cls, child, P, dim, x, rng, covariance, node):
        """Uniform weights over ``node['components']`` (default 1); the M means of each
        parent configuration seeded k-means++ style from the data rows; every
        covariance the data's."""
        M = int(node.get("components") or 1)
        if M < 1:
            raise ParameterError(f"components of '{child}' must be >= 1 (got {M})")
        weights = np.full((P, M), 1.0 / M)
        if x is None:
            cov = gm.covariance_from_matrix(np.eye(dim), covariance, (P, M))
            return weights, rng.standard_normal((P, M, dim)), cov
        _, cov = gm.data_spread(x)
        if len(x) > 5000:  # seeding needs the spread, not every row
            x = x[rng.choice(len(x), size=5000, replace=False)]
        mean = np.stack([gm.kmeans_pp(x, M, rng) for _ in range(P)])
        return weights, mean, gm.covariance_from_matrix(cov, covariance, (P, M))

    def __repr__(self) -> str:
        pa = f" | {', '.join(self.parents)}" if self.parents else ""
        t = "" if self.dof is None else f", t dof={self.dof:g}"
        return (
            f"GMMCPD({self.child}{pa}; M={self.n_components}, D={self.dim}, {self.covariance}{t})"
        )


class StackedDiagonal:
    """Many diagonal Gaussian-family CPDs (GMMs, or Gaussians as one-component
    mixtures) evaluated at once for one frame, over a fixed list of S joint states.

    For the frame's observation x_k of each node k (NaN where missing), its emission
    weight a_k and the parent configuration c_k(s) each state s gives it,

        out(s) = sum_k a_k log sum_m w_k[c, m] N(x_k,o; mu_k[c, m], v_k[c, m])

    (o: the node's observed components; a node with none adds exactly 0, as the CPDs'
    :meth:`log_likelihood` says); a node with ``dof`` has Student t components
    (:func:`~dbn.cpds._gaussian_math.student_t_log_pdf`), evaluated from the same
    stacked terms.  All nodes' components sit side by side in one
    (M, S, D) array (M the largest number of components, a node with fewer padded
    with components of weight 0; D the sum of the nodes' dimensions), so a frame is a
    handful of numpy calls whatever the number of nodes: the online step's
    likelihood, which per-node CPD calls made most of its cost.

    Parameters
    ----------
    cpds : sequence of GMMCPD or GaussianCPD, diag or spherical covariance (Gaussian or
        Student t components)
    weights : sequence of float
        Emission weights a_k.
    configs : sequence of ndarray (S,) int
        Each node's parent configuration (flat index) at every state.
    """

    def __init__(self, cpds: Sequence, weights: Sequence[float], configs: Sequence[np.ndarray]):
        dims = [c.dim for c in cpds]
        M = max(getattr(c, "n_components", 1) for c in cpds)
        S = len(configs[0]) if len(configs) else 0
        D = int(sum(dims))
        self.starts = np.cumsum([0, *dims[:-1]]).astype(np.int64)
        self.dims = np.asarray(dims)
        self.offsets = dict(zip([c.child for c in cpds], self.starts.tolist(), strict=True))
        self.dim = D
        self.a = np.asarray(weights, dtype=float)
        mean = np.zeros((M, S, D))
        inv = np.ones((M, S, D))
        lognorm = np.zeros((M, S, D))  # log(2 pi v) per component and dimension
        log_w = np.full((M, S, len(cpds)), -np.inf)
        for k, (cpd, code) in enumerate(zip(cpds, configs, strict=True)):
            m_k = getattr(cpd, "n_components", 1)
            var = cpd._g.variances().reshape(cpd.n_parent_configs, m_k, cpd.dim)[code]
            mu = cpd._g.means.reshape(cpd.n_parent_configs, m_k, cpd.dim)[code]
            cols = slice(int(self.starts[k]), int(self.starts[k]) + cpd.dim)
            mean[:m_k, :, cols] = mu.transpose(1, 0, 2)
            inv[:m_k, :, cols] = 1.0 / var.transpose(1, 0, 2)
            lognorm[:m_k, :, cols] = np.log(var.transpose(1, 0, 2)) + gm.LOG_2PI
            w = cpd.weights[code] if hasattr(cpd, "weights") else np.ones((len(code), 1))
            with np.errstate(divide="ignore"):
                log_w[:m_k, :, k] = np.log(w).T
        self.mean, self.inv, self.lognorm, self.log_w = mean, inv, lognorm, log_w
        #: (D, nodes) indicator of each node's dimensions
        self._segments = np.zeros((D, len(cpds)))
        for k, (a, d) in enumerate(zip(self.starts, dims, strict=True)):
            self._segments[a : a + d, k] = 1.0
        # Student t nodes: their columns, dimensions' indicator, log-variances (M, S,
        # columns), degrees of freedom and constants per number of observed dimensions
        t_nodes = [k for k, c in enumerate(cpds) if c.dof is not None]
        self._t_nodes = np.asarray(t_nodes, dtype=np.int64)
        if t_nodes:
            cols = np.concatenate(
                [np.arange(self.starts[k], self.starts[k] + dims[k]) for k in t_nodes]
            )
            self._t_cols = cols
            self._t_segments = self._segments[cols][:, t_nodes]
            self._t_logvar = lognorm[:, :, cols] - gm.LOG_2PI
            self._t_nu = np.array([cpds[k].dof for k in t_nodes])
            width = max(dims[k] for k in t_nodes) + 1
            self._t_const = np.stack(
                [gm._t_constant(np.arange(width), cpds[k].dof) for k in t_nodes], axis=1
            )  # (width, T)

    @staticmethod
    def accepts(cpd) -> bool:
        """Whether a CPD can join: a Gaussian or a mixture (of Gaussians or Student t's)
        with diagonal covariances."""
        from .gaussian import GaussianCPD

        return isinstance(cpd, GMMCPD | GaussianCPD) and cpd.covariance in ("diag", "spherical")

    def log_likelihood(self, x: np.ndarray) -> np.ndarray:
        """out (S,) for the frame's stacked observation x (D,) (NaN: missing)."""
        # few numpy calls, in place: at one frame per call, their number is the cost
        missing = np.isnan(x)
        some_missing = missing.any()
        terms = x - self.mean  # (M, S, D)
        terms *= terms
        terms *= self.inv
        terms += self.lognorm
        if some_missing:
            terms[:, :, missing] = 0.0
        # the sums over each node's dimensions as one product (faster than reduceat)
        quad = terms.reshape(-1, self.dim) @ self._segments
        quad *= -0.5
        quad = quad.reshape(self.log_w.shape)
        if len(self._t_nodes):
            quad[:, :, self._t_nodes] = self._t_log_pdf(x, missing)
        quad += self.log_w  # log w + log N per component, (M, S, nodes)
        if len(quad) == 1:
            total = quad[0]
        elif len(quad) == 2:
            total = np.logaddexp(quad[0], quad[1])
        else:
            total = np.logaddexp.reduce(quad, axis=0)
        if not some_missing:
            return total @ self.a
        seen = np.add.reduceat(~missing, self.starts) > 0
        return np.where(seen, total, 0.0) @ np.where(seen, self.a, 0.0)

    def _t_log_pdf(self, x: np.ndarray, missing: np.ndarray) -> np.ndarray:
        """The Student t nodes' component log-densities (M, S, T) (nodes with no observed
        dimension give their constant for k = 0, which the caller's mask drops)."""
        cols = self._t_cols
        d = x[cols] - self.mean[:, :, cols]
        d *= d
        d *= self.inv[:, :, cols]
        logvar = self._t_logvar
        observed = ~missing[cols]
        if not observed.all():
            d[:, :, ~observed] = 0.0
            logvar = np.where(observed, logvar, 0.0)
        M, S, _ = d.shape
        maha = (d.reshape(M * S, -1) @ self._t_segments).reshape(M, S, -1)
        logdet = (logvar.reshape(M * S, -1) @ self._t_segments).reshape(M, S, -1)
        k = observed.astype(float) @ self._t_segments  # (T,) observed dimensions
        const = self._t_const[k.astype(np.int64), np.arange(len(k))]
        nu = self._t_nu
        return const - 0.5 * logdet - 0.5 * (nu + k) * np.log1p(maha / nu)
