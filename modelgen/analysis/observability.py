"""Controllability and observability: Kalman rank tests and the Lie-derivative rank condition.

* :func:`controllability_test` / :func:`observability_test`: Kalman rank of
  [B, AB, ..., A^(n-1) B] and [C; CA; ...; C A^(n-1)] for local pairs (assumptions A1 of ch. 3,
  A3 and A4 of ch. 4), and :func:`ts_rank_tests` for every local model of a T-S model.
* :func:`observability_matrix`: the nonlinear observability matrix of Hermann & Krener (1977),
  the Jacobian of [h, L_f h, ..., L_f^K h] with respect to the state, for the drift
  f(x) + G(x) u0 + E(x) d0 at constant inputs and disturbances (default 0).
* :func:`numeric_rank`: rank by SVD, counting singular values above
  ``tol = max(rows, cols) * eps * sigma_max`` (numpy's default, eps = 2.2e-16) unless ``tol`` is
  given; the tolerance used is reported.
* :func:`singular_set`: where the symbolic observability matrix loses full column rank, from its
  maximal minors (common zeros by SymPy's solver, falling back to the factors of their gcd).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sp

from modelgen.analysis.linearize import operating_point
from modelgen.errors import ModelgenError
from modelgen.model.limits import LIMITS, limit
from modelgen.model.model import Model

#: Largest number of maximal minors examined by :func:`singular_set`.
MAX_MINORS = 400
#: Largest size (SymPy count_ops) of one order of Lie derivatives before giving up.
MAX_LIE_OPS = 20000


@dataclass(frozen=True)
class RankTest:
    """Outcome of a numeric rank test."""

    rank: int
    n: int
    singular_values: tuple[float, ...]
    tol: float

    @property
    def full(self) -> bool:
        """True for full column rank (rank == n)."""
        return self.rank == self.n


def numeric_rank(matrix: np.ndarray | sp.MatrixBase, tol: float | None = None) -> RankTest:
    """Rank by SVD: singular values > tol, tol = max(rows, cols) * eps * sigma_max by default.

    A given ``tol`` must be finite and >= 0 (a negative or NaN one would count every or no
    singular value), and a SymPy matrix must be free of symbols: anything else is a
    ModelgenError.
    """
    if tol is not None and not (np.isfinite(tol) and tol >= 0):
        raise ModelgenError(f"rank tolerance must be a finite number >= 0, got {tol!r}")
    if isinstance(matrix, sp.MatrixBase) and matrix.free_symbols:
        names = ", ".join(sorted(s.name for s in matrix.free_symbols))
        raise ModelgenError(f"numeric rank needs values for {names}")
    a = np.array(sp.Matrix(matrix).tolist() if isinstance(matrix, sp.MatrixBase) else matrix,
                 dtype=float)
    if a.ndim != 2:
        raise ModelgenError(f"rank test needs a matrix, got shape {a.shape}")
    if a.size == 0:
        return RankTest(0, a.shape[1], (), 0.0)
    sv = np.linalg.svd(a, compute_uv=False)
    if tol is None:
        tol = max(a.shape) * np.finfo(float).eps * (sv[0] if sv.size else 0.0)
    return RankTest(int((sv > tol).sum()), a.shape[1], tuple(float(s) for s in sv), float(tol))


def controllability_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """[B, AB, ..., A^(n-1) B]."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = a.shape[0]
    blocks, cur = [], b
    for _ in range(n):
        blocks.append(cur)
        cur = a @ cur
    return np.hstack(blocks)


def kalman_observability_matrix(c: np.ndarray, a: np.ndarray) -> np.ndarray:
    """[C; CA; ...; C A^(n-1)], the transpose of the controllability matrix of (A^T, C^T)."""
    return controllability_matrix(np.asarray(a, dtype=float).T, np.asarray(c, dtype=float).T).T


