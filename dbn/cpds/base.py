"""The one contract every CPD type implements (BNT's CPD methods, pomegranate's summaries).

Inference and EM call only these methods, never a concrete type:

=====================================  ==============================================
``log_likelihood(values)``              (N, P) log p(value_n | parent configuration p);
                                        missing values (NaN, or -1 for discrete) give 0
``factor(values=None)``                 the CPD as a :class:`~dbn.factor.Factor`: over the
                                        family if ``values`` is None (discrete child), or
                                        over the parents with a batch of N observations
``log_probability(values, parents)``    (N,) log p(value_n | parent configuration_n)
``sample(parents, rng)``                one draw per parent configuration
``init_stats()``                        zero expected sufficient statistics (a dict)
``accumulate(stats, marginal, ...)``    stats plus this batch's expected statistics
``maximize(stats, prior)``              the M-step: a new CPD (or ``self`` if frozen)
``to_dict()`` / ``from_dict()``         plain data for YAML specs and model files
=====================================  ==============================================

Parent configurations are flattened row-major over the parents as listed (the last
parent varies fastest): ``P = prod(parent_cards)``; a CPD with no parents has P = 1.
Sufficient statistics are dicts of arrays that add (:func:`add_stats`), so summarising
in chunks and summing equals summarising at once.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from ..errors import ParameterError
from ..factor import Factor

__all__ = [
    "CPD",
    "TYPE_ALIASES",
    "register_cpd",
    "cpd_class",
    "cpd_types",
    "node_types",
    "add_stats",
    "DegenerateEMWarning",
]


class DegenerateEMWarning(UserWarning):
    """EM met a degenerate case (empty component, singular covariance) and regularised it.

    Attributes
    ----------
    node : str or None
        The node whose CPD it was (for a summary that names nodes without parsing the
        message).
    """

    def __init__(self, message: str = "", node: str | None = None):
        super().__init__(message)
        self.node = node


_REGISTRY: dict[str, type[CPD]] = {}
#: node ``type`` names that stand for a registered type: a discrete node with a table
#: is ``type: discrete`` in a spec
TYPE_ALIASES = {"discrete": "tabular"}


def register_cpd(cls: type[CPD]) -> type[CPD]:
    """Class decorator: make ``cls`` available under its YAML ``type_name``."""
    _REGISTRY[cls.type_name] = cls
    return cls


def cpd_class(type_name: str) -> type[CPD]:
    """The CPD class registered under ``type_name`` or an alias of it
    (:data:`TYPE_ALIASES`); raises KeyError if unknown."""
    return _REGISTRY[TYPE_ALIASES.get(type_name, type_name)]


def cpd_types() -> list[str]:
    """The registered type names."""
    return sorted(_REGISTRY)


def node_types() -> list[str]:
    """Every ``type`` a spec's node may declare: the registered names and their aliases."""
    return sorted({*_REGISTRY, *TYPE_ALIASES})


