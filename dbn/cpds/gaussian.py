"""Gaussian CPD: one multivariate normal per configuration of the discrete parents.

The conditional linear-Gaussian node of BNT (``gaussian_CPD``) without continuous
parents: p(x | parents = p) = N(x; mu_p, Sigma_p), with Sigma_p full, diagonal,
spherical, or one matrix tied over all p.  Missing components (NaN) are marginalised
exactly in inference and filled by their conditional expectations in EM.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from . import _gaussian_math as gm
from .base import register_cpd

__all__ = ["GaussianCPD"]


@register_cpd
class GaussianCPD(gm.GaussianFamilyCPD):
    """p(x | parents = p) = N(x; ``mean[p]``, Sigma_p), x in R^D.

    Parameters
    ----------
    child : str
    mean : array_like, shape (P, D)
        One mean per parent configuration (row-major over ``parents``, last fastest);
        a flat (D,) list when P = 1.
    cov : array_like
        ``full``: (P, D, D).  ``diag``: (P, D) variances or (P, D, D) diagonal matrices.
        ``spherical``: (P,) variances or (P, D, D) scaled identities.  ``tied``: (D, D)
        shared by all configurations, or (P, D, D) identical matrices.  The leading P
        axis may be left out when P = 1.
    parents, parent_cards : sequences
        Discrete parents and their cardinalities.
    covariance : {"full", "diag", "spherical", "tied"}
    prior : mapping, optional
        ``cov_prior_weight`` (default 0; BNT uses 0.01): added times the identity to
        each ML covariance; ``cov_floor`` (default 1e-6): lower bound on variances /
        eigenvalues after that.
    frozen : bool
        Not trained by EM.
    dof : float, optional
        Degrees of freedom nu > 0: each p(x | p) a multivariate Student t with location
        ``mean[p]`` and scale matrix Sigma_p instead of a Gaussian (heavier tails; see
        :class:`~dbn.cpds._gaussian_math.GaussianFamilyCPD`).  None (default): Gaussian.

    Attributes
    ----------
    mean : ndarray (P, D)
    cov : ndarray
        In the storage of the covariance type: (P, D, D), (P, D), (P,) or (D, D).
    dim : int
    dof : float or None

    Raises
    ------
    ParameterError
        Bad shapes, non-finite values, non-positive variances, covariances that are not
        symmetric positive definite, or a bad prior.

    Notes
    -----
    Expected sufficient statistics (:meth:`init_stats`): ``sum_w`` (P,), ``sum_x``
    (P, D), ``sum_xx`` (P, D, D) for full/tied or (P, D) for diag/spherical; with
    ``dof`` also ``sum_u`` (P,), and ``sum_x`` / ``sum_xx`` weighted by the latent
    precisions (ECM for the t, Liu and Rubin 1995).
    """

    type_name = "gaussian"

    def __init__(
        self,
        child: str,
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
        self._setup((self.n_parent_configs,), mean, cov, covariance, prior, dof)

    @property
    def has_latent(self) -> bool:
        """A Student t is a Gaussian scale mixture (a latent precision per row), so even
        fully observed data need EM iterations; a Gaussian does not."""
        return self.dof is not None

    #: :meth:`log_likelihood` computes a new array every call
    log_likelihood_fresh = True

    def log_likelihood(self, values: np.ndarray) -> np.ndarray:
        """log N(x_n; mu_p, Sigma_p) (or the Student t's log-density, with ``dof``) over
        the observed components of each row, (N, P).

        Parameters
        ----------
        values : ndarray, shape (N, D)
            NaN marks a missing component; a wholly missing row gives 0.
        """
        return self._log_densities(self._g, self._values(values))

    def sample(self, parent_config: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One draw per parent configuration index (N,), shape (N, D)."""
        k = np.asarray(parent_config, dtype=np.int64).reshape(-1)
        if self.dof is not None:
            return gm.student_t_sample(self._g, k, self.dof, rng)
        return self._g.sample(k, rng)

    def _responsibilities(self, x: np.ndarray, q: np.ndarray) -> np.ndarray:
        return q  # one Gaussian per parent configuration

    def maximize(self, stats, prior=None) -> GaussianCPD:
        """Weighted ML means and covariances, regularised by the prior (see the class).

        Parent configurations without expected data keep their parameters (with a
        :class:`~dbn.cpds.base.DegenerateEMWarning`).
        """
        if self.frozen:
            return self
        return self._replace(_g=self._fit_gaussians(stats, prior)[1])

    @classmethod
    def _initial_arrays(cls, child, P, dim, x, rng, covariance, node):
        """Each mean a random data row (missing components filled with column means),
        each covariance the data's."""
        if x is None:
            return rng.standard_normal((P, dim)), gm.covariance_from_matrix(
                np.eye(dim), covariance, (P,)
            )
        centre, cov = gm.data_spread(x)
        rows = np.where(np.isnan(x), centre, x)
        mean = rows[rng.choice(len(rows), size=P, replace=len(rows) < P)]
        return mean, gm.covariance_from_matrix(cov, covariance, (P,))

    def __repr__(self) -> str:
        pa = f" | {', '.join(self.parents)}" if self.parents else ""
        t = "" if self.dof is None else f", t dof={self.dof:g}"
        return f"GaussianCPD({self.child}{pa}; D={self.dim}, {self.covariance}{t})"
