"""Live recognition: what a robot acting on the current belief gets, and the
action-segmentation metrics of the literature.

Two parts.

**Metrics** (pure numpy, on per-frame integer labels and belief arrays; -1 marks an
unlabelled frame):

* :func:`detection_latencies`: per task occurrence, the seconds from the first frame
  whose top-level truth is the task to the first frame from which the filtered belief
  in that task stays the highest (the argmax over every top-level state) until the
  task's last frame; infinite if the argmax is not the task at its last frame;
* :func:`false_switches`: the changes of the filtered top-level argmax that the truth
  does not make (an order-preserving match of the argmax's transitions ``a -> b`` to
  the truth's, :func:`_matched_transitions`);
* :func:`committed_labels`: the label a robot acting on the filtered belief holds,
  the argmax of the last frame whose largest belief reached a threshold (a change of
  plan only on a confident belief), scored with the same accuracy, latency and false
  switches as the argmax;
* :func:`reliability` / :func:`expected_calibration_error`: top-label calibration
  with equal-width bins (Naeini et al. 2015; Guo et al. 2017, eq. 3):
  ECE = sum_b (n_b / N) |acc(b) - conf(b)|, bin b = ((b - 1) / M, b / M];
* :func:`edit_score`: 1 - Levenshtein(P, G) / max(|P|, |G|) over the sequences of
  segment labels (Lea et al. 2016), background (a level's independent states)
  left out as MS-TCN does;
* :func:`segment_counts` / :func:`f1_from_counts`: F1@k, a predicted segment a true
  positive if its IoU with a not yet matched true segment of its label is >= k
  (Lea et al. 2017; Farha & Gall 2019), counts summed over sequences;
* :func:`per_class_prf`: frame-level precision, recall and F1 per class from a
  confusion matrix.

**Beliefs** for evaluation (:func:`live_beliefs`): the filtered beliefs
P(X_t | y_0:t) and the fixed-lag beliefs P(X_t | y_0:min(t+L, T-1)) of every level for
every test sequence, with the sequence observations (object class) entered, equal to
what ``model.online(lag=L, present=True)`` streams (``step`` then ``flush``; with
features that look ahead, the belief about frame t the stream holds L frames after t,
predicted across the look-ahead where L is shorter, :func:`_as_streamed`).  They are
computed on
the model's flat HMM over the levels' joint state (finish flags summed into the
transition, exact for the Q marginals, :mod:`models.hhmm.flat`; the emission weights
applied as the engine applies them), in the log domain,
vectorised over the frames: the backward messages of all windows
b_s = log P(y_{s+1:s+L} | z_s) advance together, L steps for a lag of L frames.
tests/test_live_beliefs.py checks them against the engine's online filter.

References
----------
C. Lea, R. Vidal, G. Hager, "Learning convolutional action primitives for
fine-grained action recognition", ICRA 2016 (edit score).
C. Lea, M. Flynn, R. Vidal, A. Reiter, G. Hager, "Temporal convolutional networks for
action segmentation and detection", CVPR 2017 (segmental F1@k).
Y. Abu Farha, J. Gall, "MS-TCN: multi-stage temporal convolutional network for action
segmentation", CVPR 2019 (F1@{10,25,50} and edit over a dataset).
M. P. Naeini, G. Cooper, M. Hauskrecht, "Obtaining well calibrated probabilities using
Bayesian binning", AAAI 2015; C. Guo, G. Pleiss, Y. Sun, K. Weinberger, "On
calibration of modern neural networks", ICML 2017 (ECE, reliability diagrams).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "F1_THRESHOLDS",
    "Segment",
    "segments",
    "levenshtein",
    "edit_score",
    "segment_counts",
    "f1_from_counts",
    "segmentation_scores",
    "per_class_prf",
    "detection_latencies",
    "false_switches",
    "COMMIT_THRESHOLD",
    "committed_labels",
    "Reliability",
    "reliability",
    "expected_calibration_error",
    "LiveBeliefs",
    "live_beliefs",
    "fixed_lag_log_posterior",
    "LiveEvaluation",
    "evaluate_live",
    "evaluate_segmentation",
    "lag_frames",
    "live_table",
    "PROTOCOL_LAGS",
    "format_live",
    "summarise_live",
    "format_live_summary",
]

#: the overlaps of F1@{10,25,50}
F1_THRESHOLDS = (0.10, 0.25, 0.50)


# ---------------------------------------------------------------------- segments
class Segment(NamedTuple):
    """A run of one label: frames ``start`` .. ``end - 1``."""

    label: int
    start: int
    end: int


def segments(labels: np.ndarray, ignore: Iterable[int] = ()) -> list[Segment]:
    """The runs of equal labels of a sequence, those of ``ignore`` left out.

    Parameters
    ----------
    labels : ndarray of int, shape (T,)
    ignore : iterable of int
        Background labels (their runs are dropped, as MS-TCN drops its background).

    Returns
    -------
    list of Segment
        In time order; ``end`` is exclusive.
    """
    x = np.asarray(labels).reshape(-1)
    if x.size == 0:
        return []
    cuts = np.flatnonzero(x[1:] != x[:-1]) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [x.size]])
    skip = set(int(i) for i in ignore)
    return [
        Segment(int(x[a]), int(a), int(b))
        for a, b in zip(starts, ends, strict=True)
        if int(x[a]) not in skip
    ]


def levenshtein(a: Sequence[Any], b: Sequence[Any]) -> int:
    """The edit distance (insertions, deletions, substitutions, each cost 1) between
    two sequences (Wagner-Fischer; one numpy row per element of ``a``)."""
    b = list(b)
    prev = np.arange(len(b) + 1)
    for i, x in enumerate(a, start=1):
        sub = prev[:-1] + np.array([y != x for y in b], dtype=int)
        row = np.empty_like(prev)
        row[0] = i
        # row[j] = min(prev[j] + 1, sub[j-1], row[j-1] + 1): the left dependency is a
        # running minimum of (candidate[j] - j) + j
        cand = np.minimum(prev[1:] + 1, sub)
        row[1:] = np.minimum.accumulate(np.concatenate([[i], cand]) - np.arange(len(b) + 1))[
            1:
        ] + np.arange(1, len(b) + 1)
        prev = row
    return int(prev[-1])


def _compress(pred: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both sequences restricted to the frames the truth labels (truth >= 0)."""
    pred, truth = np.asarray(pred).reshape(-1), np.asarray(truth).reshape(-1)
    if pred.shape != truth.shape:
        raise ValueError(f"prediction and truth differ in length: {pred.size} vs {truth.size}")
    keep = truth >= 0
    return pred[keep], truth[keep]