def controllability_test(a, b, tol: float | None = None) -> RankTest:
    """Kalman controllability rank test of (A, B); ``.full`` means controllable.

    The SVD runs on the transpose, (n m) x n, so that ``n`` of the result is the state dimension.
    """
    return numeric_rank(controllability_matrix(a, b).T, tol)


def observability_test(c, a, tol: float | None = None) -> RankTest:
    """Kalman observability rank test of (C, A); ``.full`` means observable."""
    return numeric_rank(kalman_observability_matrix(c, a), tol)


def ts_rank_tests(ts) -> list[dict]:
    """Controllability of (A_i, B_i) and observability of (C_i, A_i) for each local model of a
    T-S model (assumption A1 of ch. 3, A3 and A4 of ch. 4).

    One dict per local model: ``local_model`` (its name), ``controllable``,
    ``controllability_rank``, ``observable``, ``observability_rank`` and ``n``.
    """
    out = []
    for lm in ts.local_models:
        num = lm.numeric()
        ctrb = controllability_test(num["A"], num["B"])
        obsv = observability_test(num["C"], num["A"])
        out.append({
            "local_model": lm.name,
            "controllable": ctrb.full, "controllability_rank": ctrb.rank,
            "observable": obsv.full, "observability_rank": obsv.rank,
            "n": ctrb.n,
        })
    return out


def lie_derivatives(
    model: Model,
    order: int,
    inputs: Mapping[str, float] | None = None,
    input_fields: bool = False,
) -> list[sp.ImmutableMatrix]:
    """Lie derivatives of h, grouped by order: [h, (L_X h), (L_Y L_X h), ...] up to ``order``.

    The drift is f + G u0 + E d0 at constant inputs/disturbances (default 0). Without
    ``input_fields`` the only field is that drift, giving [h, L_f h, ..., L_f^order h]. With
    ``input_fields`` every word over {drift, g_1, ..., g_m} (the columns of G) is used, in the
    order drift, g_1, ..., g_m at each level: Hermann & Krener's observation space.
    """
    if not isinstance(order, int | np.integer) or order < 1:
        raise ModelgenError(f"observability order must be an integer >= 1, got {order!r}")
    if model.n_outputs == 0:
        raise ModelgenError(f"model {model.name!r} has no outputs h: nothing to observe")
    pt = operating_point(model, inputs or {})
    const = {s: sp.nsimplify(pt[s.name]) for s in (*model.inputs, *model.disturbances)}
    fields = [sp.Matrix(model.rhs).xreplace(const)]
    if input_fields:
        fields += [sp.Matrix(model.G[:, j]) for j in range(model.n_inputs)]
    x = sp.Matrix(model.states)
    level = [sp.Matrix(model.h)]
    out = [sp.ImmutableMatrix(level[0])]
    for k in range(order):
        nxt = []
        for cur in level:
            jac = cur.jacobian(x)
            for field in fields:
                nxt.append((jac * field).applyfunc(sp.expand))
        size = sum(sp.count_ops(e) for m in nxt for e in m)
        if size > MAX_LIE_OPS:
            advice = f"pass a smaller --order (at most {k})" if k else "no order is small enough"
            raise ModelgenError(
                f"model {model.name!r}: the Lie derivatives of order {k + 1} have {size} "
                f"operations (limit {MAX_LIE_OPS}); {advice}"
            )
        level = nxt
        out.append(sp.ImmutableMatrix(sp.Matrix.vstack(*level)))
    return out


def _resolve_order(model: Model, order: int | None) -> int:
    """The Lie-derivative order K: ``order``, or n - 1 when None; K < 1 is a ModelgenError."""
    k = model.n_states - 1 if order is None else order
    if k < 1:
        k_text = "n - 1 = 0" if order is None else repr(order)
        raise ModelgenError(f"observability order must be >= 1, got {k_text}")
    if k > limit("order"):
        raise ModelgenError(
            f"observability order {k} is over the limit of {limit('order')}; pass a smaller "
            f"--order, or raise the limit with {LIMITS['order'].env}=N"
        )
    return k


