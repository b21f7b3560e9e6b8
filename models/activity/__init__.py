"""The paper's application on the HHMM plugin: the task / primitive recogniser, its
baselines, its evaluation report and the paper's protocol on the simulator.

* :mod:`.recognizer`: :class:`Recognizer` (training, per-frame and per-sequence
  prediction, evaluation) on DATA_FORMAT datasets;
* :mod:`.baselines`: a frame-wise GMM and per-task HMMs on the same features;
* :mod:`.report`: tables, confusion matrices, timelines and ``summary.json``;
* :mod:`.paper_protocol`: the paper's experiment as a script.
"""

from __future__ import annotations

from .recognizer import Recognizer

__all__ = ["Recognizer"]
