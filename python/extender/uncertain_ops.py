"""LFT arithmetic of uncertain elements and systems, as MATLAB's uss algebra does it.

Every operand (a ``ureal``/``ucomplex``/``ultidyn`` element, an
:class:`~extender.uncertain.UncertainPlant`, a number, a numpy array, a
``control.StateSpace`` or ``TransferFunction``) is an upper LFT: a system P from
[w; u] to [z; y] with w = Δ z. A sum, product, feedback or stack of LFTs is again one:
the operands' P are wired by signal name (:func:`extender.uncertain._connect`, exact,
algebraic loops solved) and their Δ stacked. An element that appears in several operands
keeps one block whose channels add up (a repeated real or complex scalar, δ I_n, as
MATLAB's block count grows); an ``ultidyn`` can appear once only (a repeated full block
is outside the ``mussv`` structure). The inverse keeps the same Δ and swaps the external
input and output of P, which needs the nominal feedthrough D_yu to be invertible.

Hand-written because python-control has no uncertain systems; the wiring reuses the
exact interconnection of :mod:`extender.uncertain`.

Examples
--------
>>> from extender.uncertain import ureal
>>> k = ureal("k", 2.0, percent=20)
>>> inv = 1 / k
>>> float(usubs(inv, {"k": 2.2}).D[0, 0]) == 1 / 2.2
True
>>> (k * k).blk.tolist()                       # the same ureal twice: a repeated block
[[-2, 0]]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import control
import numpy as np

from .uncertain import (
    UComplex,
    ULTIDyn,
    UncertainPlant,
    UReal,
    _connect,
    _Element,
    _static,
    vector,
)

__all__ = [
    "append",
    "blkdiag",
    "feedback",
    "inv",
    "parallel",
    "series",
    "usample",
    "usubs",
    "uss",
]

Element = UReal | UComplex | ULTIDyn
_NUMBER = (int, float, np.integer, np.floating)


def uss(x: object) -> UncertainPlant:
    """``x`` as an uncertain system (MATLAB ``uss``): an UncertainPlant with its blocks.

    Parameters
    ----------
    x : UncertainPlant, ureal/ucomplex/ultidyn, number, array, StateSpace or TransferFunction
        A number or a 2-D array is a static gain (rows: outputs); an element is the
        1×1 (or, for ``ultidyn``, shape-sized) system ``y = p u``.

    Returns
    -------
    UncertainPlant
        Inputs [w…, u…], outputs [z…, y…]; no blocks for a certain ``x``.

    Examples
    --------
    >>> from extender.uncertain import ureal
    >>> u = uss(ureal("k", 3.0, plusminus=1.0))
    >>> u.blk.tolist(), u.P.input_labels, float(u.nominal().D[0, 0])
    ([[-1, 0]], ['w_k', 'u'], 3.0)
    """
    if isinstance(x, UncertainPlant):
        return x
    if isinstance(x, _Element):
        el: Element = x  # type: ignore[assignment]
        from .uncertain import assemble

        r, c = el.shape if isinstance(el, ULTIDyn) else (1, 1)
        return assemble([el.block(vector("u", c), vector("y", r))], inputs=["u"], outputs=["y"])
    if isinstance(x, bool):
        raise TypeError(f"uss: x is a bool ({x!r}); expected a number, an array or a system")
    if isinstance(x, control.LTI) and not isinstance(x, control.FrequencyResponseData):
        try:
            sys = control.ss(x)
        except ValueError as err:  # python-control: "transfer function is non-proper"
            raise ValueError(
                f"uss: {x!r} is not proper ({err}); expected a proper system"
            ) from None
    elif isinstance(x, _NUMBER + (complex, np.ndarray, list, tuple)):
        d = np.asarray(x)
        if np.iscomplexobj(d) or d.ndim > 2 or d.dtype == object or d.size == 0:
            raise TypeError(
                f"uss: x = {x!r}; expected a real number or a real 2-D array (a static gain)"
            )
        d = np.atleast_2d(d.astype(float))
        if not np.all(np.isfinite(d)):
            raise ValueError(f"uss: x = {x!r}; expected finite values")
        sys = _static(d, vector("u", d.shape[1]), vector("y", d.shape[0]))
    else:
        raise TypeError(
            f"uss: x is {type(x).__name__}; expected an UncertainPlant, an uncertain element, "
            "a number, an array, a control.StateSpace or a TransferFunction"
        )
    blk = np.zeros((0, 2), dtype=int)
    return UncertainPlant(sys, blk, (), ())


# --------------------------------------------------------------------------------------
# Wiring: operands with tagged channel names, connected by name
# --------------------------------------------------------------------------------------
class _Tagged:
    """One operand with unique channel names: w/z per block, u/y for the external side."""

    def __init__(self, up: UncertainPlant, tag: str) -> None:
        P = up.P
        self.up = up
        nin, nout = P.ninputs - up.nw, P.noutputs - up.nz
        self.w = [f"{tag}w{i}" for i in range(up.nw)]
        self.z = [f"{tag}z{i}" for i in range(up.nz)]
        self.u = [f"{tag}u{i}" for i in range(nin)]
        self.y = [f"{tag}y{i}" for i in range(nout)]
        self.sys = control.ss(P.A, P.B, P.C, P.D, P.dt, inputs=self.w + self.u,
                              outputs=self.z + self.y)  # fmt: skip
        self.in_labels = list(P.input_labels[up.nw :])
        self.out_labels = list(P.output_labels[up.nz :])

    def rewire(self, u: Sequence[str] | None = None, y: Sequence[str] | None = None) -> Any:
        """The system with its external inputs/outputs renamed (to connect them)."""
        ins = self.w + (list(u) if u is not None else self.u)
        outs = self.z + (list(y) if y is not None else self.y)
        s = self.sys
        return control.ss(s.A, s.B, s.C, s.D, s.dt, inputs=ins, outputs=outs)


def _timebase(ops: Sequence[_Tagged], caller: str) -> Any:
    """The common dt of the operands (a static continuous operand, as a number becomes,
    takes any timebase; a static discrete one keeps its own)."""
    dts = {
        0 if op.sys.dt is None else op.sys.dt
        for op in ops
        if op.sys.nstates or op.sys.dt not in (0, None)
    }
    if len(dts) > 1:
        raise ValueError(
            f"{caller}: the operands have sampling periods {sorted(map(str, dts))} (dt, s); "
            "expected one timebase (discretize the continuous ones with control.c2d)"
        )
    return dts.pop() if dts else 0


def _merge_blocks(
    ops: Sequence[_Tagged], caller: str
) -> tuple[list[Element], list[tuple[int, int]], list[str], list[str], list[str], list[str]]:
    """One block per element name over all operands, channels of repeated uses joined."""
    order: dict[str, Element] = {}
    w_of: dict[str, list[str]] = {}
    z_of: dict[str, list[str]] = {}
    for op in ops:
        i = j = 0
        for el, (r, c) in zip(op.up.elements, op.up.sizes, strict=True):
            if el.name in order and order[el.name] != el:
                raise ValueError(
                    f"{caller}: two different uncertain elements are named {el.name!r}"
                )
            if el.name in order and isinstance(el, ULTIDyn):
                raise ValueError(
                    f"{caller}: the ultidyn {el.name!r} appears in two operands; a repeated "
                    "full block is not a mussv structure (use two ultidyn elements)"
                )
            order.setdefault(el.name, el)
            w_of.setdefault(el.name, []).extend(op.w[i : i + r])
            z_of.setdefault(el.name, []).extend(op.z[j : j + c])
            i, j = i + r, j + c
    elements = list(order.values())
    sizes = [(len(w_of[n]), len(z_of[n])) for n in order]
    w_in = [w for n in order for w in w_of[n]]
    z_in = [z for n in order for z in z_of[n]]
    w_lab, z_lab = [], []
    for el, (r, c) in zip(elements, sizes, strict=True):
        w_lab += [f"w_{el.name}"] if r == 1 else [f"w_{el.name}[{i}]" for i in range(r)]
        z_lab += [f"z_{el.name}"] if c == 1 else [f"z_{el.name}[{i}]" for i in range(c)]
    return elements, sizes, w_in, z_in, w_lab, z_lab


def _unique(labels: Sequence[str], base: str, taken: Sequence[str]) -> list[str]:
    """``labels`` if they are unique and free, else ``base[i]`` (as python-control names)."""
    labels = list(labels)
    if len(set(labels)) == len(labels) and not set(labels) & set(taken):
        return labels
    return vector(base, len(labels))


def _build(
    ops: Sequence[_Tagged],
    parts: Sequence[Any],
    inputs: Sequence[str],
    outputs: Sequence[str],
    labels: tuple[Sequence[str], Sequence[str]],
    caller: str,
) -> UncertainPlant:
    """Connect ``parts`` (the operands rewired, and junctions) into one UncertainPlant."""
    dt = _timebase(ops, caller)
    elements, sizes, w_in, z_in, w_lab, z_lab = _merge_blocks(ops, caller)
    sys = _connect(list(parts), w_in + list(inputs), z_in + list(outputs))  # dt: below
    ins = _unique(labels[0], "u", w_lab + z_lab)
    outs = _unique(labels[1], "y", w_lab + z_lab)
    P = control.ss(sys.A, sys.B, sys.C, sys.D, dt, inputs=w_lab + ins, outputs=z_lab + outs)
    blk = [[1, 0] if (el.kind == "dynamic" and (r, c) == (1, 1)) else
           ([r, c] if el.kind == "dynamic" else [-r if el.kind == "real" else r, 0])
           for el, (r, c) in zip(elements, sizes, strict=True)]  # fmt: skip
    blk_arr = np.array(blk, dtype=int).reshape(-1, 2)
    units: dict[str, str] = {}
    for op in ops:
        units.update({k: v for k, v in op.up.units.items() if k in ins or k in outs})
    return UncertainPlant(P, blk_arr, tuple(elements), tuple(sizes), units)


def _gain(n_out: int, n_in: int, mat: np.ndarray, ins: Sequence[str], outs: Sequence[str]) -> Any:
    return _static(np.asarray(mat, dtype=float).reshape(n_out, n_in), list(ins), list(outs))


def _dims(up: UncertainPlant) -> tuple[int, int]:
    """(outputs, inputs) of the external part."""
    return up.P.noutputs - up.nz, up.P.ninputs - up.nw


def _expand_scalar(a: UncertainPlant, n: int) -> UncertainPlant:
    """A 1×1 operand as ``a · I_n`` (MATLAB's scalar expansion)."""
    return a if n == 1 else append(*([a] * n))


# --------------------------------------------------------------------------------------
# The operations
# --------------------------------------------------------------------------------------
def _mul(a: object, b: object) -> UncertainPlant:
    """``a * b``: the series connection y = a (b u)."""
    A, B = uss(a), uss(b)
    (pa, ma), (pb, mb) = _dims(A), _dims(B)
    if ma != pb:
        if (pa, ma) == (1, 1):
            A = _expand_scalar(A, pb)
        elif (pb, mb) == (1, 1):
            B = _expand_scalar(B, ma)
        else:
            raise ValueError(
                f"*: a has {ma} inputs but b has {pb} outputs; expected them equal (a * b "
                "feeds b's outputs into a's inputs) or a 1x1 operand"
            )
    ta, tb = _Tagged(A, "a"), _Tagged(B, "b")
    return _build([ta, tb], [ta.rewire(u=tb.y), tb.sys], tb.u, ta.y,
                  (tb.in_labels, ta.out_labels), "*")  # fmt: skip


def _add(a: object, b: object) -> UncertainPlant:
    """``a + b``: the parallel connection y = a u + b u."""
    A, B = uss(a), uss(b)
    if _dims(A) != _dims(B):
        if _dims(A) == (1, 1) and not A.nw and not A.P.nstates:  # a number: to every entry
            A = uss(float(A.P.D[0, 0]) * np.ones(_dims(B)))
        elif _dims(B) == (1, 1) and not B.nw and not B.P.nstates:
            B = uss(float(B.P.D[0, 0]) * np.ones(_dims(A)))
        else:
            raise ValueError(
                f"+: a is {_dims(A)[0]}x{_dims(A)[1]} and b is {_dims(B)[0]}x{_dims(B)[1]} "
                "(outputs x inputs); expected the same size"
            )
    ta, tb = _Tagged(A, "a"), _Tagged(B, "b")
    p, m = _dims(A)
    u, y = vector("in", m), vector("out", p)
    junction = _gain(p, 2 * p, np.hstack([np.eye(p), np.eye(p)]), ta.y + tb.y, y)
    parts = [ta.rewire(u=u), tb.rewire(u=u), junction]
    return _build([ta, tb], parts, u, y, (ta.in_labels, ta.out_labels), "+")


def _neg(a: object) -> UncertainPlant:
    A = uss(a)
    return _mul(-np.eye(_dims(A)[0]), A)


def inv(a: object) -> UncertainPlant:
    """The inverse system of a square uncertain system (``1/x``, MATLAB ``inv``).

    Exact for every Δ: the LFT keeps its blocks and solves its y equation for u,
    u = D22⁻¹ (y − C2 x − D21 w), which needs the nominal feedthrough D22 (external
    inputs to outputs) to be invertible.

    Raises
    ------
    ValueError
        ``a`` is not square, or its nominal feedthrough is singular (a strictly proper
        system, or a nominal value 0).

    Examples
    --------
    >>> from extender.uncertain import ureal
    >>> k = ureal("k", 4.0, percent=50)
    >>> float(usubs(inv(k), {"k": 5.0}).D[0, 0])
    0.2
    """
    A = uss(a)
    p, m = _dims(A)
    if p != m:
        raise ValueError(f"inv: the system is {p}x{m} (outputs x inputs); expected a square one")
    P, nw, nz = A.P, A.nw, A.nz
    D22 = P.D[nz:, nw:]
    if np.linalg.matrix_rank(D22) < m or np.linalg.cond(D22) > 1e12:
        raise ValueError(
            f"inv: the nominal feedthrough D (inputs to outputs) is singular "
            f"(D = {np.array2string(D22, precision=4)}); expected an invertible one (the "
            "inverse of a strictly proper system, or of a nominal value 0, is not proper)"
        )
    Di = np.linalg.inv(D22)
    A0, B1, B2 = P.A, P.B[:, :nw], P.B[:, nw:]
    C1, C2 = P.C[:nz], P.C[nz:]
    D11, D12, D21 = P.D[:nz, :nw], P.D[:nz, nw:], P.D[nz:, :nw]
    # u = Di (y - C2 x - D21 w): substitute into x' and z, keep y as the new input
    An = A0 - B2 @ Di @ C2
    Bn = np.hstack([B1 - B2 @ Di @ D21, B2 @ Di])
    Cn = np.vstack([C1 - D12 @ Di @ C2, -Di @ C2])
    Dn = np.block([[D11 - D12 @ Di @ D21, D12 @ Di], [-Di @ D21, Di]])
    ins = list(P.input_labels[:nw]) + _unique(P.output_labels[nz:], "u", P.input_labels[:nw])
    outs = list(P.output_labels[:nz]) + _unique(P.input_labels[nw:], "y", P.output_labels[:nz])
    Pn = control.ss(An, Bn, Cn, Dn, P.dt, inputs=ins, outputs=outs)
    return UncertainPlant(Pn, A.blk.copy(), A.elements, A.sizes, dict(A.units))


def _power(a: object, n: object) -> UncertainPlant:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise TypeError(f"**: the exponent is {n!r}; expected an integer")
    A = uss(a)
    p, m = _dims(A)
    if p != m:
        raise ValueError(f"**: the system is {p}x{m}; expected a square one")
    if n == 0:
        return uss(np.eye(p))
    base = inv(A) if n < 0 else A
    out = base
    for _ in range(abs(int(n)) - 1):
        out = _mul(out, base)
    return out


def series(a: object, b: object) -> UncertainPlant:
    """``b * a``: ``a`` first, then ``b`` (MATLAB ``series(sys1, sys2)``).

    Examples
    --------
    >>> from extender.uncertain import ureal
    >>> k = ureal("k", 2.0, percent=10)
    >>> float(usubs(series(k, 3.0), {"k": 2.1}).D[0, 0])
    6.300000000000001
    """
    return _mul(b, a)


def parallel(a: object, b: object) -> UncertainPlant:
    """``a + b`` (MATLAB ``parallel(sys1, sys2)``).

    Examples
    --------
    >>> from extender.uncertain import ureal
    >>> float(usubs(parallel(ureal("k", 2.0, percent=10), 1.0), {"k": 2.1}).D[0, 0])
    3.1
    """
    return _add(a, b)


def feedback(a: object, b: object = 1.0, sign: int = -1) -> UncertainPlant:
    """The feedback loop y = a e, e = u + sign · b y (MATLAB ``feedback(sys1, sys2, sign)``).

    Parameters
    ----------
    a, b : uncertain or certain systems (see :func:`uss`)
        Forward path (p×m) and feedback path (m×p); default ``b = 1``.
    sign : {-1, +1}
        Feedback sign; −1 (negative feedback) as MATLAB's default.

    Examples
    --------
    >>> from extender.uncertain import ureal
    >>> k = ureal("k", 3.0, percent=10)
    >>> float(usubs(feedback(k), {"k": 3.0}).D[0, 0])       # k / (1 + k)
    0.75
    """
    if sign not in (-1, 1) or isinstance(sign, bool):
        raise ValueError(f"feedback: sign = {sign!r}; expected -1 (negative) or +1 (positive)")
    A, B = uss(a), uss(b)
    (pa, ma), (pb, mb) = _dims(A), _dims(B)
    if (pb, mb) == (1, 1) and (pa, ma) != (1, 1):
        B = _expand_scalar(B, ma) if pa == ma else B
        pb, mb = _dims(B)
    if (pb, mb) != (ma, pa):
        raise ValueError(
            f"feedback: a is {pa}x{ma}, b is {pb}x{mb} (outputs x inputs); expected b "
            f"{ma}x{pa} (it feeds a's outputs back to its inputs)"
        )
    ta, tb = _Tagged(A, "a"), _Tagged(B, "b")
    u = vector("in", ma)
    e = [f"e{i}" for i in range(ma)]
    junction = _gain(ma, 2 * ma, np.hstack([np.eye(ma), sign * np.eye(ma)]), u + tb.y, e)
    parts = [ta.rewire(u=e), tb.rewire(u=ta.y), junction]
    return _build([ta, tb], parts, u, ta.y, (ta.in_labels, ta.out_labels), "feedback")


def append(*systems: object) -> UncertainPlant:
    """The block-diagonal stack diag(sys1, sys2, …) (MATLAB ``append`` / ``blkdiag``).

    Examples
    --------
    >>> from extender.uncertain import ureal
    >>> k = ureal("k", 2.0, percent=10)
    >>> s = append(k, 5.0, k)
    >>> s.blk.tolist(), usubs(s, {"k": 2.0}).D.diagonal().tolist()
    ([[-2, 0]], [2.0, 5.0, 2.0])
    """
    if not systems:
        raise ValueError("append: expected at least one system")
    ups = [uss(s) for s in systems]
    tags = [_Tagged(up, f"s{i}_") for i, up in enumerate(ups)]
    ins = [u for t in tags for u in t.u]
    outs = [y for t in tags for y in t.y]
    labels = (
        [lab for t in tags for lab in t.in_labels],
        [lab for t in tags for lab in t.out_labels],
    )
    return _build(tags, [t.sys for t in tags], ins, outs, labels, "append")


#: MATLAB's name for the same stack.
blkdiag = append


# --------------------------------------------------------------------------------------
# Substitution and sampling
# --------------------------------------------------------------------------------------
def _normalised(el: Element, n: tuple[int, int], value: object) -> Any:
    """The normalised block value (δ I_n, or Δ̂ = Δ / bound) for an element-unit value."""
    r, c = n
    if isinstance(el, ULTIDyn):
        if isinstance(value, control.LTI):
            d = control.ss(value)
            if (d.noutputs, d.ninputs) != (r, c):
                raise ValueError(f"usubs: {el.name!r} is {r}x{c}; the system given is "
                                 f"{d.noutputs}x{d.ninputs}")  # fmt: skip
            return d * (1.0 / el.bound)
        arr = np.asarray(value)
        if arr.size != r * c or np.iscomplexobj(arr) or not np.all(np.isfinite(arr)):
            raise ValueError(f"usubs: {el.name!r} = {value!r}; expected a real finite {r}x{c} "
                             "matrix or an LTI system")  # fmt: skip
        return arr.reshape(r, c).astype(float) / el.bound
    if isinstance(value, bool) or not isinstance(value, _NUMBER):
        raise ValueError(
            f"usubs: {el.name!r} = {value!r}; expected a real number (the {el.kind} "
            "parameter's value; a complex value gives a complex system: use freqresp)"
        )
    delta = complex(el.normalize(float(value)))  # real for a real value of either kind
    return delta.real * np.eye(r)


def usubs(
    usys: object, values: Mapping[str, object] | None = None, **more: object
) -> control.StateSpace | UncertainPlant:
    """Substitute values for named uncertain elements (MATLAB ``usubs``).

    Parameters
    ----------
    usys : UncertainPlant or uncertain element
        The uncertain system.
    values : mapping of element name to value, optional
        Values in the element's own unit: a real number for ``ureal`` and (on its real
        diameter) ``ucomplex``; a real matrix or a ``control`` LTI system (Δ itself,
        not normalised) for ``ultidyn``. Keyword arguments add to it.

    Returns
    -------
    control.StateSpace or UncertainPlant
        The certain system when every element got a value, else an UncertainPlant of
        the remaining elements.

    Examples
    --------
    >>> from extender.uncertain import ureal
    >>> k, m = ureal("k", 2.0, percent=10), ureal("m", 1.0, percent=10)
    >>> half = usubs(k * m, k=2.1)                    # m still uncertain
    >>> [el.name for el in half.elements], float(usubs(half, m=1.0).D[0, 0])
    (['m'], 2.1)
    """
    up = uss(usys)
    vals = {**(values or {}), **more}
    known = [el.name for el in up.elements]
    unknown = sorted(set(vals) - set(known))
    if unknown:
        raise ValueError(f"usubs: no uncertain element named {unknown}; usys has {known}")
    t = _Tagged(up, "s")
    parts = [t.sys]
    kept: list[int] = []  # indices of the elements left uncertain
    kept_w: list[int] = []
    kept_z: list[int] = []
    i = j = 0
    for k, (el, (r, c)) in enumerate(zip(up.elements, up.sizes, strict=True)):
        ws, zs = list(range(i, i + r)), list(range(j, j + c))
        i, j = i + r, j + c
        if el.name not in vals:
            kept.append(k)
            kept_w, kept_z = kept_w + ws, kept_z + zs
            continue
        d = _normalised(el, (r, c), vals[el.name])
        wn, zn = [t.w[q] for q in ws], [t.z[q] for q in zs]
        if isinstance(d, control.StateSpace):
            parts.append(control.ss(d.A, d.B, d.C, d.D, d.dt, inputs=zn, outputs=wn))
        else:
            parts.append(_static(d, zn, wn))
    sys = _connect(parts, [t.w[q] for q in kept_w] + t.u, [t.z[q] for q in kept_z] + t.y)
    dt = up.P.dt
    ins, outs = list(up.P.input_labels[up.nw :]), list(up.P.output_labels[up.nz :])
    if not kept:
        return control.ss(sys.A, sys.B, sys.C, sys.D, dt, inputs=ins, outputs=outs)
    w_lab = [up.P.input_labels[q] for q in kept_w]
    z_lab = [up.P.output_labels[q] for q in kept_z]
    P = control.ss(sys.A, sys.B, sys.C, sys.D, dt, inputs=w_lab + ins, outputs=z_lab + outs)
    blk = np.asarray(up.blk, dtype=int).reshape(-1, 2)[kept]
    elements = tuple(up.elements[k] for k in kept)
    sizes = tuple(up.sizes[k] for k in kept)
    return UncertainPlant(P, blk, elements, sizes, dict(up.units))


def _dynamic_sample(
    rng: np.random.Generator, el: ULTIDyn, band: tuple[float, float, bool], dt: Any
) -> Any:
    """g · x q(s) yᵀ (see :func:`usample`): one state, ‖·‖∞ = g ≤ bound."""
    x, y = rng.standard_normal(el.shape[0]), rng.standard_normal(el.shape[1])
    x, y = x / np.linalg.norm(x), y / np.linalg.norm(y)
    g = el.bound * rng.uniform()
    wmin, wmax, default_band = band
    # the default band [wmax/1e4, wmax] as the draw always was (bit-equal samples)
    span = 4.0 if default_band else float(np.log10(wmax / wmin))
    a = wmax * 10.0 ** rng.uniform(-span, 0.0)
    sign = 1.0 if rng.uniform() < 0.5 else -1.0
    discrete = _is_discrete(dt)
    if discrete:
        a = min(a, 0.9 * np.pi / float(dt))  # below Nyquist, where Tustin can place it
    # q(s) = sign·(a − s)/(a + s) = sign·(−1 + 2a/(s + a)); Δ = g x q yᵀ
    A, B = np.array([[-a]]), y[None, :]
    C, D = g * 2.0 * a * sign * x[:, None], -sign * g * np.outer(x, y)
    sys = control.ss(A, B, C, D)
    if discrete:
        sys = control.c2d(sys, float(dt), method="tustin", prewarp_frequency=a)
    return sys


def _is_discrete(dt: Any) -> bool:
    return bool(dt) and not isinstance(dt, bool) and dt > 0


def _allpass_column(phases: np.ndarray, mags: np.ndarray, w0: float) -> tuple[np.ndarray, ...]:
    """(A, B, C, D) of the column q(s) with q_i(s) = m_i · s_i (a_i − s)/(a_i + s), one
    state per entry, and q_i(jω0) = m_i e^{jφ_i}: |q_i(jω)| = m_i at every ω.

    The phase of (a − jω)/(a + jω) is −2 atan(ω/a), onto (−π, 0) as a runs over (0, ∞);
    the sign s_i = −1 adds π: φ ∈ (−π, 0) takes s = +1, a = ω0 / tan(−φ/2); φ ∈ [0, π]
    takes s = −1, a = ω0 / tan((π − φ)/2). A phase within 1e-9 of 0 or π gives the
    static gain ±m_i (no state: its pole would leave every sensible scale).
    """
    n = phases.size
    poles, signs, dyn = np.zeros(n), np.ones(n), np.zeros(n, dtype=bool)
    for i, phi in enumerate(np.angle(np.exp(1j * phases))):  # wrapped into (−π, π]
        if abs(phi) < 1e-9 or abs(abs(phi) - np.pi) < 1e-9:
            signs[i] = 1.0 if abs(phi) < 1e-9 else -1.0
            continue
        signs[i], half = (1.0, -phi / 2.0) if phi < 0 else (-1.0, (np.pi - phi) / 2.0)
        poles[i], dyn[i] = w0 / np.tan(half), True
    k = int(dyn.sum())
    # s (a − s)/(a + s) = s (−1 + 2a/(s + a)): a diagonal of first-order states
    A = np.diag(-poles[dyn])
    B = np.eye(n)[dyn].reshape(k, n)
    C = (np.eye(n)[:, dyn] * (2.0 * poles[dyn] * signs[dyn] * mags[dyn])).reshape(n, k)
    D = np.diag(np.where(dyn, -1.0, 1.0) * signs * mags)
    return A, B, C, D


def _unit_complex(rng: np.random.Generator, n: int) -> np.ndarray:
    """A complex unit vector uniform on the sphere of C^n (a normalised complex Gaussian)."""
    v = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    return v / np.linalg.norm(v)


def _boundary_sample(
    rng: np.random.Generator, el: ULTIDyn, band: tuple[float, float, bool], dt: Any
) -> control.StateSpace:
    """A Δ on the ball's boundary: ‖Δ(jω)‖ = bound at every ω, Δ(jω0) = bound · u vᴴ.

    ω0 log-uniform in [wmin, wmax] (clipped below 0.9 of Nyquist on a sampled plant),
    u, v uniform complex unit vectors (a uniform phase for a 1×1 block). The worst Δ of
    a full complex block at one frequency is rank one, bound · u vᴴ (the μ lower bound's
    maximiser), and by the maximum modulus principle a worst case over ‖Δ‖∞ ≤ bound lies
    on |Δ(jω)| = bound; a real stable Δ(s) = bound · α(s) β(s)ᵀ interpolates it, α and β
    columns of first-order all-passes scaled by |u_i|, |v_j| (the construction in the
    necessity proof of the small-gain theorem, Zhou, Doyle & Glover, *Robust and Optimal
    Control*, 1996; hand-written: python-control has no such interpolant).
    u vᴴ is unchanged by u → u c, v → v c (|c| = 1): v_0 made real and ≥ 0 saves a state,
    so a 1×1 sample has one state and an r×c one at most r + c − 1.
    """
    wmin, wmax, _ = band
    discrete = _is_discrete(dt)
    if discrete:
        wmax = min(wmax, 0.9 * np.pi / float(dt))
        wmin = min(wmin, wmax)
    w0 = float(np.exp(rng.uniform(np.log(wmin), np.log(wmax))))
    u, v = _unit_complex(rng, el.shape[0]), _unit_complex(rng, el.shape[1])
    c = np.exp(-1j * np.angle(v[0]))
    u, v = u * c, v * c
    # Δ(jω0) = bound · u vᴴ: α_i(jω0) = u_i, β_j(jω0) = conj(v_j)
    Aa, Ba, Ca, Da = _allpass_column(np.angle(u), el.bound * np.abs(u), w0)
    Ab, Bb, Cb, Db = _allpass_column(-np.angle(v), np.abs(v), w0)
    # Δ = α(s) β(s)ᵀ: the row β (c inputs to one scalar m = Σ β_j u_j), then the column α
    # (m to r outputs), in series: x = [x_α; x_β]
    Ca_r, Da_r = Ca, Da @ np.ones((el.shape[0], 1))  # column α: r×1
    Ba_r = Ba @ np.ones((el.shape[0], 1))
    Cb_r, Db_r = np.ones((1, el.shape[1])) @ Cb, np.ones((1, el.shape[1])) @ Db  # row β: 1×c
    A = np.block([[Aa, Ba_r @ Cb_r], [np.zeros((Ab.shape[0], Aa.shape[0])), Ab]])
    B = np.vstack([Ba_r @ Db_r, Bb])
    C = np.hstack([Ca_r, Da_r @ Cb_r])
    sys = control.ss(A, B, C, Da_r @ Db_r)
    if discrete:
        # Tustin prewarped at ω0 keeps the value at ω0 and maps jR onto the unit circle:
        # |Δ(e^{jωT})| is still bound at every ω, the poles inside the unit circle
        sys = control.c2d(sys, float(dt), method="tustin", prewarp_frequency=w0)
    return sys


def _check_in_ball(sys: control.StateSpace, el: ULTIDyn) -> None:
    """Every dynamic sample verified stable with ‖Δ‖∞ ≤ bound (1 + 1e-9) (SLICOT AB13DD
    through ``control.linfnorm``, tol 1e-10), so that no sample leaves the set."""
    if sys.nstates:
        eig = np.linalg.eigvals(sys.A)
        stable = np.all(np.abs(eig) < 1.0) if _is_discrete(sys.dt) else np.all(eig.real < 0)
        norm = float(control.linfnorm(sys, tol=1e-10)[0]) if stable else np.inf
    else:
        norm = float(np.linalg.norm(sys.D, 2))
    if not norm <= el.bound * (1 + 1e-9):
        raise RuntimeError(
            f"usample: the sample of {el.name!r} has H-infinity norm {norm!r} (unstable: inf);"
            f" expected at most its bound {el.bound!r}: a defect of the sampler, please report"
        )


def _real_draw(rng: np.random.Generator, method: str, lo: float, hi: float) -> float:
    """A real parameter's value: uniform in [lo, hi]; with ``"boundary"``, half of the
    draws at an end (either, equally likely), where a worst case monotone in the
    parameter lies, the other half uniform so that an interior worst case is reached."""
    if method == "boundary" and rng.uniform() < 0.5:
        return float(lo if rng.uniform() < 0.5 else hi)
    return float(rng.uniform(lo, hi))


def _sample_band(wmin: object, wmax: object) -> tuple[float, float, bool]:
    """(wmin, wmax, default?) checked: 0 < wmin <= wmax < inf (rad/s)."""
    if isinstance(wmax, bool) or not isinstance(wmax, _NUMBER) or not 0 < wmax < np.inf:
        raise ValueError(f"usample: wmax = {wmax!r}; expected a finite frequency > 0 (rad/s)")
    if wmin is None:
        return float(wmax) / 1e4, float(wmax), True
    if isinstance(wmin, bool) or not isinstance(wmin, _NUMBER) or not 0 < wmin <= wmax:
        raise ValueError(
            f"usample: wmin = {wmin!r}; expected a frequency in (0, wmax = {wmax!r}] (rad/s)"
        )
    return float(wmin), float(wmax), False


def usample(
    usys: object,
    n: int = 1,
    *,
    seed: int = 0,
    state_dimension: int | None = None,
    wmax: float = 100.0,
    wmin: float | None = None,
    method: str = "random",
) -> tuple[list[control.StateSpace], list[dict[str, Any]]]:
    """Random samples of an uncertain system (MATLAB ``usample``), reproducible by ``seed``.

    Each ``ureal`` is drawn uniformly in [lo, hi]; each ``ucomplex`` uniformly on its
    disk's real diameter (a python-control StateSpace is real; MATLAB's complex samples
    are not representable). Each ``ultidyn`` Δ (shape r×c, ‖Δ‖∞ ≤ bound):

    - ``method="random"`` (default, MATLAB's kind of draw: random systems scaled into the
      ball), with ``state_dimension=0`` (or None), a real static matrix of random
      direction and gain uniform in [0, bound]; with ``state_dimension=1`` (MATLAB's
      default ``SampleStateDimension``), the one-state system g · q(s) · x yᵀ: x, y random
      real unit vectors, g uniform in [0, bound], q a first-order all-pass
      ±(a − s)/(a + s) of random sign with its pole a log-uniform in [wmin, wmax] rad/s
      (``‖Δ‖∞ = g``; on a sampled plant the Tustin map of it, prewarped so that the pole
      stays a rad/s). Most of these lie inside the ball, away from the worst cases.
    - ``method="boundary"``: samples on the ball's boundary, where the worst cases are
      (maximum modulus principle): ‖Δ(jω)‖ = bound at every ω and Δ(jω0) = bound · u vᴴ
      at an interpolation frequency ω0 log-uniform in [wmin, wmax], u and v uniform
      complex unit vectors (for a 1×1 block a uniform phase e^{jθ}). Realised as
      bound · α(s) β(s)ᵀ, α and β columns of first-order all-passes: one state for a
      1×1 block, at most r + c − 1 for r×c (``state_dimension`` must be left None). On a
      sampled plant ω0 stays below 0.9 of Nyquist and the sample is the Tustin map
      prewarped at ω0 (still on the boundary).

    Every dynamic sample is verified stable with H∞ norm ≤ bound · (1 + 1e-9).

    Parameters
    ----------
    usys : UncertainPlant or uncertain element
    n : int
        Number of samples, >= 1.
    seed : int
        Seed of ``numpy.random.default_rng``: the same seed gives the same samples.
    state_dimension : {None, 0, 1}
        States of each ``ultidyn`` sample with ``method="random"`` (None or 0: a static
        matrix).
    wmax : float
        Largest pole (``"random"``) or interpolation frequency (``"boundary"``) of a
        dynamic sample, rad/s (MATLAB's ``usample(..., wmax)``).
    wmin : float, optional
        Smallest one, rad/s, in (0, wmax]; default wmax / 1e4.
    method : {"random", "boundary"}
        How ``ultidyn`` blocks are drawn (above); ``ureal`` and ``ucomplex`` alike.

    Returns
    -------
    samples : list of control.StateSpace
        ``usubs(usys, values[i])`` for each sample.
    values : list of dict
        The element values of each sample, in the elements' units.

    Raises
    ------
    ValueError
        A bad ``n``, ``state_dimension``, ``wmin``, ``wmax`` or ``method``.

    Examples
    --------
    >>> from extender.uncertain import ureal, ultidyn
    >>> k = ureal("k", 2.0, percent=20)
    >>> sys, vals = usample(1 / k, 3, seed=1)
    >>> all(abs(float(s.D[0, 0]) - 1 / v["k"]) < 1e-12 for s, v in zip(sys, vals))
    True
    >>> d = ultidyn("d", (2, 2), bound=0.5)
    >>> _, vals = usample(d, 2, seed=0, method="boundary", wmin=0.1, wmax=10.0)
    >>> D = vals[0]["d"]                    # a stable system on the boundary of the ball
    >>> [round(float(np.linalg.norm(D(1j * w), 2)), 12) for w in (0.0, 1.0, 1e3)]
    [0.5, 0.5, 0.5]
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"usample: n = {n!r}; expected an integer >= 1")
    if method not in ("random", "boundary"):
        raise ValueError(f"usample: method = {method!r}; expected 'random' or 'boundary'")
    allowed = (None, 0, 1) if method == "random" else (None,)
    if isinstance(state_dimension, bool) or state_dimension not in allowed:
        raise ValueError(
            f"usample: state_dimension = {state_dimension!r}; expected "
            + ("None, 0 or 1" if method == "random" else "None with method='boundary' "
               "(a boundary sample has one state per all-pass entry)")
        )  # fmt: skip
    band = _sample_band(wmin, wmax)
    up = uss(usys)
    dt = up.P.dt
    rng = np.random.default_rng(seed)
    samples, values = [], []
    for _ in range(int(n)):
        vals: dict[str, Any] = {}
        for el in up.elements:
            if isinstance(el, UReal):
                vals[el.name] = _real_draw(rng, method, el.lo, el.hi)
            elif isinstance(el, UComplex):
                vals[el.name] = float(el.nominal + el.radius * _real_draw(rng, method, -1, 1))
            elif method == "boundary":
                vals[el.name] = _boundary_sample(rng, el, band, dt)
                _check_in_ball(vals[el.name], el)
            elif not state_dimension:
                M = rng.standard_normal(el.shape)
                vals[el.name] = M / np.linalg.norm(M, 2) * el.bound * rng.uniform()
            else:
                vals[el.name] = _dynamic_sample(rng, el, band, dt)
                _check_in_ball(vals[el.name], el)
        samples.append(usubs(up, vals))
        values.append(vals)
    return samples, values  # type: ignore[return-value]