def observability_matrix(
    model: Model,
    order: int | None = None,
    inputs: Mapping[str, float] | None = None,
    input_fields: bool = False,
) -> sp.ImmutableMatrix:
    """The Hermann-Krener matrix d/dx [h; L_f h; ...; L_f^K h], ((K+1) p) x n; K = n - 1 default.

    Rows are grouped by derivative order, outputs in model order inside each group. With
    ``input_fields`` the Lie derivatives along the input vector fields are included too (see
    :func:`lie_derivatives`); the drift-only matrix has full rank only where the larger one does.
    """
    k = _resolve_order(model, order)
    x = sp.Matrix(model.states)
    rows = [sp.Matrix(l).jacobian(x) for l in lie_derivatives(model, k, inputs, input_fields)]
    return sp.ImmutableMatrix(sp.Matrix.vstack(*rows).applyfunc(sp.expand))


def _independent_rows(mat: sp.Matrix, seed: int = 0) -> list[int] | None:
    """n rows, simplest first, independent at a random point (None if the generic rank < n)."""
    r, n = mat.shape
    syms = sorted(mat.free_symbols, key=lambda s: s.name)
    rng = np.random.default_rng(seed)
    vals = rng.uniform(-1, 1, len(syms))
    num = mat.xreplace({s: sp.Float(v) for s, v in zip(syms, vals, strict=True)})
    num = np.array(num.tolist(), dtype=float)
    order = sorted(range(r), key=lambda i: sum(sp.count_ops(e) for e in mat.row(i)))
    chosen: list[int] = []
    for i in order:
        trial = chosen + [i]
        if numeric_rank(num[trial].T).rank == len(trial):
            chosen = trial
            if len(chosen) == n:
                return chosen
    return None


def _minors(mat: sp.Matrix) -> tuple[list[sp.Expr], bool]:
    """The distinct non-zero maximal minors (factored) and whether all were examined."""
    r, n = mat.shape
    out: list[sp.Expr] = []
    complete = True
    for count, rows in enumerate(itertools.combinations(range(r), n)):
        if count >= MAX_MINORS:
            complete = False
            break
        d = sp.factor(mat.extract(list(rows), list(range(n))).det(method="berkowitz"))
        if d != 0 and d not in out:
            out.append(d)
    return out, complete


def _fmt_solution(sol: Mapping[sp.Symbol, sp.Expr]) -> str:
    return " and ".join(f"{k} = {v}" for k, v in sorted(sol.items(), key=lambda kv: kv[0].name))


def singular_set(
    matrix: sp.MatrixBase, states: Sequence[sp.Symbol]
) -> list[str]:
    """Where ``matrix`` (rows x n, symbolic in ``states``) has rank < n, as readable conditions.

    Each string is one component, e.g. ``"w = 0"`` or ``"p = 0 and q = 0"``. An empty list
    means the rank never drops; ``["everywhere"]`` means it is never full. Method: zero and
    repeated rows are dropped; if n simple rows have a constant non-zero minor the set is empty;
    otherwise the common real zeros of the non-zero maximal minors (at most MAX_MINORS of them;
    fewer minors can only enlarge the set, which is then said) by ``sympy.solve``, falling back to
    the irreducible factors of their gcd (``"factor = 0"``, marked possibly incomplete).
    """
    mat = sp.Matrix(matrix)
    n = mat.cols
    rows: list[list[sp.Expr]] = []
    for i in range(mat.rows):
        row = list(mat.row(i))
        if any(e != 0 for e in row) and row not in rows:
            rows.append(row)
    if len(rows) < n:
        return ["everywhere"]
    mat = sp.Matrix(rows)
    chosen = _independent_rows(mat)
    if chosen is None:
        return ["everywhere"]
    first = sp.factor(mat.extract(chosen, list(range(n))).det(method="berkowitz"))
    if first != 0 and not first.free_symbols:
        return []
    minors, complete = _minors(mat)
    if first != 0 and first not in minors:
        minors.append(first)
    if any(not m.free_symbols for m in minors):
        return []
    note = [] if complete else [f"(a superset: only {MAX_MINORS} minors examined)"]
    syms = [s for s in states if any(s in m.free_symbols for m in minors)]
    try:
        sols = sp.solve(minors, syms, dict=True)
        out = []
        for sol in sols:
            if all(v.is_real is not False for v in sol.values()):
                text = _fmt_solution(sol)
                if text and text not in out:
                    out.append(text)
        return out + note
    except (NotImplementedError, ValueError, TypeError):
        g = minors[0]
        for m in minors[1:]:
            g = sp.gcd(g, m)
        _, factors = sp.factor_list(g)
        out = [f"{sp.simplify(f)} = 0" for f, _ in factors if f.free_symbols]
        return out + ["(possibly incomplete: common zeros of the minors not solved)"] + note


