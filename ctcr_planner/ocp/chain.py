"""Exact first and second derivatives through a chain of small SX Functions, assembled in MX.

A :class:`Chain` evaluates a computation as calls of small SX *stage* Functions (one RK4 step,
one Jacobi back step, the node's objective and rows) on MX values, and carries along each
quantity q its forward sensitivity dq/dz (sparse, MX) with respect to one input vector z. Its
derivatives are exact, by the chain rule:

* Jacobian: dout/dz = J_F du/dz at every stage, J_F = dF/du the stage's own Jacobian (SX).
* Hessian of L = sum lambda_o . out_o over some stage outputs (second-order adjoint): the
  adjoints lambda of every stage's outputs by a reverse sweep (lambda_u += J_F^T lambda_out),
  then d2L/dz2 = sum over the stages of (du/dz)^T H_F du/dz, H_F = d2 (lambda_out . F(u)) / du2
  the stage's own Hessian (SX) in its few inputs u.

CasADi's AD thus only differentiates a stage in its own inputs (an RK4 step of three tubes: 12),
and generated C holds each stage Function and its derivative Functions (Jacobian, Hessian, the
vector-Jacobian product of each set of seeded outputs) once, whatever the number of stages
(``ocp/node_blocks.py``). The products between them (J_F du/dz, J_F^T lambda and a small stage's
(du/dz)^T H_F du/dz) are SX Functions of the exact sparsities (:func:`structural_function`):
straight-line multiply-adds instead of CasADi's sparse loops, the compiled node Jacobian 29 %
and Hessian 16-25 % faster (6.1 plan, alternated with the MX products; warm solve 17 against
20-23 ms, compile time within the noise).
"""

from __future__ import annotations

import functools
import hashlib
import re
from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass
class Quantity:
    """A column vector of the chain: its value (MX), its sensitivity d value / dz (MX,
    size x nz) and where its adjoint goes: ``source`` = (stage, output) or None (an entry of z
    or a constant: no adjoint needed), ``rows`` its rows in that output (or in z if
    ``from_z``)."""

    value: ca.MX
    sensitivity: ca.MX
    source: tuple | None
    rows: np.ndarray
    from_z: bool = False

    def __getitem__(self, index) -> "Quantity":
        """The entries ``index`` (indexing, not a product with a 0/1 matrix: its 50 columns cost
        CasADi's sparse product a loop each)."""
        rows = np.atleast_1d(np.arange(self.value.numel())[index])
        picked = [int(r) for r in rows]
        return Quantity(self.value[picked], self.sensitivity[picked, :], self.source,
                        self.rows[rows], self.from_z)

    @property
    def size(self) -> int:
        return self.value.numel()


def _selection(rows: np.ndarray, size: int) -> ca.DM:
    """The 0/1 matrix picking ``rows`` out of a vector of ``size`` entries."""
    return ca.DM.triplet(list(range(rows.size)), [int(r) for r in rows], ca.DM.ones(rows.size),
                         rows.size, size)


# A stage's S_u^T H_F S_u in straight-line SX up to this many instructions, else in the MX
# product: all of it in SX made the N = 4 Hessian 328k instructions (compile 145 s against
# 70 s); a limit of 8000 was no faster than 3000 and compiled longer (6.1: 29.5 s).
STRAIGHT_LINE_LIMIT = 3000


def _structural_key(kind: str, arguments: list) -> tuple:
    """(kind, the sparsity of each MX argument, or its value if constant)."""
    return kind, tuple(ca.evalf(a).serialize() if a.is_constant() else a.sparsity().serialize()
                       for a in arguments)


def structural_function(kind: str, build, arguments: list, cache: dict) -> ca.Function:
    """``build(*symbols)`` (a list of SX) as an SX Function whose inputs have the exact
    sparsities of the MX ``arguments`` but the constant ones, which are folded in: generated C
    of straight-line multiply-adds over the structural nonzeros (no sparse loops, no copies).
    The constants must be structure, not data (0/1 selections of z, structural zeros): their
    values are part of the key and of the C. One Function per ``kind`` and sparsity tuple in
    ``cache`` (a Chain's), so identical products share code; ``kind`` must determine ``build``.
    The name is a digest of the key: the same C in every process (the compile cache's key)."""
    constant = [a.is_constant() for a in arguments]
    key = _structural_key(kind, arguments)
    if key not in cache:
        digest = hashlib.sha1(repr(key).encode()).hexdigest()[:12]
        symbols = [ca.SX.sym(f"a{i}", a.sparsity()) for i, a in enumerate(arguments)]
        values = [ca.SX(ca.evalf(a)) if c else x for a, c, x in zip(arguments, constant, symbols)]
        prefix = re.match(r"[a-z]+", kind).group()
        cache[key] = ca.Function(
            f"chain_{prefix}_{digest}", [x for x, c in zip(symbols, constant) if not c],
            ca.cse(build(*values)))
    return cache[key]