def edit_score(pred: np.ndarray, truth: np.ndarray, ignore: Iterable[int] = ()) -> float:
    """Segmental edit score in [0, 1] (Lea et al. 2016): 1 - Levenshtein(P, G) /
    max(|P|, |G|) over the label sequences of the segments (1 when both are empty).

    Parameters
    ----------
    pred, truth : ndarray of int, shape (T,)
        Per-frame labels; frames where ``truth`` is -1 (unlabelled) are left out of
        both first.
    ignore : iterable of int
        Background labels, whose segments are dropped.
    """
    pred, truth = _compress(pred, truth)
    ignore = tuple(ignore)
    p = [s.label for s in segments(pred, ignore)]
    g = [s.label for s in segments(truth, ignore)]
    longest = max(len(p), len(g))
    return 1.0 if longest == 0 else 1.0 - levenshtein(p, g) / longest


def segment_counts(
    pred: np.ndarray, truth: np.ndarray, threshold: float, ignore: Iterable[int] = ()
) -> tuple[int, int, int]:
    """(true positives, false positives, false negatives) of F1@threshold.

    Each predicted segment, in time order, is matched to the true segment of its label
    with which its IoU (frames in common over frames in either) is highest; it is a
    true positive if that IoU is >= ``threshold`` and that true segment is not matched
    yet, else a false positive.  True segments left unmatched are false negatives
    (Lea et al. 2017; the MS-TCN evaluation).  Frames where ``truth`` is -1 are left
    out of both first.
    """
    pred, truth = _compress(pred, truth)
    ignore = tuple(ignore)
    P, G = segments(pred, ignore), segments(truth, ignore)
    if not G:
        return 0, len(P), 0
    gl = np.array([s.label for s in G])
    gs = np.array([s.start for s in G])
    ge = np.array([s.end for s in G])
    hit = np.zeros(len(G), dtype=bool)
    tp = fp = 0
    for s in P:
        inter = np.clip(np.minimum(ge, s.end) - np.maximum(gs, s.start), 0, None)
        union = (ge - gs) + (s.end - s.start) - inter
        iou = np.where(gl == s.label, inter / union, 0.0)
        j = int(iou.argmax())
        if iou[j] >= threshold and not hit[j]:
            tp += 1
            hit[j] = True
        else:
            fp += 1
    return tp, fp, int(len(G) - hit.sum())


def f1_from_counts(tp: int, fp: int, fn: int) -> float:
    """F1 = 2 P R / (P + R) from counts (0 where there is nothing right; NaN where
    there is nothing at all)."""
    if tp + fp + fn == 0:
        return float("nan")
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    return 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)


def segmentation_scores(
    preds: Sequence[np.ndarray], truths: Sequence[np.ndarray], ignore: Iterable[int] = ()
) -> dict[str, float]:
    """Edit score (mean over sequences) and F1@{10,25,50} (counts summed over the
    sequences, then F1), as MS-TCN reports them, as fractions in [0, 1].

    Returns
    -------
    dict
        ``edit``, ``f1_10``, ``f1_25``, ``f1_50`` (NaN without sequences).
    """
    ignore = tuple(ignore)
    pairs = list(zip(preds, truths, strict=True))
    out = {"edit": float(np.mean([edit_score(p, t, ignore) for p, t in pairs]))}
    if not pairs:
        out["edit"] = float("nan")
    for k in F1_THRESHOLDS:
        counts = np.zeros(3, dtype=np.int64)
        for p, t in pairs:
            counts += segment_counts(p, t, k, ignore)
        out[f"f1_{round(100 * k)}"] = f1_from_counts(*(int(c) for c in counts))
    return out


def per_class_prf(counts: np.ndarray, labels: Sequence[str]) -> dict[str, dict[str, float]]:
    """Frame-level precision, recall and F1 per scored class from confusion counts.

    Parameters
    ----------
    counts : ndarray of int, shape (K, K + I)
        Rows: true scored class; columns: the K scored classes, then I independent
        states (as :attr:`Evaluation.counts`).
    labels : sequence of str, length K

    Returns
    -------
    dict
        ``{label: {precision, recall, f1, support}}`` (NaN where undefined: no frame
        predicted, or none true, as that class).
    """
    C = np.asarray(counts, dtype=float)
    K = len(labels)
    right = np.diag(C[:, :K])
    predicted = C[:, :K].sum(axis=0)
    true = C.sum(axis=1)
    out = {}
    for k, lab in enumerate(labels):
        p = right[k] / predicted[k] if predicted[k] else math.nan
        r = right[k] / true[k] if true[k] else math.nan
        if right[k] > 0:
            f = 2 * p * r / (p + r)
        else:  # nothing right: 0 if the class was true or predicted somewhere
            f = 0.0 if true[k] or predicted[k] else math.nan
        out[lab] = {
            "precision": float(p),
            "recall": float(r),
            "f1": float(f),
            "support": int(true[k]),
        }
    return out


