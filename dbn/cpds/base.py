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
    """Class decorator: make ``cls`` available under its YAML ``type_name``.

    Parameters
    ----------
    cls : type
        A :class:`CPD` subclass with a ``type_name``.

    Returns
    -------
    type
        ``cls`` itself (so it can decorate the class statement).
    """
    _REGISTRY[cls.type_name] = cls
    return cls


def cpd_class(type_name: str) -> type[CPD]:
    """The CPD class registered under ``type_name`` or an alias of it (:data:`TYPE_ALIASES`).

    Parameters
    ----------
    type_name : str
        A spec's node ``type`` (``tabular``, ``discrete``, ``gaussian``, ``gmm``, ...).

    Returns
    -------
    type
        The registered :class:`CPD` subclass.

    Raises
    ------
    KeyError
        If no class is registered under that name.
    """
    return _REGISTRY[TYPE_ALIASES.get(type_name, type_name)]


def cpd_types() -> list[str]:
    """The registered type names.

    Returns
    -------
    list of str
        Sorted.
    """
    return sorted(_REGISTRY)


def node_types() -> list[str]:
    """Every ``type`` a spec's node may declare: the registered names and their aliases.

    Returns
    -------
    list of str
        Sorted.
    """
    return sorted({*_REGISTRY, *TYPE_ALIASES})


