"""The chain's step a -> a K (and w -> w K^T) in factored form where K's numbers allow.

The chain's transition (:mod:`dbn._chain`) is a sum over the configurations x of the
deferred nodes, K = sum_x M_x with M_x(i, j) = D(i, x) Kx(i, x, j) (one term when
nothing is deferred).  Each term is read for two structures that make its product
cheaper than the dense n x |I| x |J| multiply-adds:

* **blocks**: the bipartite graph of M_x's positive entries falls apart into components
  (a node copied from the previous slice: every row reaches only the columns of its own
  value).  The product is one batched matrix product per shape of block, sum_b r_b c_b
  multiply-adds; blocks of one entry (copy rows) are an index map and a scale.
* **grouped rank**: the rows of M_x are proportional within groups and so are the
  columns of the group representatives, M_x(i, j) = u_i C(g(i), h(j)) v_j (a node
  redrawn from a distribution that depends on few parents: its row depends only on
  them).  Then M_x = U V with U = diag(u) G C (|I| x H) and V = H' diag(v) (H x |J|),
  G and H' the group indicators: (|I| + |J|) H multiply-adds.

For an HHMM's bottom level this is Murphy and Paskin's factored step [1]: the moves
within a parent (F = 0) are K blocks of J x J, and the switches (F = 1) a rank-K term
(K J + K J, with the K x K parent transition folded into U).  Nothing here knows of
HHMMs: the structures are read off the numbers of M_x (tested against the dense
product), and :class:`StepOperator` takes them only when its cost model says the
factored step is cheaper than the dense one for the batch's number of sequences.

Exactness: every factored form gives the dense product up to rounding (the grouped
rank form is checked against M_x when it is built, to 1e-13 of its largest entry, and
dropped otherwise).  The scaled passes' underflow bound (``log_min_K``: no product is
below alpha_min K_min e_min) still holds: with u_i the row sums (<= 1) and v_j <= 1
the column maxima of the normalised rows, every partial product a_i u_i C(g, h) is at
least one final term a_i M_x(i, j), and likewise backwards.

References
----------
.. [1] K. P. Murphy and M. A. Paskin (2001). Linear time inference in hierarchical
   HMMs. NIPS 14, sec. 3 (the factored forwards step: O(K J^2) within a parent, not
   O((K J)^2)).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["FORMS", "StepOperator"]

#: the forms ``InterfaceEngine.step_form`` takes: the cost model's pick, or one forced
FORMS = ("auto", "dense", "factored")
#: per numpy call, in multiply-adds (measured: a small product or gather costs a few
#: microseconds, a dense 40 x 190 x 190 product about 80)
_CALL = 30_000
#: the grouped rank form is kept only up to this rank relative to min(|I|, |J|)
_RANK_SHARE = 0.25
#: rows (columns) are grouped when their normalised entries agree to this many digits
_DIGITS = 12


class _BlockGroup(NamedTuple):
    """Blocks of one shape (r x c): rows (G, r) and cols (G, c) state indices, the
    blocks (G, r, c) and their transposes; ``row_span`` / ``col_span`` the slice
    (start, stop) when the indices are one contiguous run in order (a view, no gather)."""

    rows: np.ndarray
    cols: np.ndarray
    mats: np.ndarray
    mats_T: np.ndarray
    row_span: tuple | None
    col_span: tuple | None


class _Terms(NamedTuple):
    """A matrix (S, R) as a sum: ``dense`` (S, R) or None, block groups, and a low-rank
    factor pair U (S, H), V (H, R) (H = 0: none)."""

    dense: np.ndarray | None
    dense_T: np.ndarray | None
    blocks: tuple
    U: np.ndarray | None
    V: np.ndarray | None
    U_T: np.ndarray | None
    V_T: np.ndarray | None


def _grid(a: np.ndarray, G: int, c: int) -> np.ndarray:
    """A view (n, G, c) of a (n, G c) whose last axis is contiguous (never a copy: the
    results are written through it)."""
    if a.flags.c_contiguous:  # the passes' buffers: a reshape is a view
        return a.reshape(a.shape[0], G, c)
    s0, s1 = a.strides
    return np.lib.stride_tricks.as_strided(a, (a.shape[0], G, c), (s0, c * s1, s1))


def _span(idx: np.ndarray) -> tuple | None:
    flat = idx.reshape(-1)
    start = int(flat[0])
    if np.array_equal(flat, np.arange(start, start + flat.size)):
        return start, start + flat.size
    return None


def _blocks(M: np.ndarray) -> list[_BlockGroup] | None:
    """The components of M's positive entries grouped by shape (None: one component,
    nothing gained).  Zero rows and columns belong to no block."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    S, R = M.shape
    i, j = np.nonzero(M)
    if not i.size:
        return []
    graph = coo_matrix((np.ones(i.size), (i, S + j)), shape=(S + R, S + R))
    n, label = connected_components(graph, directed=False)
    row_lab, col_lab = label[:S], label[S:]
    live_rows = np.flatnonzero(np.isin(row_lab, row_lab[i]))
    live_cols = np.flatnonzero(np.isin(col_lab, col_lab[j]))
    comps = np.unique(row_lab[i])
    if len(comps) < 2:
        return None
    # rows and cols of each component, in state order
    by_row = {c: live_rows[row_lab[live_rows] == c] for c in comps}
    by_col = {c: live_cols[col_lab[live_cols] == c] for c in comps}
    shapes: dict = {}
    for c in comps:
        shapes.setdefault((len(by_row[c]), len(by_col[c])), []).append(c)
    out = []
    for cs in shapes.values():
        rows = np.stack([by_row[c] for c in cs])
        cols = np.stack([by_col[c] for c in cs])
        mats = M[rows[:, :, None], cols[:, None, :]]
        out.append(
            _BlockGroup(
                rows,
                cols,
                mats,
                np.ascontiguousarray(mats.transpose(0, 2, 1)),
                _span(rows),
                _span(cols),
            )
        )
    return out


