"""The generic HHMM plugin: ``kind: hhmm`` specs of any depth and vocabulary.

* :mod:`.spec`: parsing and validation of a spec into an :class:`~.spec.HHMMStructure`;
* :mod:`.compile`: the structure as a ``kind: dbn`` spec of the engine's CPDs, and back;
* :mod:`.model`: :class:`HHMM`, the user-facing model (fit, predict, sample, online);
* :mod:`.features`: the observation layer (data columns -> observation nodes);
* :mod:`.sequence_obs`: constant attributes of a sequence entered on the top level;
* :mod:`.flat`: the equivalent flat HMM (a test oracle).

Nothing here knows the paper's tasks: they live in ``specs/activity.yaml``.
"""

from __future__ import annotations

from .flat import FlatHMM
from .model import HHMM, OnlineHHMM, from_spec, load_spec

__all__ = ["HHMM", "OnlineHHMM", "FlatHMM", "from_spec", "load_spec"]