# ---------------------------------------------------------------------- live metrics
def detection_latencies(
    belief: np.ndarray, truth: np.ndarray, tasks: Iterable[int], fps: float
) -> list[tuple[int, float]]:
    """Detection latency of every task occurrence of one sequence.

    Parameters
    ----------
    belief : ndarray, shape (T, K)
        Filtered top-level beliefs P(Q^1_t | y_0:t) over every top-level state.
    truth : ndarray of int, shape (T,)
        Top-level truth per frame (-1 unlabelled).
    tasks : iterable of int
        The states that are tasks (not independent); runs of other labels are skipped.
    fps : float

    Returns
    -------
    list of (task, seconds)
        Per run of a task in ``truth`` (frames a .. b): (t* - a) / fps, t* the first
        frame of [a, b] from which argmax_k belief[u, k] is the task for every u up to
        b; ``inf`` where the argmax at b is not the task.
    """
    belief = np.asarray(belief)
    ok_all = belief.argmax(axis=1)
    tasks = set(int(k) for k in tasks)
    out = []
    for s in segments(np.asarray(truth)):
        if s.label not in tasks:
            continue
        ok = ok_all[s.start : s.end] == s.label
        if not ok[-1]:
            out.append((s.label, math.inf))
            continue
        wrong = np.flatnonzero(~ok)
        first = 0 if wrong.size == 0 else int(wrong[-1]) + 1
        out.append((s.label, first / fps))
    return out


def _transitions(labels: np.ndarray) -> list[tuple[int, int]]:
    runs = [s.label for s in segments(labels)]
    return list(zip(runs[:-1], runs[1:], strict=True))


def _matched_transitions(a: Sequence[Any], b: Sequence[Any]) -> int:
    """Length of the longest common subsequence of two sequences."""
    b = list(b)
    prev = np.zeros(len(b) + 1, dtype=int)
    for x in a:
        row = np.zeros_like(prev)
        for j, y in enumerate(b, start=1):  # small lists: the transitions of one sequence
            row[j] = prev[j - 1] + 1 if x == y else max(prev[j], row[j - 1])
        prev = row
    return int(prev[-1])


def false_switches(pred: np.ndarray, truth: np.ndarray) -> int:
    """Changes of the predicted (filtered) label that the truth does not make.

    Over the frames the truth labels, the prediction's transitions ``a -> b`` (between
    its runs) are matched in order to the truth's transitions (the longest common
    subsequence of the two lists of pairs); the unmatched ones are false switches.
    A prediction that goes APPRH -> DRINK -> POUR -> RETRT on a POUR sequence makes
    two (APPRH -> DRINK and DRINK -> POUR are not the truth's APPRH -> POUR).

    Parameters
    ----------
    pred, truth : ndarray of int, shape (T,)
        Per-frame argmax and truth (-1: unlabelled, left out of both).
    """
    pred, truth = _compress(pred, truth)
    made = _transitions(pred)
    return len(made) - _matched_transitions(made, _transitions(truth))


#: the belief the committed label needs to change (:func:`committed_labels`).  Dev
#: worlds 1-16 (shipped spec, live hand weights, means; the filtered argmax: task
#: 0.828, false switches 1.48 per sequence, latency median 0.73 s, some task's median
#: latency above 3 s in 3 worlds): threshold 0.4 task 0.816, 1.02 switches, 0.86 s, 3
#: worlds; 0.5 0.801, 0.68, 0.99 s, 2 worlds; 0.6 0.780, 0.43, 1.19 s, 3 worlds; 0.7
#: 0.764, 0.33, 1.33 s, 6 worlds.  Tasks that share the object and the primitives up to
#: the lift can only be told apart later: the switches a robot avoids by waiting are
#: paid in latency.  Also tried: a margin over the held label's belief (0.3: 0.810,
#: 0.93, 0.74 s) and a dwell time of the argmax (0.4 s: 0.759, 0.92, 1.01 s).
COMMIT_THRESHOLD = 0.5


def committed_labels(belief: np.ndarray, threshold: float = COMMIT_THRESHOLD) -> np.ndarray:
    """The label a robot acting on a filtered belief holds at every frame: the argmax
    of the last frame up to t whose largest belief is at least ``threshold`` (the
    first frame's argmax until one is).

    A held label changes only on a confident belief, so the argmax's flicker between
    tasks that the evidence does not yet tell apart is not acted on; it is causal (frame
    t reads frames 0..t only).  ``threshold`` 0 gives the argmax itself.

    Parameters
    ----------
    belief : ndarray, shape (T, K)
        Filtered beliefs, rows summing to 1.
    threshold : float
        In [0, 1].

    Returns
    -------
    ndarray of int, shape (T,)
    """
    belief = np.asarray(belief, dtype=float)
    if belief.ndim != 2:
        raise ValueError(f"belief: expected a (frames, states) array, got shape {belief.shape}")
    threshold = float(threshold)
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold: expected a number in [0, 1], got {threshold}")
    if belief.shape[0] == 0:
        return np.zeros(0, dtype=int)
    top = belief.argmax(axis=1)
    sure = belief.max(axis=1) >= threshold
    sure[0] = True  # before any confident frame the first frame's argmax is held
    last = np.maximum.accumulate(np.where(sure, np.arange(len(top)), 0))
    return top[last]


class Reliability(NamedTuple):
    """Reliability-diagram data over M equal-width confidence bins.

    Attributes
    ----------
    edges : ndarray, shape (M + 1,)
        Bin b holds the confidences in (edges[b], edges[b + 1]] (the first bin also 0).
    count : ndarray of int, shape (M,)
    confidence : ndarray, shape (M,)
        Mean confidence per bin (NaN where empty).
    accuracy : ndarray, shape (M,)
        Fraction right per bin (NaN where empty).
    """

    edges: np.ndarray
    count: np.ndarray
    confidence: np.ndarray
    accuracy: np.ndarray

    def to_dict(self) -> dict[str, list]:
        def plain(a):
            return [None if not np.isfinite(x) else float(x) for x in a]

        return {
            "edges": self.edges.tolist(),
            "count": self.count.tolist(),
            "confidence": plain(self.confidence),
            "accuracy": plain(self.accuracy),
        }


