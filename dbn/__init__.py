"""dbn: exact, fast inference and learning for discrete and Gaussian-mixture (dynamic)
Bayesian networks.  Knows nothing of HHMMs, tasks or cameras."""

from . import errors
from .factor import Factor

__all__ = ["Factor", "errors"]
__version__ = "0.1.0"