def _split_product(sizes: tuple, transposed: bool = False):
    """(J, X_1.., X_k) -> J [X_1; ..; X_k] (J^T if ``transposed``) split into blocks of
    ``sizes`` rows: J S_u into the stage outputs' sensitivities, J^T lambda into the input
    pieces' adjoints."""
    def build(J, *blocks):
        product = ca.mtimes(J.T if transposed else J, ca.vertcat(*blocks))
        rows = np.cumsum((0,) + sizes)
        return [product[int(a):int(b), :] for a, b in zip(rows[:-1], rows[1:])]
    return build


def _congruence(counts: tuple, rest: bool):
    """(H_1, S_1 pieces.., H_2, .., [R]) -> sum_i S_i^T H_i S_i (+ R): S_i the stage's input
    pieces stacked (``counts`` the number of each stage), the upper triangle computed and
    mirrored."""
    def build(*arguments):
        total, at = ca.SX(0), 0
        for count in counts:
            S = ca.vertcat(*arguments[at + 1:at + 1 + count])
            total = total + ca.mtimes([S.T, arguments[at], S])
            at += 1 + count
        upper = ca.triu(total)
        symmetric = upper + ca.tril(upper.T, False)
        return [symmetric + arguments[at] if rest else symmetric]
    return build


_STRAIGHT_LINE_SIZES = {}   # _straight_line_size by its product's key: ints only


def _straight_line_size(count: int, stage_terms: list) -> int:
    """SX instructions of a stage's S_u^T H_F S_u in straight-line code, from a candidate
    Function not kept (the large ones go to the MX product and would only hold memory); the
    count is remembered by the candidate's key, so the full and the partial Hessian of a node
    and every later build of the same chain do not build it again."""
    key = _structural_key(f"hess{count}", stage_terms)
    if key not in _STRAIGHT_LINE_SIZES:
        _STRAIGHT_LINE_SIZES[key] = structural_function(
            f"hess{count}", _congruence((count,), False), stage_terms, {}).n_instructions()
    return _STRAIGHT_LINE_SIZES[key]


def _local_rows(pieces: list, curved: np.ndarray):
    """(piece, the rows of ``curved`` that fall in it, local) for the stacked stage inputs."""
    offset = 0
    for q in pieces:
        yield q, curved[(curved >= offset) & (curved < offset + q.size)] - offset
        offset += q.size


def _touched_sensitivities(pieces: list, curved: np.ndarray) -> list:
    """The sensitivities of the stage input ``pieces``, but a structural zero for a piece none of
    whose rows is ``curved`` (as :func:`_curved_sensitivities`, for a straight-line product: it
    needs no row selection)."""
    return [q.sensitivity if local.size else ca.MX(*q.sensitivity.shape)
            for q, local in _local_rows(pieces, curved)]


def _curved_sensitivities(pieces: list, curved: np.ndarray) -> list:
    """The sensitivities of the stacked stage inputs ``pieces`` at the rows ``curved`` (those of
    the stage Hessian's structural nonzeros), piece by piece: an input the stage is linear in
    (e.g. the leaf's det G, which only the stability rows take, as they are) needs no
    sensitivity in the Hessian, so none is computed for it."""
    return [q.sensitivity if local.size == q.size else q.sensitivity[[int(r) for r in local], :]
            for q, local in _local_rows(pieces, curved) if local.size]


def _differentiated(function: ca.Function, n_differentiable: int) -> tuple:
    """(inputs, u, vectorised outputs) of an SX stage Function: u the first ``n_differentiable``
    inputs stacked."""
    inputs = function.sx_in()
    u = ca.vertcat(*[ca.vec(a) for a in inputs[:n_differentiable]])
    return inputs, u, [ca.vec(o) for o in function.call(inputs)]


@functools.lru_cache(maxsize=None)
def stage_jacobian(function: ca.Function, n_differentiable: int) -> ca.Function:
    """(u.., c..) -> d outputs / du (the outputs stacked) of an SX stage Function whose first
    ``n_differentiable`` inputs u are differentiated and the others c are constants; CSE'd."""
    inputs, u, outputs = _differentiated(function, n_differentiable)
    return ca.Function(f"{function.name()}_jac", inputs,
                       ca.cse([ca.jacobian(ca.vertcat(*outputs), u)]))