def reliability(confidence: np.ndarray, correct: np.ndarray, n_bins: int = 10) -> Reliability:
    """Bin top-label confidences into ``n_bins`` equal-width bins (Guo et al. 2017).

    Parameters
    ----------
    confidence : ndarray, shape (N,)
        The top label's probability per frame, in [0, 1].
    correct : ndarray of bool, shape (N,)
        Whether the top label is the truth.
    n_bins : int
    """
    conf = np.asarray(confidence, dtype=float).reshape(-1)
    right = np.asarray(correct, dtype=bool).reshape(-1)
    if conf.shape != right.shape:
        raise ValueError(f"confidence and correct differ in length: {conf.size} vs {right.size}")
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    # bin b = ((b)/M, (b+1)/M]: ceil(c M) - 1, with 0 in the first bin
    b = np.clip(np.ceil(conf * n_bins).astype(int) - 1, 0, n_bins - 1)
    count = np.bincount(b, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_conf = np.bincount(b, weights=conf, minlength=n_bins) / count
        acc = np.bincount(b, weights=right.astype(float), minlength=n_bins) / count
    return Reliability(edges, count, mean_conf, acc)


def expected_calibration_error(r: Reliability) -> float:
    """ECE = sum_b (n_b / N) |acc(b) - conf(b)| (Guo et al. 2017, eq. 3); NaN without
    frames."""
    n = r.count.sum()
    if n == 0:
        return float("nan")
    used = r.count > 0
    return float(np.sum(r.count[used] / n * np.abs(r.accuracy[used] - r.confidence[used])))


# ---------------------------------------------------------------------- beliefs
def lag_frames(seconds: float, fps: float) -> int:
    """A lag in seconds as a whole number of frames at ``fps`` (rounded)."""
    return int(round(float(seconds) * float(fps)))


#: a scaled message whose largest entry fell below this is redone in the log domain
#: (every entry lost to underflow is then < 1e-308 / 1e-200 of what is kept)
_TINY = 1e-200


def _lse(x: np.ndarray, axis: int) -> np.ndarray:
    """log sum exp along ``axis`` (-inf where every entry is -inf)."""
    m = np.max(x, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(x - m), axis=axis, keepdims=True)) + m
    return np.squeeze(out, axis=axis)


def _log_filter(log_start: np.ndarray, log_trans: np.ndarray, log_em: np.ndarray, where: str):
    """Normalised log alpha_t = log P(z_t | y_0:t), shape (T, S), in the log domain."""
    T = log_em.shape[0]
    out = np.empty_like(log_em)
    a = log_start
    for t in range(T):
        if t:
            a = _lse(out[t - 1][:, None] + log_trans, axis=0)
        a = a + log_em[t]
        total = _lse(a, axis=0)
        if not np.isfinite(total):
            import dbn.errors

            raise dbn.errors.EvidenceError(f"{where}: frame {t}: the evidence has probability 0")
        out[t] = a - total
    return out


