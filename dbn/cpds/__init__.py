"""CPD types, registered by their YAML ``type`` name (see :mod:`dbn.cpds.base`)."""

from .base import (
    CPD,
    TYPE_ALIASES,
    DegenerateEMWarning,
    add_stats,
    cpd_class,
    cpd_types,
    node_types,
    register_cpd,
)
from .deterministic import DeterministicCPD
from .tabular import TabularCPD

__all__ = [
    "CPD",
    "TYPE_ALIASES",
    "DegenerateEMWarning",
    "DeterministicCPD",
    "TabularCPD",
    "add_stats",
    "cpd_class",
    "cpd_types",
    "node_types",
    "register_cpd",
]

try:  # continuous CPDs (their own modules)
    from .gaussian import GaussianCPD  # noqa: F401
    from .gmm import GMMCPD  # noqa: F401
    from .hybrid import HybridCPD  # noqa: F401

    __all__ += ["GaussianCPD", "GMMCPD", "HybridCPD"]
except ImportError:  # pragma: no cover - during bootstrap only
    pass
