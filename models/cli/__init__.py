"""The ``hhmm`` command line: the paper's experiment and the recogniser on your own data.

::

    hhmm demo [--out DIR] [--render]           the whole paper on the synthetic world
    hhmm simulate --out DIR [--reps N] [--seed S] [--render]
    hhmm track FRAMES_DIR --out SEQ.csv          RGB-D recording -> DATA_FORMAT features
    hhmm train [--spec SPEC] --data DIR --out MODEL [--top supervised|unsupervised]
    hhmm infer --model MODEL --data DIR|FILE --out DIR
    hhmm evaluate --model MODEL --data DIR --report DIR
    hhmm stream --model MODEL FILE [--no-wait]
    hhmm draw [--spec SPEC] -o FILE.png

One module per command (:mod:`.train`, :mod:`.evaluate`, ...), the parser in
:mod:`.parser`, what they share in :mod:`.common`, safe writing of outputs in
:mod:`.outputs`, the entry point in :mod:`.main`.

Exit codes: 0 success; 2 bad input (one line on stderr naming the file and what is
wrong, no traceback); 1 internal error (one line; the traceback with ``--debug``).
Outputs are written under a temporary name and renamed into place, so a failed run
never leaves a half-written model, CSV or report folder over a good one, and a folder
is only replaced if this program wrote it (see :mod:`models.cli.outputs`).

Results (tables, per-sequence lines, live beliefs) go to stdout; progress bars,
status and warnings to stderr (``--quiet`` keeps only warnings and errors).
"""

from __future__ import annotations

from .common import (
    BadInput,
    MissingDependency,
    builtin_spec,
    resolve_spec,
)
from .main import main
from .parser import build_parser

__all__ = ["main", "build_parser", "builtin_spec", "resolve_spec", "BadInput", "MissingDependency"]