def add_stats(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """Sum two sufficient-statistics dicts key by key."""
    return {k: a[k] + b[k] for k in a}


class CPD(ABC):
    """A conditional distribution of ``child`` given discrete ``parents``.

    Parameters
    ----------
    child : str
        Name of the node.
    parents : sequence of str
        Names of the discrete parents, in table order.
    parent_cards : sequence of int
        Cardinalities of the parents.
    frozen : bool
        A frozen CPD is not changed by EM.
    """

    type_name: ClassVar[str] = ""
    #: True if the child is a discrete variable (tabular, deterministic).
    discrete: ClassVar[bool] = False
    #: True if the CPD sums out a hidden variable of its own (a mixture component), so
    #: that even fully observed data need EM iterations rather than one closed-form pass.
    has_latent: ClassVar[bool] = False
    #: False if EM need not increase the likelihood with this CPD (its M-step maximises
    #: something else, e.g. a classifier's conditional likelihood): the engine then does
    #: not report a decrease as a bug.
    em_monotone: ClassVar[bool] = True
    #: the keys of a node's declaration this type reads besides ``states``/``dim``,
    #: ``prior`` and ``frozen`` (``covariance``, ``components`` ...): spec readers accept
    #: them on a node of this type and pass them to :meth:`from_dict` and
    #: :meth:`initialize` as keywords, after :meth:`check_options`
    node_options: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        child: str,
        parents: Sequence[str] = (),
        parent_cards: Sequence[int] = (),
        frozen: bool = False,
    ):
        self.child = str(child)
        self.parents = tuple(str(p) for p in parents)
        self.parent_cards = tuple(int(c) for c in parent_cards)
        if len(self.parents) != len(self.parent_cards):
            raise ParameterError(
                f"CPD of '{child}': {len(self.parents)} parents but "
                f"{len(self.parent_cards)} parent cardinalities"
            )
        self.frozen = bool(frozen)

    @property
    def n_parent_configs(self) -> int:
        # math.prod: the same integer as numpy's, without its overhead (called per frame)
        return math.prod(self.parent_cards)

    def parent_config(self, parent_values: np.ndarray) -> np.ndarray:
        """Flat parent configuration indices from an (N, n_parents) int array."""
        parent_values = np.asarray(parent_values, dtype=np.int64).reshape(-1, len(self.parents))
        if not self.parents:
            return np.zeros(len(parent_values), dtype=np.int64)
        return np.ravel_multi_index(tuple(parent_values.T), self.parent_cards)

    # ------------------------------------------------------------------ inference
    @abstractmethod
    def log_likelihood(self, values: np.ndarray) -> np.ndarray:
        """log p(values[n] | parent configuration p), shape (N, P).

        Missing observations (NaN components of a continuous vector, -1 for a discrete
        child) are marginalised: a wholly missing value gives 0 (probability 1).
        """

    def factor(self, values: np.ndarray | None = None) -> Factor:
        """The CPD as a potential.

        With ``values`` None (discrete child only): a factor over ``parents + (child,)``
        holding the table.  With N observed ``values``: a factor over the parents with
        one batch axis of length N holding the likelihoods.
        """
        if values is None:
            if not self.discrete:
                raise ParameterError(
                    f"CPD of '{self.child}': a continuous node only has a factor given its value"
                )
            table = self.table.reshape(self.parent_cards + (self.card,))
            return Factor.from_values(self.parents + (self.child,), table)
        ll = self.log_likelihood(values)
        return Factor.from_log(self.parents, ll.reshape((len(ll),) + self.parent_cards), 1)

    def log_probability(self, values: np.ndarray, parent_config: np.ndarray) -> np.ndarray:
        """log p(values[n] | parent configuration parent_config[n]), shape (N,)."""
        ll = self.log_likelihood(values)
        parent_config = np.broadcast_to(np.asarray(parent_config, dtype=np.int64), (len(ll),))
        return ll[np.arange(len(ll)), parent_config]

    @abstractmethod
    def sample(self, parent_config: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One draw per entry of ``parent_config`` (N,): shape (N,) or (N, dim)."""

    def sample_given(
        self, parent_values: Sequence[np.ndarray], n: int, rng: np.random.Generator
    ) -> np.ndarray:
        """``n`` draws given the parents' sampled values (one (n,) int array per
        parent, in the CPD's parent order): the step of ancestral sampling."""
        if not parent_values:
            return self.sample(np.zeros(n, np.int64), rng)
        return self.sample(self.parent_config(np.stack(parent_values, axis=1)), rng)

    # ------------------------------------------------------------------ learning
    @abstractmethod
    def init_stats(self) -> dict[str, np.ndarray]:
        """Zero expected sufficient statistics."""

    @abstractmethod
    def accumulate(
        self,
        stats: Mapping[str, np.ndarray],
        family_marginal: np.ndarray,
        values: np.ndarray | None = None,
        weight: np.ndarray | float | None = None,
    ) -> dict[str, np.ndarray]:
        """Return ``stats`` plus the expected statistics of a batch.

        Parameters
        ----------
        family_marginal : ndarray
            If ``values`` is None (a hidden discrete child): the posterior over the
            family, shape (..., P, card), summed over the leading axes.  Otherwise the
            posterior over the parent configurations, shape (N, P), one row per value.
        values : ndarray, optional
            The child's observations, shape (N,) or (N, dim), with missing entries.
        weight : float or ndarray (N,), optional
            Weights of the rows (default 1).
        """

    @abstractmethod
    def maximize(self, stats: Mapping[str, np.ndarray], prior: Mapping | None = None) -> CPD:
        """The M-step: a new CPD from expected statistics (``self`` if frozen)."""

    def with_prior(self, prior: Mapping | None) -> Mapping:
        """The prior to use in :meth:`maximize` (the CPD's own unless one is given)."""
        return prior if prior is not None else getattr(self, "prior", None) or {}

    # ------------------------------------------------------------------ data
    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """Parameters as plain lists/floats (the spec's ``cpd:`` mapping)."""

    @classmethod
    @abstractmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        child: str,
        parents: Sequence[str] = (),
        parent_cards: Sequence[int] = (),
        **node: Any,
    ) -> CPD:
        """Build from a spec's ``cpd:`` mapping; ``node`` holds the node's declaration
        (``states``/``card``, ``dim``, ``components``, ``covariance``...)."""

    @classmethod
    def check_options(cls, options: Mapping[str, Any], child: str) -> dict[str, Any]:
        """A node's :attr:`node_options` (those it gives), validated, with any default
        the node should record; raises ParameterError whose ``key`` is the option."""
        return dict(options)

    @classmethod
    def initialize(
        cls,
        child: str,
        parents: Sequence[str],
        parent_cards: Sequence[int],
        rng: np.random.Generator,
        values: np.ndarray | None = None,
        **node: Any,
    ) -> CPD:
        """A starting CPD for EM when the spec gives no parameters.

        ``values`` holds the node's observations (N,) or (N, dim) where available, so
        continuous CPDs can start from the spread of the data; ``node`` is the node's
        declaration.  Reproducible for a given ``rng``.
        """
        raise NotImplementedError(f"{cls.__name__} cannot be initialised without parameters")

    def arrays(self) -> dict[str, np.ndarray]:
        """The numeric parameters (for model files); defaults to ``to_dict`` arrays."""
        return {k: np.asarray(v) for k, v in self.to_dict().items() if _numeric(v)}

    def __repr__(self) -> str:
        pa = f" | {', '.join(self.parents)}" if self.parents else ""
        return f"{type(self).__name__}({self.child}{pa})"


def _numeric(v) -> bool:
    try:
        return np.asarray(v).dtype.kind in "biuf"
    except (ValueError, TypeError):
        return False
