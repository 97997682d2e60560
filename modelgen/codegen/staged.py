"""A controller's ``*_step`` without repeated work: the stage invariants, computed once a step.

Over one sample the signals are held (a zero-order hold) and the parameters are fixed, so in
every Runge-Kutta stage of ``*_step`` only the state blocks change. Calling the output law and
each block's ``rhs_B`` recomputes everything that depends on the signals and parameters
alone, in every stage and in every function: the T-S memberships and weights (with their
normalising division), the parameter-only products and reciprocals. :func:`staged_step`
instead

* fuses the output law and the right-hand sides of all blocks into one function (one CSE over
  all of them, so the weights that ``control``, ``rhs_xhat``, ``rhs_W`` and ``rhs_P1`` all
  need are computed once);
* splits its straight-line program into the *invariant* assignments (no state block among
  their inputs) and the *variant* rest;
* gives ``*_step`` three private functions: ``<module>_step_invariants`` (once a step; it
  stores the invariant temporaries the variant part reads into ``inv``),
  ``<module>_step_first`` (the output law and the first stage, both at the state) and
  ``<module>_step_stage`` (a later stage: the variant assignments the derivatives need);
  the first and later stages keep the fused function's status check.

The arithmetic of each entry is the fused program's own, only not repeated. The public
functions, the numpy module and the verifier's reference are untouched; the verifier checks
the C step against the tableau applied to the symbolic right-hand sides, as before. Whether a
step is staged is decided in :func:`modelgen.codegen.render._staged`.

:func:`stage_split` is the pass itself, for any step whose stages change only some entries of
its arguments: a controller's step (:func:`staged_step`: the block arguments change) and the
closed loop's sampled-data step (:mod:`modelgen.codegen.loop.module`: the blocks are a part of
the loop state ``z``, whose plant and reference entries are held over the sample).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import sympy as sp

from modelgen.codegen.function import Argument, Output, SymbolicFunction
from modelgen.codegen.program import OpCount, Program, Store, build_program, count_ops
from modelgen.errors import ModelgenError

__all__ = ["INVARIANTS_FUNCTION", "FIRST_FUNCTION", "STAGE_FUNCTION", "INVARIANTS_ARG",
           "STEP_NAMES", "StageNames", "StagedStep", "staged_step", "stage_split"]  # fmt: skip

#: The private functions' names (C: ``<module>_<name>``, static) and the invariants' array.
INVARIANTS_FUNCTION = "step_invariants"
FIRST_FUNCTION = "step_first"
STAGE_FUNCTION = "step_stage"
INVARIANTS_ARG = "inv"


@dataclass(frozen=True)
class StageNames:
    """The names of a staged step's three functions and their one-line docs (a header
    documents them when they are public)."""

    invariants: str
    first: str
    stage: str
    invariants_doc: str = "The stage invariants (once a step)."
    first_doc: str = "The output law and the first stage, both at the state."
    stage_doc: str = "A later stage's derivatives."


#: A controller's ``*_step`` (its private functions).
STEP_NAMES = StageNames(INVARIANTS_FUNCTION, FIRST_FUNCTION, STAGE_FUNCTION)


@dataclass(frozen=True)
class _Split(Program):
    """A part of the fused program; ``divides`` is the whole fused program's
    :attr:`Program.has_division`, so the stage keeps the check of the function it replaces."""

    divides: bool = False

    @property
    def has_division(self) -> bool:
        """Whether the fused right-hand side divides (its status check is kept)."""
        return self.divides


@dataclass(frozen=True)
class StagedStep:
    """The two private functions of ``*_step``, their argument order and the fused program.

    ``first`` computes the output law and the first stage (both at the state), ``stage`` a
    later stage. ``stage_inputs`` are their inputs after ``inv`` (the controller's declared
    arguments, blocks included), ``outputs`` the labels of the derivatives in the order of
    their outputs (a controller's block names), ``invariant_inputs`` the invariants function's
    inputs (signals and parameters; the loop's ``t``, ``z`` and ``prm``)."""

    fused: Program
    invariants: Program
    first: Program
    stage: Program
    invariant_inputs: tuple[str, ...]
    stage_inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    @property
    def n_invariants(self) -> int:
        """Reals of the ``inv`` array (on the step's stack)."""
        return self.invariants.function.outputs[0].size

    def derivative_operations(self, stages: int) -> int:
        """Operations of the derivatives of a step of ``stages`` stages, staged: the
        invariants once, the stage's variant part every stage (the first stage computes the
        output law on top of it)."""
        return self.invariants.op_count.total + stages * self.stage.op_count.total


def _fused(functions: Sequence[SymbolicFunction]) -> SymbolicFunction:
    """One function with every block's derivative as an output (the functions share their
    inputs: a controller's right-hand sides take every declared argument)."""
    first = functions[0]
    inter: dict[sp.Symbol, sp.Expr] = {}
    for fn in functions:
        if [a.name for a in fn.inputs] != [a.name for a in first.inputs] or any(
            a.matrix != b.matrix for a, b in zip(fn.inputs, first.inputs, strict=True)
        ):
            raise ModelgenError(f"{fn.name!r} and {first.name!r} take different arguments")
        for s, e in fn.intermediates:
            if inter.setdefault(s, e) != e:
                raise ModelgenError(f"intermediate {s.name} differs between the right-hand sides")
    outputs = tuple(o for fn in functions for o in fn.outputs)
    return SymbolicFunction("step_rhs", first.inputs, outputs,
                            "every block's derivative", tuple(inter.items()))  # fmt: skip


def staged_step(
    functions: Sequence[SymbolicFunction],
    blocks: Sequence[str],
    rhs_names: Sequence[str],
    control: str,
) -> StagedStep | None:
    """The staged form of a step over ``blocks`` whose derivatives are the functions named
    ``rhs_names`` (same order) and whose output law is ``control``; None when there is nothing
    to hoist (no invariant temporary) or a right-hand side has a structured C kernel."""
    return stage_split(functions, rhs_names, control, {b: None for b in blocks}, STEP_NAMES,
                       tuple(blocks))  # fmt: skip


def stage_split(
    functions: Sequence[SymbolicFunction],
    rhs_names: Sequence[str],
    control: str,
    variant: Mapping[str, Sequence[int] | None],
    names: StageNames,
    labels: Sequence[str],
) -> StagedStep | None:
    """The staged form of a step whose stages change the entries ``variant`` names (argument
    name -> its storage indices that change, None: all of them) and nothing else; the
    derivatives are the functions ``rhs_names`` (their outputs labelled ``labels``), the
    output law ``control``; the three functions are named as ``names`` says. The invariants
    function takes every argument that is not wholly variant. None when there is nothing to
    hoist or a function has a structured C kernel."""
    by_name = {f.name: f for f in functions}
    rhs = [by_name[n] for n in rhs_names]
    if any(f.c_kernel is not None for f in [*rhs, by_name[control]]):
        return None
    fused = build_program(_fused([by_name[control], *rhs]))
    fn = fused.function
    changing = _variant_symbols(fn.inputs, variant)
    inv_asg, var_asg = _split(fused, changing)
    read = set().union(set(), *(a.expr.free_symbols for a in var_asg),
                       *(s.expr.free_symbols for s in fused.stores))  # fmt: skip
    shared = [a.symbol for a in inv_asg if a.symbol in read]
    if not shared:
        return None
    fixed = tuple(a for a in fn.inputs if not set(a.flat) <= changing)
    # The split functions carry their programs' shapes only (their entries are the programs'
    # stores, in temporaries that are no inputs): zero matrices of the right shape.
    inv_out = Output(INVARIANTS_ARG, sp.zeros(len(shared), 1), doc="the stage invariants")
    inv_fn = SymbolicFunction(names.invariants, fixed, (inv_out,), names.invariants_doc)
    invariants = _Split(
        inv_fn, tuple(inv_asg), tuple(Store(INVARIANTS_ARG, j, s) for j, s in enumerate(shared)),
        _used(fixed, inv_asg, shared), _ops(inv_asg, []), 0, divides=False,
    )  # fmt: skip
    inv_arg = Argument.vector(INVARIANTS_ARG, shared, "the stage invariants")
    law = by_name[control].outputs[0].name
    first = _part(names.first, names.first_doc, inv_arg, fn, fused, var_asg, lambda o: True)
    stage = _part(names.stage, names.stage_doc, inv_arg, fn, fused, var_asg, lambda o: o != law)
    return StagedStep(fused, invariants, first, stage, tuple(a.name for a in fixed),
                      tuple(a.name for a in fn.inputs), tuple(labels))  # fmt: skip


def _variant_symbols(inputs: Sequence[Argument],
                     variant: Mapping[str, Sequence[int] | None]) -> set[sp.Symbol]:  # fmt: skip
    """The input symbols that change from stage to stage."""
    out: set[sp.Symbol] = set()
    for a in inputs:
        if a.name in variant:
            idx = variant[a.name]
            flat = list(a.flat)
            out.update(flat if idx is None else (flat[k] for k in idx))
    return out


def _split(fused: Program, changing: set[sp.Symbol]) -> tuple[list, list]:
    """The invariant assignments (reading nothing that changes, directly or through another
    assignment) and the variant rest, each in program order."""
    variant: set[sp.Symbol] = set()
    inv_asg, var_asg = [], []
    for asg in fused.assignments:
        if asg.expr.free_symbols & (changing | variant):
            variant.add(asg.symbol)
            var_asg.append(asg)
        else:
            inv_asg.append(asg)
    return inv_asg, var_asg


def _part(name: str, doc: str, inv_arg: Argument, fn: SymbolicFunction, fused: Program,
          var_asg, keep) -> _Split:  # fmt: skip
    """The variant part of ``fused`` that computes the outputs ``keep`` selects."""
    stores = tuple(s for s in fused.stores if keep(s.output))
    need = set().union(set(), *(s.expr.free_symbols for s in stores))
    asg = []
    for a in reversed(var_asg):
        if a.symbol in need:
            asg.append(a)
            need |= a.expr.free_symbols
    asg.reverse()
    outs = tuple(Output(o.name, sp.zeros(*o.shape), o.layout, o.doc) for o in fn.outputs
                 if keep(o.name))  # fmt: skip
    part = SymbolicFunction(name, (inv_arg, *fn.inputs), outs, doc)
    zeros = sum(int(s.expr == 0) for s in stores)
    return _Split(part, tuple(asg), stores, _used((inv_arg, *fn.inputs), asg,
                                                  [s.expr for s in stores]),
                  _ops(asg, stores), zeros, divides=fused.has_division)  # fmt: skip


def _used(inputs, assignments, exprs) -> dict[str, tuple[int, ...]]:
    """Storage indices of each input that the assignments and ``exprs`` read."""
    index = {s: (a.name, k) for a in inputs for k, s in enumerate(a.flat)}
    used: dict[str, set[int]] = {a.name: set() for a in inputs}
    for e in [a.expr for a in assignments] + list(exprs):
        for sym in e.free_symbols:
            if sym in index:
                name, k = index[sym]
                used[name].add(k)
    return {k: tuple(sorted(v)) for k, v in used.items()}


def _ops(assignments, stores) -> OpCount:
    ops = sum((count_ops(a.expr) for a in assignments), OpCount())
    return sum((count_ops(s.expr) for s in stores), ops)