@functools.lru_cache(maxsize=None)
def stage_derivatives(function: ca.Function, n_differentiable: int):
    """(jacobian, hessian) of an SX stage Function whose first ``n_differentiable`` inputs u
    are differentiated and the others c are constants: jacobian :func:`stage_jacobian`, hessian
    (u.., c.., lambda..) -> d2 (sum_o lambda_o . output_o) / du2. Each CSE'd (``ca.cse``; as
    :func:`seeded_vjp`): 5-25 % fewer
    instructions (the tangent maps' 24 %), the compiled node Jacobian 1.4x and Hessian 1.1x
    faster per node, and half the Hessian's compile time (6.1 plan: 9 s against 17 s), each
    measured against the same code without CSE in the same minutes."""
    inputs, u, outputs = _differentiated(function, n_differentiable)
    lambdas = [ca.SX.sym(f"lambda{i}", o.numel()) for i, o in enumerate(outputs)]
    lagrangian = sum((ca.dot(lam, o) for lam, o in zip(lambdas, outputs)), ca.SX(0))
    hessian = ca.Function(f"{function.name()}_hess", inputs + lambdas,
                          ca.cse([ca.hessian(lagrangian, u)[0]]))
    return stage_jacobian(function, n_differentiable), hessian


@functools.lru_cache(maxsize=None)
def seeded_vjp(function: ca.Function, n_differentiable: int, seeded: tuple) -> ca.Function:
    """(u.., c.., lambda_o for o in ``seeded``) -> the gradient in u of sum_o lambda_o . output_o
    over the ``seeded`` outputs of a stage Function (:func:`stage_derivatives`' u and c): the
    structural zeros of the outputs left out stay zeros (the leaf's gradient of f has none in
    det G, so a gradient of f sweeps no Jacobi stage)."""
    inputs, u, outputs = _differentiated(function, n_differentiable)
    lambdas = [ca.SX.sym(f"lambda{o}", outputs[o].numel()) for o in seeded]
    lagrangian = sum((ca.dot(lam, outputs[o]) for lam, o in zip(lambdas, seeded)), ca.SX(0))
    name = f"{function.name()}_vjp" + "".join(f"_{o}" for o in seeded)
    # the transposed Jacobian rather than ca.gradient: the same reverse sweep, but sparse
    return ca.Function(name, inputs + lambdas, ca.cse([ca.jacobian(lagrangian, u).T]))


