"""models: the HHMM plugin of :mod:`dbn` and the paper's task/primitive recogniser.

The distribution names ``kind: hhmm`` in the ``dbn.kinds`` entry-point group
(pyproject.toml), so ``dbn.load("specs/activity.yaml")`` returns an :class:`HHMM` and
``dbn.load_model(path)`` restores a saved one without this package being imported
first; importing it also registers the kind with :func:`dbn.register_kind` (for a
checkout on ``sys.path`` that was never installed).  Uses only dbn's public API.
"""

from __future__ import annotations

import dbn

from .hhmm import HHMM, FlatHMM, from_spec, load_spec

__all__ = ["HHMM", "FlatHMM", "from_spec", "load_spec", "register"]


def register() -> bool:
    """Register ``kind: hhmm`` with the engine; False if the engine cannot take plugins.

    Called on import.  The guard only matters while the engine is being built: the
    library itself always has :func:`dbn.register_kind`.
    """
    register_kind = getattr(dbn, "register_kind", None)
    if register_kind is None:
        return False
    register_kind("hhmm", from_spec)
    return True


register()