def _group_rows(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of A (n, m) with entries in [0, 1] that agree to ``_DIGITS`` digits:
    (group of each row (n,), one representative row per group (G, m)).  Rows are
    told apart by one random projection of their rounded entries (a sort of n numbers,
    not of n rows); rows that only look alike to it are caught by the caller's check
    of the factors."""
    key = np.round(A, _DIGITS) @ np.random.default_rng(0).uniform(1.0, 2.0, A.shape[1])
    _, first, group = np.unique(np.round(key, 9), return_index=True, return_inverse=True)
    return group.reshape(-1), A[first]


def _grouped_rank(M: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """M = U V with M(i, j) = u_i C(g(i), h(j)) v_j (see the module docstring), or None
    when the groups are too many to gain or the factors do not reproduce M."""
    S, R = M.shape
    limit = max(1, int(_RANK_SHARE * min(S, R)))
    u = M.sum(axis=1)
    live = np.flatnonzero(u > 0)
    if not live.size:
        return None
    N = M[live] / u[live, None]  # rows summing to 1
    g, reps = _group_rows(N)
    if len(reps) > limit:
        return None
    v = reps.max(axis=0)
    cols = np.flatnonzero(v > 0)
    h, C_T = _group_rows((reps[:, cols] / v[cols]).T)  # columns of the representatives
    H = len(C_T)
    if H > limit:
        return None
    U = np.zeros((S, H))
    U[live] = u[live, None] * C_T.T[g]
    V = np.zeros((H, R))
    V[h, cols] = v[cols]
    if np.abs(U @ V - M).max() > 1e-13 * M.max():
        return None
    return U, V


def _cost_dense(n: int, S: int, R: int) -> int:
    return n * S * R + _CALL


def _cost_blocks(n: int, groups: list[_BlockGroup]) -> int:
    total = 0
    for b in groups:
        G, r, c = b.mats.shape
        calls = 2 + (b.row_span is None) + (b.col_span is None)
        total += n * G * r * c + calls * _CALL
    return total


def _cost_rank(n: int, S: int, R: int, H: int) -> int:
    return n * (S + R) * H + 3 * _CALL


def _merge(parts: list) -> _Terms:
    """One :class:`_Terms` from (kind, data) parts: dense ones summed, low-rank ones
    side by side (one pair of products)."""
    dense = None
    blocks: list = []
    Us, Vs = [], []
    for kind, data in parts:
        if kind == "dense":
            dense = data.copy() if dense is None else dense + data
        elif kind == "blocks":
            blocks += data
        else:
            Us.append(data[0])
            Vs.append(data[1])
    U = np.hstack(Us) if Us else None
    V = np.vstack(Vs) if Vs else None
    # a block group covering the output in order goes first (written without a fill)
    blocks.sort(key=lambda b: b.col_span is None)
    return _Terms(
        dense,
        None if dense is None else np.ascontiguousarray(dense.T),
        tuple(blocks),
        U,
        V,
        None if U is None else np.ascontiguousarray(U.T),
        None if V is None else np.ascontiguousarray(V.T),
    )


def _apply(terms: _Terms, a: np.ndarray, out: np.ndarray, back: bool) -> np.ndarray:
    """out = a M (``back``: a M^T) for the matrix the terms sum to; a (n, S) (or (n, R))."""
    n = a.shape[0]
    written = False
    dense = terms.dense_T if back else terms.dense
    if dense is not None:
        np.matmul(a, dense, out=out)
        written = True
    for b in terms.blocks:
        src, dst = (b.cols, b.rows) if back else (b.rows, b.cols)
        src_span, dst_span = (b.col_span, b.row_span) if back else (b.row_span, b.col_span)
        mats = b.mats_T if back else b.mats
        G, r, c = mats.shape
        if src_span is not None:
            x = a[:, src_span[0] : src_span[1]].reshape(n, G, r)
        else:
            x = a[:, src.reshape(-1)].reshape(n, G, r)
        x = x.transpose(1, 0, 2)  # (G, n, r): one product per block
        full = dst_span is not None and dst_span == (0, out.shape[1])
        if full and not written:
            np.matmul(x, mats, out=_grid(out, G, c).transpose(1, 0, 2))
            written = True
            continue
        if not written:
            out.fill(0.0)
            written = True
        y = np.matmul(x, mats).transpose(1, 0, 2)
        if dst_span is not None:
            _grid(out[:, dst_span[0] : dst_span[1]], G, c)[...] += y
        else:
            out[:, dst.reshape(-1)] += y.reshape(n, -1)
    if terms.U is not None:
        first, second = (terms.V_T, terms.U_T) if back else (terms.U, terms.V)
        assert first is not None and second is not None  # set together with U
        if written:
            out += (a @ first) @ second
        else:
            np.matmul(a @ first, second, out=out)
            written = True
    if not written:
        out.fill(0.0)
    return out


class StepOperator:
    """a -> a K and w -> w K^T for the chain's K = sum_x M_x (pieces (S, R) each), in
    the cheapest form for ``n`` sequences at a time (see the module docstring).

    Parameters
    ----------
    pieces : sequence of ndarray (S, R)
        The terms of K (one per configuration of the deferred nodes).
    n : int
        Sequences per step (the batch), for the cost model.
    form : {"auto", "dense", "factored"}
        "auto" picks by the cost model; "factored" takes each piece's cheapest
        factored form even when the dense product would be cheaper (for tests).

    Attributes
    ----------
    factored : bool
        Whether any piece is applied in factored form.
    dense, dense_T : ndarray (S, R) and (R, S), or None
        K and K^T (contiguous) when the step is the dense product: a pass's loop then
        calls the product itself (a long sequence of a small chain pays per call).
    cost, dense_cost : int
        The cost model's multiply-adds (and call overheads) per step: the chosen form's
        and the dense product's.
    """

    def __init__(self, pieces, n: int, form: str = "auto"):
        if form not in FORMS:
            raise ValueError(f"step form must be one of {FORMS}, not {form!r}")
        pieces = [np.asarray(p, dtype=float) for p in pieces]
        S, R = pieces[0].shape
        self.shape = (S, R)
        self.dense_cost = _cost_dense(n, S, R)
        parts: list = []  # per piece: (kind, data)
        self.cost = 0
        if form != "dense":
            for M in pieces:
                options = [(_cost_dense(n, S, R), ("dense", M))]
                groups = _blocks(M)
                if groups is not None:
                    options.append((_cost_blocks(n, groups), ("blocks", groups)))
                rank = _grouped_rank(M)
                if rank is not None:
                    options.append((_cost_rank(n, S, R, rank[0].shape[1]), ("rank", rank)))
                if form == "factored" and len(options) > 1:
                    options = options[1:]
                cost, part = min(options, key=lambda o: o[0])
                parts.append(part)
                self.cost += cost
        dense_parts = sum(1 for kind, _ in parts if kind == "dense")
        self.cost -= max(dense_parts - 1, 0) * _CALL  # the dense ones add into one matrix
        self.factored = any(kind != "dense" for kind, _ in parts)
        if self.factored and (form == "factored" or self.cost < self.dense_cost):
            self._pieces = [_merge([p]) for p in parts]
            self._terms = _merge(parts)
        else:
            self.factored = False
            self.cost = self.dense_cost
            self._pieces = [_merge([("dense", M)]) for M in pieces]
            self._terms = _merge([("dense", sum(pieces[1:], pieces[0]))])
        self.dense = None if self.factored else self._terms.dense
        self.dense_T = None if self.factored else self._terms.dense_T

    def forward(self, a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """a (n, S) -> a K (n, R), written into ``out`` when given."""
        out = np.empty((a.shape[0], self.shape[1])) if out is None else out
        return _apply(self._terms, a, out, back=False)

    def backward(self, w: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """w (n, R) -> w K^T (n, S), written into ``out`` when given."""
        out = np.empty((w.shape[0], self.shape[0])) if out is None else out
        return _apply(self._terms, w, out, back=True)

    def backward_pieces(self, w: np.ndarray) -> np.ndarray:
        """w (n, R) -> (n, X, S): w M_x^T for every piece x (their sum is
        :meth:`backward`)."""
        out = np.empty((w.shape[0], len(self._pieces), self.shape[0]))
        for x, terms in enumerate(self._pieces):
            _apply(terms, w, out[:, x], back=True)
        return out