class Chain:
    """Stage calls on MX with forward sensitivities; :meth:`hessian` by the second-order adjoint."""

    def __init__(self, z: ca.MX):
        self.z = z
        self.nz = z.numel()
        # (function, input values, input pieces, constants, J_F, derivatives)
        self._stages = []
        self._products = {}   # structural_function's cache: the products of this chain

    def _product(self, kind: str, build, arguments: list) -> list:
        """The outputs of this chain's :func:`structural_function` called on the non-constant
        ``arguments``."""
        return structural_function(kind, build, arguments, self._products).call(
            [a for a in arguments if not a.is_constant()])

    def variable(self, index) -> Quantity:
        """The entries ``index`` (a slice or indices) of z."""
        rows = np.atleast_1d(np.arange(self.nz)[index])
        select = _selection(rows, self.nz)
        return Quantity(ca.mtimes(select, self.z), ca.MX(select), None, rows, from_z=True)

    def constant(self, value) -> Quantity:
        value = ca.DM(value)
        return Quantity(ca.MX(ca.vec(value)), ca.MX(value.numel(), self.nz), None,
                        np.arange(value.numel()))

    def call(self, function: ca.Function, inputs: list, constants: list,
             derivatives: tuple | None = None) -> list:
        """The outputs (Quantities) of ``function(*inputs, *constants)``; each differentiable input
        is a Quantity or a list of them (concatenated). ``derivatives``: the stage's (jacobian,
        hessian) if not :func:`stage_derivatives` (e.g. a Hessian in closed form)."""
        inputs = [piece if isinstance(piece, list) else [piece] for piece in inputs]
        derivatives = derivatives or stage_derivatives(function, len(inputs))
        jacobian = derivatives[0]
        values = [ca.vertcat(*[q.value for q in pieces]) for pieces in inputs]
        pieces = [q for group in inputs for q in group]
        outputs = function.call([*values, *constants])
        J = jacobian.call([*values, *constants])[0]
        out_sizes = tuple(o.numel() for o in outputs)
        S_out = self._product(f"fwd{'_'.join(map(str, out_sizes))}", _split_product(out_sizes),
                              [J, *(q.sensitivity for q in pieces)])
        stage = len(self._stages)
        self._stages.append((function, values, pieces, constants, J, derivatives))
        quantities = []
        for o, value in enumerate(outputs):
            size = value.numel()
            quantities.append(Quantity(ca.vec(value), S_out[o], (stage, o), np.arange(size)))
        return quantities

    def gradient(self, q: Quantity) -> ca.MX:
        """d q / dz (nz) of a scalar stage output q by a reverse sweep of the stages' transposed
        Jacobian-vector products (no sensitivities needed)."""
        adjoints = {q.source: ca.MX(ca.DM.ones(1))}
        gradient = ca.MX(self.nz, 1)
        for function, values, pieces, constants, _, _, lambdas in self._reverse(adjoints):
            seeded = tuple(o for o, lam in enumerate(lambdas) if lam.nnz())
            vjp = seeded_vjp(function, len(values), seeded)
            lam_u = vjp.call([*values, *constants, *(lambdas[o] for o in seeded)])[0]
            offsets = list(np.cumsum([0] + [q.size for q in pieces]))
            gradient += self._scatter(adjoints, pieces, ca.vertsplit(lam_u, offsets))
        return gradient

    def hessian(self, seeds: list) -> ca.MX:
        """d2 L / dz2 (nz x nz) of L = sum lambda . q over ``seeds``, (Quantity, lambda) pairs of
        whole stage outputs: sum over the stages of S_u^T H_F S_u, S_u = du/dz. A stage whose
        product is at most STRAIGHT_LINE_LIMIT SX instructions goes into one straight-line SX sum;
        the larger ones (the Jacobi back steps, the leaf) into one sparse MX product
        S^T diag(H_F) S of their stacked sensitivities, added to it."""
        adjoints = {q.source: lam for q, lam in seeds}
        sensitivities, hessians, terms, counts = [], [], [], []
        for function, values, pieces, constants, J, derivatives, lambdas in self._reverse(adjoints):
            hessian = derivatives[1]
            if not hessian.sparsity_out(0).is_symmetric():   # _congruence mirrors a triangle
                raise ValueError(f"{hessian.name()}: a stage Hessian must be stored whole")
            curved = np.unique(np.asarray(hessian.sparsity_out(0).row(), dtype=int))
            if curved.size:
                H = hessian.call([*values, *constants, *lambdas])[0]
                stage_terms = [H, *_touched_sensitivities(pieces, curved)]
                if _straight_line_size(len(pieces), stage_terms) <= STRAIGHT_LINE_LIMIT:
                    terms += stage_terms
                    counts.append(len(pieces))
                else:
                    hessians.append(H[curved, curved])
                    sensitivities += _curved_sensitivities(pieces, curved)
            sizes = tuple(q.size for q in pieces)
            self._scatter(adjoints, pieces, self._product(
                f"rev{'_'.join(map(str, sizes))}", _split_product(sizes, transposed=True),
                [J, *lambdas]))
        rest = []
        if hessians:
            S = ca.vertcat(*sensitivities)
            rest = [ca.mtimes([S.T, ca.diagcat(*hessians), S])]
        if not counts:
            return rest[0] if rest else ca.MX(self.nz, self.nz)
        return self._product(f"hess{'_'.join(map(str, counts))}_{len(rest)}",
                               _congruence(tuple(counts), bool(rest)), [*terms, *rest])[0]

    def _reverse(self, adjoints: dict):
        """The stages last to first that reach a seeded output, each with the adjoints of its
        outputs (``adjoints``, keyed by source, filled in by the caller as it goes). A stage whose
        adjoints are all structural zeros (a seed's zero rows, e.g. the stability rows of a
        partial Hessian) is skipped: it adds nothing."""
        for stage in range(len(self._stages) - 1, -1, -1):
            function = self._stages[stage][0]
            if any(adjoints[(stage, o)].nnz() for o in range(function.n_out())
                   if (stage, o) in adjoints):
                lambdas = [adjoints.get((stage, o), ca.MX(function.numel_out(o), 1))
                           for o in range(function.n_out())]
                yield (*self._stages[stage], lambdas)

    def _scatter(self, adjoints: dict, pieces: list, parts: list) -> ca.MX:
        """Adds the adjoints ``parts`` of a stage's input pieces to their sources; returns the part
        that falls on z itself (nz)."""
        on_z = ca.MX(self.nz, 1)
        for q, part in zip(pieces, parts):
            if q.source is not None and part.nnz():
                function_out = self._stages[q.source[0]][0]
                scatter = _selection(q.rows, function_out.numel_out(q.source[1])).T
                contribution = ca.mtimes(scatter, part)
                adjoints[q.source] = (adjoints[q.source] + contribution if q.source in adjoints
                                      else contribution)
            elif q.from_z:
                on_z += ca.mtimes(_selection(q.rows, self.nz).T, part)
        return on_z