def add_stats(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    """Sum two sufficient-statistics dicts key by key.

    Parameters
    ----------
    a, b : mapping str -> ndarray
        Statistics of the same CPD (the keys of its :meth:`CPD.init_stats`).

    Returns
    -------
    dict str -> ndarray
        ``a[k] + b[k]`` for every key of ``a``.
    """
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
    #: True if :meth:`log_likelihood` always returns a new array, which the caller may
    #: keep and write (the engine then adopts it instead of copying it)
    log_likelihood_fresh: ClassVar[bool] = False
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
        """Flat parent configuration indices (row-major over the parents, the last fastest).

        Parameters
        ----------
        parent_values : ndarray of int, shape (N, n_parents)
            One row of parent state indices per case.

        Returns
        -------
        ndarray of int64, shape (N,)
            Indices in ``range(n_parent_configs)`` (all 0 without parents).
        """
        parent_values = np.asarray(parent_values, dtype=np.int64).reshape(-1, len(self.parents))
        if not self.parents:
            return np.zeros(len(parent_values), dtype=np.int64)
        return np.ravel_multi_index(tuple(parent_values.T), self.parent_cards)

    # ------------------------------------------------------------------ inference
    @abstractmethod
    def log_likelihood(self, values: np.ndarray) -> np.ndarray:
        """log p(values[n] | parent configuration p) for every configuration.

        Missing observations (NaN components of a continuous vector, -1 for a discrete
        child) are marginalised: a wholly missing value gives 0 (probability 1).

        Parameters
        ----------
        values : ndarray, shape (N,) or (N, dim)
            The child's values: state indices, or real vectors.

        Returns
        -------
        ndarray, shape (N, P)
            P = ``n_parent_configs``.
        """

    def factor(self, values: np.ndarray | None = None) -> Factor:
        """The CPD as a potential.

        Parameters
        ----------
        values : ndarray, shape (N,) or (N, dim), optional
            Observed values of the child.

        Returns
        -------
        Factor
            With ``values`` None (discrete child only): a factor over ``parents + (child,)``
            holding the table.  With N observed ``values``: a factor over the parents with
            one batch axis of length N holding the likelihoods.

        Raises
        ------
        ParameterError
            ``values`` None for a continuous child.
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
        """log p(values[n] | parent configuration parent_config[n]).

        Parameters
        ----------
        values : ndarray, shape (N,) or (N, dim)
        parent_config : ndarray of int, shape (N,) or scalar
            Flat parent configurations (:meth:`parent_config`).

        Returns
        -------
        ndarray, shape (N,)
        """
        ll = self.log_likelihood(values)
        parent_config = np.broadcast_to(np.asarray(parent_config, dtype=np.int64), (len(ll),))
        return ll[np.arange(len(ll)), parent_config]

    @abstractmethod
    def sample(self, parent_config: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One draw per entry of ``parent_config``.

        Parameters
        ----------
        parent_config : ndarray of int, shape (N,)
            Flat parent configurations.
        rng : numpy.random.Generator

        Returns
        -------
        ndarray, shape (N,) (state indices) or (N, dim)
        """

    def sample_given(
        self, parent_values: Sequence[np.ndarray], n: int, rng: np.random.Generator
    ) -> np.ndarray:
        """``n`` draws given the parents' sampled values: the step of ancestral sampling.

        Parameters
        ----------
        parent_values : sequence of ndarray of int, each shape (n,)
            One array per parent, in the CPD's parent order (empty without parents).
        n : int
            Number of draws.
        rng : numpy.random.Generator

        Returns
        -------
        ndarray, shape (n,) or (n, dim)
        """
        if not parent_values:
            return self.sample(np.zeros(n, np.int64), rng)
        return self.sample(self.parent_config(np.stack(parent_values, axis=1)), rng)

    # ------------------------------------------------------------------ learning
    @abstractmethod
    def init_stats(self) -> dict[str, np.ndarray]:
        """Zero expected sufficient statistics.

        Returns
        -------
        dict str -> ndarray
            The statistics :meth:`accumulate` adds to and :meth:`maximize` reads.
        """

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
        stats : mapping str -> ndarray
            Statistics so far (:meth:`init_stats` to start).
        family_marginal : ndarray
            If ``values`` is None (a hidden discrete child): the posterior over the
            family, shape (..., P, card), summed over the leading axes.  Otherwise the
            posterior over the parent configurations, shape (N, P), one row per value.
        values : ndarray, optional
            The child's observations, shape (N,) or (N, dim), with missing entries.
        weight : float or ndarray (N,), optional
            Weights of the rows (default 1).

        Returns
        -------
        dict str -> ndarray
            New statistics (``stats`` is not modified).
        """

    @abstractmethod
    def maximize(self, stats: Mapping[str, np.ndarray], prior: Mapping | None = None) -> CPD:
        """The M-step: a new CPD from expected statistics.

        Parameters
        ----------
        stats : mapping str -> ndarray
            Summed statistics (:meth:`accumulate`).
        prior : mapping, optional
            Overrides the CPD's own prior (:meth:`with_prior`).

        Returns
        -------
        CPD
            A new CPD (``self`` if frozen).
        """

    def with_prior(self, prior: Mapping | None) -> Mapping:
        """The prior to use in :meth:`maximize`.

        Parameters
        ----------
        prior : mapping or None
            A prior given for this M-step.

        Returns
        -------
        mapping
            ``prior`` if given, else the CPD's own ``prior`` attribute, else ``{}``.
        """
        return prior if prior is not None else getattr(self, "prior", None) or {}

    # ------------------------------------------------------------------ data
    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """Parameters as plain lists/floats (the spec's ``cpd:`` mapping).

        Returns
        -------
        dict
            What :meth:`from_dict` reads back.
        """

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
        """Build from a spec's ``cpd:`` mapping.

        Parameters
        ----------
        data : mapping
            The ``cpd:`` mapping (:meth:`to_dict`'s output).
        child : str
        parents : sequence of str
        parent_cards : sequence of int
        **node
            The node's declaration (``states``/``card``, ``dim``, ``components``,
            ``covariance``...).

        Returns
        -------
        CPD

        Raises
        ------
        ParameterError
            A table or array that does not fit the node.
        """

    @classmethod
    def check_options(cls, options: Mapping[str, Any], child: str) -> dict[str, Any]:
        """A node's :attr:`node_options` (those it gives), validated.

        Parameters
        ----------
        options : mapping
            The options the node's declaration gives.
        child : str
            The node, quoted in errors.

        Returns
        -------
        dict
            The options, with any default the node should record.

        Raises
        ------
        ParameterError
            Whose ``key`` is the bad option.
        """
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

        Parameters
        ----------
        child : str
        parents : sequence of str
        parent_cards : sequence of int
        rng : numpy.random.Generator
            Reproducible for a given generator.
        values : ndarray, shape (N,) or (N, dim), optional
            The node's observations where available, so continuous CPDs can start from
            the spread of the data.
        **node
            The node's declaration.

        Returns
        -------
        CPD

        Raises
        ------
        NotImplementedError
            For a type that cannot start without parameters.
        """
        raise NotImplementedError(f"{cls.__name__} cannot be initialised without parameters")

    def arrays(self) -> dict[str, np.ndarray]:
        """The numeric parameters (for model files).

        Returns
        -------
        dict str -> ndarray
            By default the numeric entries of :meth:`to_dict`.
        """
        return {k: np.asarray(v) for k, v in self.to_dict().items() if _numeric(v)}

    def __repr__(self) -> str:
        pa = f" | {', '.join(self.parents)}" if self.parents else ""
        return f"{type(self).__name__}({self.child}{pa})"


def _numeric(v) -> bool:
    try:
        return np.asarray(v).dtype.kind in "biuf"
    except (ValueError, TypeError):
        return False