@dataclass(frozen=True)
class ObservabilityReport:
    """The Lie-derivative observability matrix and its rank (at a point or generic)."""

    matrix: sp.ImmutableMatrix
    rank: int
    n: int
    point: dict[str, float] | None
    singular_set: tuple[str, ...]
    tol: float
    order: int

    def to_json(self) -> dict:
        """``{"matrix": [[str]], "rank", "n", "point", "singular_set", "order", "tol"}``."""
        return {
            "matrix": [[str(e) for e in self.matrix.row(i)] for i in range(self.matrix.rows)],
            "rank": self.rank,
            "n": self.n,
            "point": self.point,
            "singular_set": list(self.singular_set),
            "order": self.order,
            "tol": self.tol,
        }


def observability(
    model: Model,
    order: int | None = None,
    at: Mapping[str, float] | None = None,
    parameters: Mapping[str, float] | None = None,
    tol: float | None = None,
    generic_points: int = 5,
    seed: int = 0,
    input_fields: bool = False,
) -> ObservabilityReport:
    """Observability analysis of ``model``.

    With ``at`` the rank is evaluated there (inputs/disturbances named in ``at`` are the constant
    inputs of the drift; others are 0); without it, the generic rank is the largest rank over
    ``generic_points`` random states uniform in [-1, 1] (seeded), and ``point`` is None.
    ``parameters`` substitutes parameter values before anything else. ``input_fields`` adds the
    Lie derivatives along the input vector fields (:func:`lie_derivatives`).
    """
    if parameters:
        model = model.substitute_parameters(parameters)
    full = operating_point(model, at or {})
    inputs = {s.name: full[s.name] for s in (*model.inputs, *model.disturbances)}
    k = _resolve_order(model, order)
    mat = observability_matrix(model, k, inputs, input_fields)
    sing = tuple(singular_set(mat, model.states))
    if at is not None:
        subs = {s: full[s.name] for s in model.states}
        num = mat.xreplace(subs)
        if num.free_symbols:
            names = ", ".join(sorted(s.name for s in num.free_symbols))
            raise ModelgenError(f"observability rank needs values for {names}")
        test = numeric_rank(num, tol)
        return ObservabilityReport(mat, test.rank, model.n_states, full, sing, test.tol, k)
    rng = np.random.default_rng(seed)
    fn = sp.lambdify(list(model.states), mat, "numpy")
    best = None
    for _ in range(max(1, generic_points)):
        vals = rng.uniform(-1.0, 1.0, model.n_states)
        try:
            num = np.array(fn(*vals), dtype=float)
        except TypeError:
            names = ", ".join(sorted(s.name for s in mat.free_symbols - set(model.states)))
            raise ModelgenError(f"observability rank needs values for {names}") from None
        test = numeric_rank(num, tol)
        if best is None or test.rank > best.rank:
            best = test
    assert best is not None
    return ObservabilityReport(mat, best.rank, model.n_states, None, sing, best.tol, k)
