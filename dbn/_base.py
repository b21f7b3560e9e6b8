"""What the static and the dynamic networks share: the checks of nodes, parents and
CPDs, the spec round trip (from_spec's error handling, to_spec's document, the model
file) and the skeleton of fit (the closed-form shortcut for complete data, EM's
monotonicity, ``history_``).

:class:`NetworkBase` holds it; :class:`~dbn.network.BayesianNetwork` and
:class:`~dbn.dynamic.DynamicBayesianNetwork` add their structure (one slice, or two
and the interface), their inference and their E-step.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from .cpds import CPD
from .em import run_em
from .errors import ParameterError, SpecError
from .variables import Variable

__all__ = ["NetworkBase"]


class NetworkBase:
    """The shared half of a network (see the module docstring).

    Subclasses set :attr:`kind`, call :meth:`_set_nodes` first in ``__init__``, and
    give :meth:`_node_specs` (the ``nodes`` of :meth:`to_spec`) and
    :meth:`_all_cpds`."""

    kind = ""

    def _set_nodes(
        self,
        variables: Sequence[Variable],
        parents: Mapping[str, Sequence[str]],
        name: str | None,
        spec_extra: Mapping | None,
        extra_parents: Mapping[str, Sequence[str]] | None = None,
    ) -> None:
        """The nodes, their same-slice parents and the spec's other keys; every parent
        (and ``extra_parents``: a DBN's previous-slice ones) a known discrete node.

        Raises
        ------
        ParameterError
            If a parent is unknown or continuous."""
        self.variables = {v.name: v for v in variables}
        self.parents = {n: tuple(parents.get(n, ())) for n in self.variables}
        self.name = name
        self._spec_extra = dict(spec_extra or {})
        self._decls = None
        for n in self.variables:
            others = tuple(extra_parents.get(n, ())) if extra_parents else ()
            for p in (*self.parents[n], *others):
                if p not in self.variables:
                    raise ParameterError(f"parent '{p}' of '{n}' is not a node")
                if not self.variables[p].discrete:
                    raise ParameterError(
                        f"parent '{p}' of '{n}' is continuous; parents must be discrete"
                    )

    def _check_family(
        self, node: str, cpd: CPD | None, parents: Sequence[str], which: str
    ) -> CPD | None:
        """``cpd`` (None passes) if it fits ``node`` over ``parents``: parent
        cardinalities, discrete or not, states; ``which`` names it in the error.

        Raises
        ------
        ParameterError
            If it does not fit."""
        if cpd is None:
            return None
        var = self.variables[node]
        card = getattr(cpd, "card", None)  # discrete CPDs have one
        cards = tuple(self.variables[p].card for p in parents)
        if tuple(cpd.parent_cards) != cards:
            raise ParameterError(
                f"{which} of '{node}' has parent cardinalities {list(cpd.parent_cards)}, expected "
                f"{list(cards)} for parents {list(parents)}"
            )
        if cpd.discrete != var.discrete:
            kind = "discrete" if cpd.discrete else "continuous"
            raise ParameterError(f"{which} of '{node}' is {kind} but the node is not")
        if var.discrete and card != var.card:
            raise ParameterError(f"{which} of '{node}' has {card} states, the node {var.card}")
        return cpd

    def _decl(self, node: str):
        """The node's spec declaration (a bare one for a network built in code)."""
        from .spec import NodeDecl

        if self._decls:
            return self._decls[node]
        return NodeDecl(self.variables[node], list(self.parents[node]))

    # -------------------------------------------------------------- specs
    @classmethod
    def _from_parts(cls, build: Callable[[], Any], decls, source: str | None):
        """``build()`` (the constructor's call) with a ParameterError reported as a
        SpecError at ``nodes``, and the declarations kept for :meth:`to_spec`."""
        try:
            net = build()
        except SpecError:
            raise
        except ParameterError as exc:
            raise SpecError("nodes", str(exc), source) from None
        net._decls = decls
        return net

    @staticmethod
    def _extra_keys(spec: Mapping) -> dict:
        """A spec's keys other than the ones the network reads (written back)."""
        return {k: v for k, v in spec.items() if k not in ("kind", "nodes", "name")}

    def _node_specs(self) -> dict:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def to_spec(self) -> dict[str, Any]:
        """The network as a spec dict (plain data; includes learned parameters).

        Returns
        -------
        dict
            A spec of this network's ``kind`` that ``from_spec`` rebuilds it from
            (nodes in topological order; CPDs None are left out).
        """
        from .spec import model_spec

        return model_spec(self.kind, self.name, self._spec_extra, self._node_specs())

    def save(self, path: str | os.PathLike) -> None:
        """Write a safe model file (``.npz`` + JSON header, no pickle).

        Parameters
        ----------
        path : str or path-like
            The file to write (read back with :func:`dbn.load_model`).
        """
        from .modelfile import save_model

        save_model(self, path)

    # -------------------------------------------------------------- learning
    def _all_cpds(self) -> Iterable[CPD | None]:  # pragma: no cover - every subclass
        raise NotImplementedError

    def _run_em(self, chunks, complete: bool, max_iter, tol, n_jobs, executor, progress):
        """EM over ``chunks`` (one closed-form M-step when the data are ``complete``:
        the likelihood is then concave per CPD); returns the monitor."""
        if complete:
            max_iter = min(max_iter, 1)
        monotone = all(c.em_monotone for c in self._all_cpds() if c is not None)
        return run_em(self, chunks, max_iter, tol, n_jobs, executor, progress, "EM", monotone)

    def _spec_for_workers(self) -> dict:
        return self.to_spec()