def _log_windows(log_em, log_trans, rows: np.ndarray, lag: int) -> np.ndarray:
    """log b_s = log P(y_{s+1:min(s+lag, T-1)} | z_s) up to a constant, for the frames
    ``rows``, in the log domain: the exact (slow) path."""
    T, S = log_em.shape
    b = np.zeros((len(rows), S))
    chunk = max(1, (1 << 21) // max(1, S * S))  # bound the (n, S, S) temporaries
    for k in range(min(lag, T - 1), 0, -1):
        live = np.flatnonzero(rows + k <= T - 1)
        for a in range(0, len(live), chunk):
            r = live[a : a + chunk]
            v = log_em[rows[r] + k] + b[r]
            b[r] = _lse(log_trans[None, :, :] + v[:, None, :], axis=2)
        m = b.max(axis=1, keepdims=True)
        b -= np.where(np.isfinite(m), m, 0.0)
    return b


def fixed_lag_log_posterior(
    log_alpha: np.ndarray, log_em: np.ndarray, log_trans: np.ndarray, lag: int
) -> np.ndarray:
    """log P(z_s | y_0:min(s + lag, T - 1)) for every frame s of a flat HMM.

    Parameters
    ----------
    log_alpha : ndarray, shape (T, S)
        Normalised filtered log beliefs.
    log_em : ndarray, shape (T, S)
        log P(y_t | z_t = j).
    log_trans : ndarray, shape (S, S)
        log P(z_t = j | z_{t-1} = i) (-inf for structural zeros).
    lag : int
        L >= 0 frames.

    Returns
    -------
    ndarray, shape (T, S)
        Normalised log posteriors log alpha_s + log b_s with
        b_s = P(y_{s+1:e} | z_s), e = min(s + L, T - 1) (Rabiner 1989, eq. 27, the
        backward variable of the window): the recursion b <- A (e_u * b) for
        u = e .. s + 1, run for all windows together (step k advances the windows
        with s + k <= T - 1 by one matrix product), with every message scaled to a
        largest entry of 1.  A window whose scaled message, or whose product with
        alpha_s, falls below 1e-200 at some step (where underflow could have lost
        what matters) is recomputed in the log domain.
    """
    T, S = log_alpha.shape
    trans_t = np.exp(log_trans).T  # b_new = V @ A^T: b_new(i) = sum_j A(i, j) V(j)
    top = log_em.max(axis=1, keepdims=True)
    em = np.exp(log_em - np.where(np.isfinite(top), top, 0.0))  # rows scaled to max 1
    b = np.ones((T, S))
    bad = np.zeros(T, dtype=bool)
    for k in range(min(lag, T - 1), 0, -1):
        n = T - k  # the windows s = 0 .. T - 1 - k reach frame s + k
        v = em[k:] * b[:n]
        m = v.max(axis=1)
        bad[:n] |= m < _TINY
        v /= np.where(m > 0, m, 1.0)[:, None]
        b[:n] = v @ trans_t
        m = b[:n].max(axis=1)
        b[:n] /= np.where(m > 0, m, 1.0)[:, None]
    with np.errstate(divide="ignore"):
        log_b = np.log(b)
    post = log_alpha + log_b
    bad |= _lse(post, axis=1) < np.log(_TINY)
    if bad.any():
        rows = np.flatnonzero(bad)
        post[rows] = log_alpha[rows] + _log_windows(log_em, log_trans, rows, lag)
    return post - _lse(post, axis=1)[:, None]


@dataclass
class LiveBeliefs:
    """One sequence's live beliefs, ``{level: (T, card)}`` each.

    Attributes
    ----------
    filtered : dict of str -> ndarray
        P(Q^d_t | y_0:t - delay) (the filter itself without look-ahead features;
        :func:`_as_streamed`).
    lagged : dict of float -> dict of str -> ndarray
        Per lag in seconds, P(Q^d_t | y_0:min(t + L - delay, T - 1)), L =
        ``lags[seconds]`` frames.
    lags : dict of float -> int
        The lags in frames at the sequence's fps.
    """

    filtered: dict[str, np.ndarray]
    lagged: dict[float, dict[str, np.ndarray]]
    lags: dict[float, int]


def _as_streamed(
    log_alpha: np.ndarray,
    log_em: np.ndarray,
    log_trans: np.ndarray,
    lag: int,
    delay: int,
    log_start: np.ndarray,
) -> np.ndarray:
    """The belief about frame t that a stream holds ``lag`` frames after frame t came
    (what ``model.online(lag, present=True)`` returns, :class:`OnlineHHMM`).

    Features that look ``delay`` frames ahead (``difference: central``) are known up to
    frame r = t + lag - delay by then: with ``lag >= delay`` that is the fixed-lag
    posterior at lag ``lag - delay``; with a shorter lag, the filtered belief of frame
    r predicted k = delay - lag frames ahead, P(z_t | y_0:r) = alpha_r A^k (Rabiner
    1989, eq. 19 without the emissions), and for the first k frames (r < 0, nothing
    observed yet) the prior P(z_t) = pi A^t.  ``delay = 0`` gives the filter and the
    fixed lag themselves.

    Parameters
    ----------
    log_alpha : ndarray, shape (T, S)
        Normalised filtered log beliefs.
    log_em : ndarray, shape (T, S)
    log_trans : ndarray, shape (S, S)
        log A, A(i, j) = P(z_t = j | z_{t-1} = i).
    lag, delay : int
        Frames, >= 0.
    log_start : ndarray, shape (S,)
        log pi = log P(z_0).

    Returns
    -------
    ndarray, shape (T, S)
        Normalised log beliefs.
    """
    if lag >= delay:
        if lag == 0:
            return log_alpha
        return fixed_lag_log_posterior(log_alpha, log_em, log_trans, lag - delay)
    T = len(log_alpha)
    k = delay - lag
    A = np.exp(log_trans)
    out = np.empty_like(log_alpha)
    p = np.exp(log_start - log_start.max())
    with np.errstate(divide="ignore"):  # log 0 = -inf: states out of reach
        for t in range(min(k, T)):  # the priors: no frame observed yet
            out[t] = np.log(p / p.sum())
            p = p @ A
        if T > k:
            a = log_alpha[: T - k]
            P = np.exp(a - a.max(axis=1, keepdims=True))
            P /= P.sum(axis=1, keepdims=True)
            out[k:] = np.log(P @ np.linalg.matrix_power(A, k))
    return out


def live_beliefs(
    rec,
    seqs: Sequence[Mapping[str, Any]],
    lags_s: Sequence[float] = (),
    weight_scale: float | Mapping[str, float] | None = None,
):
    """Filtered and fixed-lag beliefs of every level, with the sequence observations
    entered as :meth:`Recognizer.predict` enters them (one model per group of
    sequences sharing their attribute values, :mod:`models.hhmm.sequence_obs`).

    Parameters
    ----------
    rec : Recognizer
        A fitted recogniser.
    seqs : sequence of mappings
        Column mappings (``fps`` read per sequence, default 30).
    lags_s : sequence of float
        Lags in seconds (converted with each sequence's fps, :func:`lag_frames`).
    weight_scale : float or mapping of str -> float, optional
        The emission weights' factor of live inference, for every node or per node
        (``HHMM.reweighted``), as
        ``model.online`` applies it; default the spec's ``online.weight_scale``
        (``HHMM.online_weight_scale``, 1 if not given).

    The beliefs are those a stream holds (:func:`_as_streamed`): with features that
    look ahead, the "filtered" belief of frame t is the one the stream has about frame
    t when t arrives, the newest filtered belief (of an earlier frame) predicted to
    frame t, so the latency the look-ahead costs is counted in every live figure.

    Returns
    -------
    list of LiveBeliefs
        In the order of ``seqs``.
    """
    from ..hhmm.sequence_obs import entry_factors, modulated_model, sequence_value

    if weight_scale is None:
        weight_scale = rec.model.online_weight_scale
    model0 = rec.model.reweighted(weight_scale)
    levels = model0.levels
    cards = {lv: len(model0.states(lv)) for lv in levels}
    states = list(model0.states(rec.top_level))
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(seqs):
        key = tuple(sequence_value(s, o) for o in rec.sequence_observations)
        groups.setdefault(key, []).append(i)
    out: list[LiveBeliefs | None] = [None] * len(seqs)
    for key, idx in groups.items():
        l = entry_factors(rec.sequence_observations, key, states)
        model = model0 if l is None else modulated_model(model0, l)
        flat = model.to_flat_hmm(finish_flags=False, weighted=True)
        with np.errstate(divide="ignore"):
            log_trans, log_start = np.log(flat.transition), np.log(flat.start)
        for i in idx:
            seq = seqs[i]
            where = str(seq.get("path") or seq.get("name") or f"sequence {i}")
            log_em = np.asarray(flat.log_emission(rec._evidence(seq, False)), dtype=float)
            log_alpha = _log_filter(log_start, log_trans, log_em, where)
            fps = float(seq.get("fps") or 30.0)

            def per_level(log_post, flat=flat):
                p = np.exp(log_post)
                return {lv: flat.marginal(p, lv, cards[lv]) for lv in levels}

            frames = {s: lag_frames(s, fps) for s in lags_s}
            delay = model0.features.delay(fps)
            lagged = {
                s: per_level(_as_streamed(log_alpha, log_em, log_trans, L, delay, log_start))
                for s, L in frames.items()
            }
            filtered = per_level(_as_streamed(log_alpha, log_em, log_trans, 0, delay, log_start))
            out[i] = LiveBeliefs(filtered, lagged, frames)
    return out


# ---------------------------------------------------------------------- evaluation
def _indices(labels: Sequence[str | None], states: Sequence[str]) -> np.ndarray:
    """State names as indices (-1 for None or a name that is no state)."""
    index = {s: i for i, s in enumerate(states)}
    return np.array([index.get(x, -1) if x is not None else -1 for x in labels], dtype=int)


def _plain(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _lag_key(seconds: float) -> str:
    return f"{float(seconds):g}"


@dataclass
class LiveEvaluation:
    """What a robot acting on the live beliefs gets (:func:`evaluate_live`).

    Attributes
    ----------
    lags_s : list of float
    filtered_accuracy : dict of str -> float
        Per level, the accuracy of the filtered beliefs' argmax (frames as
        :class:`Evaluation.accuracy` counts them).
    lag_accuracy : dict of float -> dict of str -> float
        The same per lag (seconds) for the fixed-lag beliefs.
    latency_s : dict of str -> float
        Per task, the median detection latency over its occurrences (``inf`` when at
        least half of them were never detected); tasks without occurrences are absent.
    latencies : list of (str, str, float)
        (sequence, task, seconds) per occurrence.
    switches : list of int
        False switches of the filtered top-level argmax per sequence.
    reliability : Reliability
        Of the filtered top-level belief over the frames whose truth is a task.
    ece : float
    beliefs : list of LiveBeliefs
        Per sequence (for the figures).
    weight_scale : dict of str -> float
        The emission weights' factor per continuous observation node the beliefs
        were computed with (:func:`live_beliefs`).
    commit_threshold : float
        The threshold of the committed top-level label (:func:`committed_labels`).
    committed_accuracy : float
        Top-level accuracy of the committed label (frames as ``filtered_accuracy``).
    committed_latency_s : dict of str -> float
        Per task, the median detection latency of the committed label.
    committed_switches : list of int
        False switches of the committed label per sequence.
    """

    lags_s: list[float]
    filtered_accuracy: dict[str, float]
    lag_accuracy: dict[float, dict[str, float]]
    latency_s: dict[str, float]
    latencies: list[tuple[str, str, float]]
    switches: list[int]
    reliability: Reliability
    ece: float
    beliefs: list[LiveBeliefs]
    weight_scale: dict[str, float] = field(default_factory=dict)
    commit_threshold: float = COMMIT_THRESHOLD
    committed_accuracy: float = float("nan")
    committed_latency_s: dict[str, float] = field(default_factory=dict)
    committed_switches: list[int] = field(default_factory=list)

    @property
    def switches_per_sequence(self) -> float:
        return float(np.mean(self.switches)) if self.switches else float("nan")

    @property
    def latency_median_s(self) -> float:
        """Median over the tasks of their latencies (inf counts as the largest)."""
        values = list(self.latency_s.values())
        return float(np.median(values)) if values else float("nan")

    @property
    def committed(self) -> dict[str, Any]:
        """The committed top-level label's figures: ``threshold``, ``accuracy``,
        ``latency_s`` (per task), ``latency_median_s``, ``latency_max_s``,
        ``switches_per_sequence``."""
        values = list(self.committed_latency_s.values())
        s = self.committed_switches
        return {
            "threshold": float(self.commit_threshold),
            "accuracy": float(self.committed_accuracy),
            "latency_s": dict(self.committed_latency_s),
            "latency_median_s": float(np.median(values)) if values else float("nan"),
            "latency_max_s": float(max(values)) if values else float("nan"),
            "switches_per_sequence": float(np.mean(s)) if s else float("nan"),
        }

    def summary(self) -> dict[str, Any]:
        """Plain data for ``summary.json``'s ``live`` (non-finite numbers as null:
        a null latency is a task never detected)."""
        return {
            "lags_s": [float(s) for s in self.lags_s],
            "filtered_accuracy": {lv: _plain(x) for lv, x in self.filtered_accuracy.items()},
            "lag_accuracy": {
                _lag_key(s): {lv: _plain(x) for lv, x in acc.items()}
                for s, acc in self.lag_accuracy.items()
            },
            "latency_s": {k: _plain(v) for k, v in self.latency_s.items()},
            "latency_median_s": _plain(self.latency_median_s),
            "switches_per_sequence": _plain(self.switches_per_sequence),
            "ece": _plain(self.ece),
            "reliability": self.reliability.to_dict(),
            "weight_scale": {k: float(v) for k, v in self.weight_scale.items()},
            "committed": {
                k: ({t: _plain(x) for t, x in v.items()} if isinstance(v, dict) else _plain(v))
                for k, v in self.committed.items()
            },
        }


def _accuracy_of(rec, truths, beliefs: Sequence[Mapping[str, np.ndarray]], seqs) -> dict:
    from .recognizer import evaluate_levels

    levels = rec.model.levels
    names = {lv: rec.model.states(lv) for lv in levels}
    preds = [
        {"levels": {lv: [names[lv][i] for i in b[lv].argmax(axis=1)] for lv in levels}}
        for b in beliefs
    ]
    ev = evaluate_levels(
        truths,
        preds,
        {lv: rec.labels(lv) for lv in levels},
        [rec.sequence_label(s) for s in seqs],
        independent={lv: rec.independent(lv) for lv in levels},
    )
    return dict(ev.accuracy)


def evaluate_live(
    rec,
    seqs: Sequence[Mapping[str, Any]],
    lags_s: Sequence[float] = (0.25, 0.5, 1.0),
    n_bins=10,
    weight_scale: float | Mapping[str, float] | None = None,
    commit: float = COMMIT_THRESHOLD,
) -> LiveEvaluation:
    """Filtered and fixed-lag accuracy of every level, detection latency, false
    switches and calibration of the filtered top-level belief on labelled sequences.

    Parameters
    ----------
    rec : Recognizer
        Fitted.
    seqs : sequence of mappings
        Labelled test sequences (``fps`` per sequence, default 30).
    lags_s : sequence of float
        Fixed lags in seconds.
    n_bins : int
        Confidence bins of the reliability diagram and the ECE.
    weight_scale : float, optional
        As in :func:`live_beliefs` (default the spec's ``online.weight_scale``).
    commit : float
        The threshold of the committed top-level label (:func:`committed_labels`),
        scored beside the filtered argmax.
    """
    lags_s = [float(s) for s in lags_s]
    if weight_scale is None:
        weight_scale = rec.model.online_weight_scale
    truths = [rec.truth(s) for s in seqs]
    beliefs = live_beliefs(rec, seqs, lags_s, weight_scale)
    top = rec.top_level
    top_states = rec.model.states(top)
    tasks = [top_states.index(k) for k in rec.tasks]
    filtered = _accuracy_of(rec, truths, [b.filtered for b in beliefs], seqs)
    lagged = {s: _accuracy_of(rec, truths, [b.lagged[s] for b in beliefs], seqs) for s in lags_s}
    occurrences: list[tuple[str, str, float]] = []
    switches, conf, right = [], [], []
    held_beliefs, held_latency, held_switches = [], [], []
    eye = np.eye(len(top_states))
    for i, (seq, truth, b) in enumerate(zip(seqs, truths, beliefs, strict=True)):
        name = str(seq.get("name") or f"sequence_{i:03d}")
        t = _indices(truth[top], top_states)
        P = b.filtered[top]
        fps = float(seq.get("fps") or 30.0)
        for k, sec in detection_latencies(P, t, tasks, fps):
            occurrences.append((name, top_states[k], sec))
        switches.append(false_switches(P.argmax(axis=1), t))
        held = eye[committed_labels(P, commit)]  # one-hot: the metrics read its argmax
        held_beliefs.append({**b.filtered, top: held})
        held_latency += [
            (top_states[k], sec) for k, sec in detection_latencies(held, t, tasks, fps)
        ]
        held_switches.append(false_switches(held.argmax(axis=1), t))
        scored = np.isin(t, tasks)
        conf.append(P[scored].max(axis=1))
        right.append(P[scored].argmax(axis=1) == t[scored])
    latency, held_median = {}, {}
    for k in rec.tasks:
        values = [sec for _, task, sec in occurrences if task == k]
        if values:
            latency[k] = float(np.median(values))
            held_median[k] = float(np.median([sec for task, sec in held_latency if task == k]))
    r = reliability(
        np.concatenate(conf) if conf else np.zeros(0),
        np.concatenate(right) if right else np.zeros(0, bool),
        n_bins,
    )
    return LiveEvaluation(
        lags_s,
        filtered,
        lagged,
        latency,
        occurrences,
        switches,
        r,
        expected_calibration_error(r),
        beliefs,
        rec.model.weight_factors(weight_scale),
        float(commit),
        _accuracy_of(rec, truths, held_beliefs, seqs)[top],
        held_median,
        held_switches,
    )


def evaluate_segmentation(
    rec, seqs: Sequence[Mapping[str, Any]], preds: Sequence[Mapping[str, Any]], counts=None
) -> dict[str, dict[str, Any]]:
    """The action-segmentation metrics of every level for per-frame predictions.

    Parameters
    ----------
    rec : Recognizer
    seqs : sequence of mappings
        Labelled sequences.
    preds : sequence of mappings
        :meth:`Recognizer.predict` results (``levels``: per-frame state names).
    counts : mapping of str -> ndarray, optional
        Per level, the confusion counts (:attr:`Evaluation.counts`) for the per-class
        precision / recall / F1; left out if not given.

    Returns
    -------
    dict
        ``{level: {edit, f1_10, f1_25, f1_50[, per_class]}}``, fractions in [0, 1]; a
        level's independent states are background (their segments left out).
    """
    out: dict[str, dict[str, Any]] = {}
    truths = [rec.truth(s) for s in seqs]
    for lv in rec.model.levels:
        states = rec.model.states(lv)
        ignore = [states.index(x) for x in rec.independent(lv)]
        p = [_indices(pr["levels"][lv], states) for pr in preds]
        t = [_indices(tr[lv], states) for tr in truths]
        scores: dict[str, Any] = {
            k: _plain(v) for k, v in segmentation_scores(p, t, ignore).items()
        }
        if counts is not None:
            scores["per_class"] = {
                lab: {k: (_plain(v) if k != "support" else v) for k, v in d.items()}
                for lab, d in per_class_prf(counts[lv], rec.labels(lv)).items()
            }
        out[lv] = scores
    return out


#: the lags (seconds) of the live table of the cross-world protocol
PROTOCOL_LAGS = (0.25, 0.5, 1.0)


def live_table(
    rec, seqs: Sequence[Mapping[str, Any]], smoothed: Mapping[str, float], lags_s=PROTOCOL_LAGS
) -> dict[str, Any]:
    """The live figures of one world's test split, as plain data (what
    :mod:`models.activity.worlds_protocol` records per world with ``--live``).

    Parameters
    ----------
    rec : Recognizer
        Fitted.
    seqs : sequence of mappings
        The labelled test sequences (with their ``fps``).
    smoothed : mapping of str -> float
        The offline accuracy per level (:attr:`Evaluation.accuracy`), shown beside.
    lags_s : sequence of float

    Returns
    -------
    dict
        ``filtered`` {level: accuracy}, ``lag`` {"0.5": {level: accuracy}, ...},
        ``smoothed`` {level: accuracy}, ``latency_s`` {task: median seconds, inf if
        never}, ``latency_median_s``, ``latency_max_s``, ``switches_per_sequence``,
        ``ece``; ``committed``: the committed top-level label's figures (threshold,
        accuracy, latency_s, latency_median_s, latency_max_s, switches_per_sequence;
        :func:`committed_labels`).
    """
    ev = evaluate_live(rec, seqs, lags_s)
    latencies = list(ev.latency_s.values())
    return {
        "filtered": dict(ev.filtered_accuracy),
        "lag": {_lag_key(s): dict(acc) for s, acc in ev.lag_accuracy.items()},
        "smoothed": {lv: float(x) for lv, x in smoothed.items()},
        "latency_s": dict(ev.latency_s),
        "latency_median_s": ev.latency_median_s,
        "latency_max_s": float(max(latencies)) if latencies else float("nan"),
        "switches_per_sequence": ev.switches_per_sequence,
        "ece": ev.ece,
        "committed": ev.committed,
    }


# ---------------------------------------------------------------------- cross-world protocol
def _fmt(v: float) -> str:
    return f"{v:9.3f}" if np.isfinite(v) else f"{'':9s}"


def format_live(live: dict) -> list[str]:
    """The lines of one world's :func:`live_table` in the protocol's printout:
    accuracy per level filtered, at each lag and smoothed; latency, false switches and
    ECE of the top level."""
    heads = ["filtered", *(f"lag {k} s" for k in live["lag"]), "smoothed"]
    lines = [f"  {'HHMM live (test split)':34s} " + " ".join(f"{h:>10s}" for h in heads)]
    for lv in live["smoothed"]:
        row = [live["filtered"][lv], *(acc[lv] for acc in live["lag"].values())]
        row.append(live["smoothed"][lv])
        lines.append(f"  {'  ' + lv:34s} " + " ".join(f"{_fmt(x):>10s}" for x in row))
    lines.append(
        f"  {'  detection latency (s)':34s} median over tasks "
        f"{live['latency_median_s']:.2f}, worst {live['latency_max_s']:.2f}; false switches "
        f"{live['switches_per_sequence']:.2f} per sequence; ECE {live['ece']:.3f}"
    )
    if "committed" in live:  # records written before it have none
        c = live["committed"]
        head = f"  committed label (belief >= {c['threshold']:g})"
        lines.append(
            f"  {head:34s} {next(iter(live['smoothed']))} accuracy {c['accuracy']:.3f}; "
            f"latency median {c['latency_median_s']:.2f}, worst {c['latency_max_s']:.2f}; "
            f"false switches {c['switches_per_sequence']:.2f} per sequence"
        )
    return lines


def summarise_live(results: Sequence[dict]) -> dict[str, Any] | None:
    """Mean and worst over the worlds of the live figures (None without any): the
    worst accuracy is the lowest, the worst latency, switch rate and ECE the highest."""
    ok = [r["live"] for r in results if "error" not in r and "live" in r]
    if not ok:
        return None

    def stat(values, worst):
        v = np.array(values, float)
        return {"mean": float(np.mean(v)), "worst": float(worst(v))}

    out: dict[str, Any] = {"filtered": {}, "lag": {}}
    for lv in ok[0]["filtered"]:
        out["filtered"][lv] = stat([x["filtered"][lv] for x in ok], np.min)
    for key in ok[0]["lag"]:
        out["lag"][key] = {
            lv: stat([x["lag"][key][lv] for x in ok], np.min) for lv in out["filtered"]
        }
    for key in ("latency_median_s", "latency_max_s", "switches_per_sequence", "ece"):
        out[key] = stat([x[key] for x in ok], np.max)
    if all("committed" in x for x in ok):
        held = [x["committed"] for x in ok]
        out["committed"] = {"accuracy": stat([c["accuracy"] for c in held], np.min)}
        for key in ("latency_median_s", "latency_max_s", "switches_per_sequence"):
            out["committed"][key] = stat([c[key] for c in held], np.max)
    return out


def format_live_summary(live: dict) -> list[str]:
    """The lines of :func:`summarise_live` in the protocol's printout."""
    lines: list[str] = []
    for lv, m in live["filtered"].items():
        lags = ", ".join(
            f"lag {k} s {acc[lv]['mean']:.3f} / {acc[lv]['worst']:.3f}"
            for k, acc in live["lag"].items()
        )
        lines.append(
            f"  HHMM live {lv} (mean / worst): filtered {m['mean']:.3f} / {m['worst']:.3f}; {lags}"
        )
    lines.append(
        "  HHMM live (mean / worst): latency median over tasks "
        f"{live['latency_median_s']['mean']:.2f} / {live['latency_median_s']['worst']:.2f} s, "
        f"per-task worst {live['latency_max_s']['mean']:.2f} / "
        f"{live['latency_max_s']['worst']:.2f} s; switches per sequence "
        f"{live['switches_per_sequence']['mean']:.2f} / "
        f"{live['switches_per_sequence']['worst']:.2f}; ECE {live['ece']['mean']:.3f} / "
        f"{live['ece']['worst']:.3f}"
    )
    if "committed" in live:
        c = live["committed"]
        lines.append(
            "  HHMM live committed label (mean / worst): accuracy "
            f"{c['accuracy']['mean']:.3f} / {c['accuracy']['worst']:.3f}; latency median "
            f"{c['latency_median_s']['mean']:.2f} / {c['latency_median_s']['worst']:.2f} s, "
            f"per-task worst {c['latency_max_s']['mean']:.2f} / "
            f"{c['latency_max_s']['worst']:.2f} s; switches per sequence "
            f"{c['switches_per_sequence']['mean']:.2f} / "
            f"{c['switches_per_sequence']['worst']:.2f}"
        )
    return lines
