"""The LFT arithmetic of uncertain objects (extender.uncertain_ops), each against a direct
computation: the closed LFT at given parameter values must equal the same operation done
on the evaluated (certain) systems.

Tolerances: a static LFT closed by extender's exact interconnection differs from the
direct float formula by a few roundings, hence 1e-12 (absolute, on O(1) gains); frequency
responses of products and feedback loops of small systems by 1e-10 relative (a linear
solve per frequency, condition numbers below 1e3 here).
"""

from __future__ import annotations

import math
import pickle

import control
import numpy as np
import pytest

from extender import uncertain as U

W = np.logspace(-2, 2, 25)


def _fr(sys: control.LTI) -> np.ndarray:
    """Frequency response (N, p, m) of a certain system, python-control's own evaluation."""
    r = control.frequency_response(control.ss(sys), W, squeeze=False)
    return np.moveaxis(np.asarray(r.complex), -1, 0)


def _close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-10) -> None:
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * np.max(np.abs(b)))


def test_inverse_of_ureal_is_exact_at_samples() -> None:
    k = U.ureal("k", 2.0, percent=20)
    inv = 1 / k
    samples, values = U.usample(inv, 20, seed=7)
    for s, v in zip(samples, values, strict=True):
        assert 1.6 <= v["k"] <= 2.4
        assert abs(float(s.D[0, 0]) - 1.0 / v["k"]) < 1e-12
    # asymmetric range: the bilinear LFT, inverted, is still exact at both ends
    m = U.ureal("m", 2.5, range=(2.0, 3.5))
    for val in (2.0, 2.5, 3.5):
        assert abs(float(U.usubs(1 / m, m=val).D[0, 0]) - 1 / val) < 1e-12
        assert abs(float(U.usubs(3.0 / m**2, m=val).D[0, 0]) - 3 / val**2) < 1e-12


def test_singular_nominal_inverse_is_refused() -> None:
    with pytest.raises(ValueError, match="nominal feedthrough D .* is singular"):
        U.inv(U.ureal("k", 0.0, range=(-1.0, 1.0)))
    with pytest.raises(ValueError, match="strictly proper"):
        _ = 1 / (control.tf([1.0], [1.0, 1.0]) * U.ureal("k", 2.0, percent=10))


def test_repeated_ureal_grows_the_block() -> None:
    k = U.ureal("k", 2.0, percent=20)
    assert (k * k).blk.tolist() == [[-2, 0]]
    assert (k * k * k).blk.tolist() == [[-3, 0]]
    assert (k**3).blk.tolist() == [[-3, 0]]
    assert abs(float(U.usubs(k * k * k, k=2.3).D[0, 0]) - 2.3**3) < 1e-12
    m = U.ureal("m", 1.0, percent=10)
    assert (k * m + k).blk.tolist() == [[-2, 0], [-1, 0]]
    assert [el.name for el in (k * m + k).elements] == ["k", "m"]


def test_product_of_uncertain_systems_matches_the_evaluated_product() -> None:
    s = control.tf("s")
    k, m = U.ureal("k", 40.0, percent=25), U.ureal("m", 2.0, range=(1.0, 4.0))
    c = U.ucomplex("c", 3.0, radius=1.0)
    i1, i2 = 1 / s, 1 / s**2  # proper pieces (a StateSpace cannot hold s²)
    # 1 / (m s² + c s + k), the compliance, uncertain (tf / uss is python-control's
    # TransferFunction.__truediv__, which raises instead of deferring: uss(tf) / … works)
    a = U.uss(i2) / (m + c * i1 + k * i2)
    b = k * (1 / (s + 10)) + 2.0 * s / (s + 10) + c
    prod = a * b
    vals = {"k": 33.0, "m": 3.1, "c": 2.4}
    ev_a = 1 / (vals["m"] * s**2 + vals["c"] * s + vals["k"])
    ev_b = (vals["k"] + 2.0 * s) / (s + 10) + vals["c"]
    _close(_fr(U.usubs(prod, vals)), _fr(ev_a * ev_b))
    _close(_fr(U.usubs(a, vals)), _fr(ev_a))
    # the same element in both operands is one block: k, m, c each once
    assert sorted(el.name for el in prod.elements) == ["c", "k", "m"]


def test_sum_difference_negation_and_mixing() -> None:
    s = control.tf("s")
    k = U.ureal("k", 2.0, percent=20)
    G = control.ss(1 / (s + 1))
    vals = {"k": 1.7}
    cases = [
        (G * k + 1.0, G * 1.7 + 1.0),
        (1.0 - k * G, 1.0 - 1.7 * G),
        (-k + G, -1.7 + G),
        (k / G.__class__(control.ss(2 + 0 * s)), control.ss(1.7 / 2.0 + 0 * s)),
        (np.array([[3.0]]) * k, control.ss([], [], [], [[5.1]])),
        (control.tf([1.0], [1.0, 2.0]) * k, control.tf([1.7], [1.0, 2.0])),
    ]
    for unc, ref in cases:
        _close(_fr(U.usubs(unc, vals)), _fr(ref))


def test_feedback_series_parallel_append() -> None:
    s = control.tf("s")
    k = U.ureal("k", 2.0, percent=20)
    G, H = 1 / (s + 1), 5 / (s + 3)
    kv = 2.3
    _close(_fr(U.usubs(U.feedback(k * G, H), k=kv)), _fr(control.feedback(kv * G, H)))
    _close(_fr(U.usubs(U.feedback(k * G, H, sign=1), k=kv)),
           _fr(control.feedback(kv * G, H, sign=1)))  # fmt: skip
    _close(_fr(U.usubs(U.series(G, k), k=kv)), _fr(control.series(G, kv)))
    _close(_fr(U.usubs(U.parallel(G, k), k=kv)), _fr(control.parallel(G, kv)))
    st = U.append(k * G, H, k)
    assert st.blk.tolist() == [[-2, 0]]
    _close(_fr(U.usubs(st, k=kv)), _fr(control.append(control.ss(kv * G), control.ss(H),
                                                        control.ss(kv + 0 * s))))  # fmt: skip
    assert U.blkdiag is U.append


def test_ultidyn_and_mimo() -> None:
    d = U.ultidyn("d", (2, 1), bound=0.5)
    G = control.ss([[-1.0]], [[1.0, 0.0]], [[1.0]], [[0.0, 0.0]])  # 1x2
    loop = G * d  # 1x1
    assert loop.blk.tolist() == [[2, 1]]
    Delta = np.array([[0.3], [-0.2]])
    _close(_fr(U.usubs(loop, d=Delta)), _fr(G * control.ss([], [], [], Delta)))
    dyn = control.ss(control.tf([0.4], [1.0, 2.0]))
    one = U.ultidyn("e", 1, bound=0.5)
    _close(_fr(U.usubs(one * G, e=dyn)), _fr(dyn * G))
    with pytest.raises(ValueError, match="appears in two operands"):
        _ = one * one


def test_usubs_partial_and_bad_names() -> None:
    k, m = U.ureal("k", 2.0, percent=10), U.ureal("m", 1.0, percent=10)
    half = U.usubs(k * m + m, k=2.1)
    assert [el.name for el in half.elements] == ["m"]
    assert half.blk.tolist() == [[-2, 0]]
    assert abs(float(U.usubs(half, m=1.05).D[0, 0]) - (2.1 * 1.05 + 1.05)) < 1e-12
    with pytest.raises(ValueError, match=r"no uncertain element named \['q'\]"):
        U.usubs(k * m, q=1.0)
    with pytest.raises(ValueError, match="expected a real number"):
        U.usubs(k, k=1j)
    with pytest.raises(TypeError, match="expected an integer"):
        _ = k**0.5
    with pytest.raises(ValueError, match="timebase"):
        _ = control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.1) * k * control.tf([1], [1, 1])


def test_usample_is_seeded_and_agrees_with_usubs() -> None:
    k, c = U.ureal("k", 2.0, percent=20), U.ucomplex("c", 1.0, radius=0.5)
    d = U.ultidyn("d", (1, 1), bound=0.3)
    sys = k * control.tf([1.0], [1.0, 1.0]) + c + d
    s1, v1 = U.usample(sys, 5, seed=11)
    s2, v2 = U.usample(sys, 5, seed=11)
    for a, b, va, vb in zip(s1, s2, v1, v2, strict=True):
        np.testing.assert_array_equal(a.D, b.D)
        assert va["k"] == vb["k"]
        assert 0.5 <= va["c"] <= 1.5 and np.linalg.norm(va["d"], 2) <= 0.3
        _close(_fr(a), _fr(U.usubs(sys, va)))
    assert U.usample(sys, 1, seed=12)[1][0]["k"] != v1[0]["k"]
    with pytest.raises(ValueError, match="n = 0"):
        U.usample(sys, 0)


def test_usample_dynamic_samples_are_in_the_set() -> None:
    # state_dimension=1: each ultidyn sample a stable one-state system whose H∞ norm
    # (SLICOT AB13DD through control.linfnorm, tol 1e-10: an independent computation) is
    # at most the bound; the phases at one frequency spread over (−π, π]; seeded; on a
    # sampled plant the samples share its period
    d = U.ultidyn("d", (2, 3), bound=0.4)
    e = U.ultidyn("e", (1, 1), bound=1.0)
    G = control.ss(control.tf([1.0], [1.0, 1.0]))
    sys = U.append(d, e * G)
    s1, v1 = U.usample(sys, 40, seed=4, state_dimension=1, wmax=10.0)
    s2, v2 = U.usample(sys, 40, seed=4, state_dimension=1, wmax=10.0)
    phases = []
    for a, b, va, vb in zip(s1, s2, v1, v2, strict=True):
        np.testing.assert_array_equal(a.D, b.D)
        np.testing.assert_array_equal(va["d"].A, vb["d"].A)
        assert va["d"].nstates == va["e"].nstates == 1
        assert (va["d"].noutputs, va["d"].ninputs) == (2, 3)
        assert np.all(np.linalg.eigvals(va["d"].A).real < 0)
        assert control.linfnorm(va["d"], tol=1e-10)[0] <= 0.4 * (1 + 1e-8)
        phases.append(float(np.angle(va["e"](1j * 1.0))))
        _close(_fr(a), _fr(U.usubs(sys, va)))
    assert max(phases) - min(phases) > 1.5 * math.pi
    Gd = control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.1)
    sd, vd = U.usample(e * Gd, 3, seed=1, state_dimension=1)
    assert all(v["e"].dt == 0.1 and abs(complex(v["e"].D[0, 0])) <= 1.0 for v in vd)
    assert all(s.dt == 0.1 for s in sd)
    with pytest.raises(ValueError, match="state_dimension = 2"):
        U.usample(sys, 1, state_dimension=2)
    with pytest.raises(ValueError, match="wmax = -1"):
        U.usample(sys, 1, state_dimension=1, wmax=-1.0)


def test_usample_boundary_samples_are_on_the_boundary() -> None:
    # method="boundary": each ultidyn sample stable with H∞ norm at most the bound (SLICOT
    # AB13DD through control.linfnorm, tol 1e-10: an independent computation), and on the
    # ball's boundary: ‖Δ(jω)‖₂ = bound at every ω to 1e-12 relative (a few roundings of
    # a first-order all-pass), rank one (σ₂ ≤ 1e-12 · σ₁: bound · α(jω) β(jω)ᵀ); seeded;
    # one state for a 1×1 block and at most r + c − 1 for r×c; the samples agree with
    # usubs of their values (1e-10, as above)
    d = U.ultidyn("d", (2, 3), bound=0.4)
    e = U.ultidyn("e", (1, 1), bound=1.0)
    k = U.ureal("k", 2.0, percent=50)
    G = control.ss(control.tf([1.0], [1.0, 1.0]))
    sys = U.append(d, e * G * k)
    kw = {"method": "boundary", "wmin": 0.1, "wmax": 10.0}
    s1, v1 = U.usample(sys, 30, seed=4, **kw)
    s2, v2 = U.usample(sys, 30, seed=4, **kw)
    for a, b, va, vb in zip(s1, s2, v1, v2, strict=True):
        np.testing.assert_array_equal(a.D, b.D)
        np.testing.assert_array_equal(va["d"].A, vb["d"].A)
        assert va["e"].nstates == 1 and va["d"].nstates <= 4
        for name, bound in (("d", 0.4), ("e", 1.0)):
            D = va[name]
            assert np.all(np.linalg.eigvals(D.A).real < 0)
            assert control.linfnorm(D, tol=1e-10)[0] <= bound * (1 + 1e-9)
            sv = np.linalg.svd(_fr(D), compute_uv=False)  # (N, min(r, c))
            np.testing.assert_allclose(sv[:, 0], bound, rtol=1e-12)
            assert np.all(sv[:, 1:] <= 1e-12 * bound)
        _close(_fr(a), _fr(U.usubs(sys, va)))
    # the real parameter: half of the draws at an end of its range, the rest inside
    ks = np.array([v["k"] for v in U.usample(k, 400, seed=2, method="boundary")[1]])
    ends = np.isin(ks, [1.0, 3.0])
    assert 160 <= ends.sum() <= 240 and np.all((ks >= 1.0) & (ks <= 3.0))
    assert {1.0, 3.0} <= set(ks[ends].tolist())


def test_usample_boundary_interpolates_uniform_phases_at_w0() -> None:
    # wmin = wmax pins the interpolation frequency ω0: every 1×1 sample's value at jω0 has
    # modulus bound (1e-12) and its phase is uniform on (−π, π]: 400 draws in 8 equal
    # sectors, each holding 50 ± 25 (a binomial's standard deviation is 6.6: ±3.8σ, so a
    # genuine uniform draw fails with probability below 1e-3; the seed makes it fixed).
    # On a sampled plant (dt = 0.1 s, Nyquist 31.4 rad/s) ω0 = 2 rad/s is kept, the
    # sample shares the period, and its value at e^{jω0 dt} (Tustin prewarped at ω0)
    # has the same modulus
    e = U.ultidyn("e", (1, 1), bound=0.3)
    _, vals = U.usample(e, 400, seed=9, method="boundary", wmin=2.0, wmax=2.0)
    z = np.array([complex(v["e"](2.0j)) for v in vals])
    np.testing.assert_allclose(np.abs(z), 0.3, rtol=1e-12)
    counts = np.histogram(np.angle(z), bins=8, range=(-math.pi, math.pi))[0]
    assert counts.min() >= 25 and counts.max() <= 75
    Gd = control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.1)
    sd, vd = U.usample(e * Gd, 5, seed=1, method="boundary", wmin=2.0, wmax=2.0)
    assert all(s.dt == 0.1 and v["e"].dt == 0.1 for s, v in zip(sd, vd, strict=True))
    zd = np.array([complex(v["e"](np.exp(2.0j * 0.1))) for v in vd])
    np.testing.assert_allclose(np.abs(zd), 0.3, rtol=1e-12)
    assert all(np.all(np.abs(np.linalg.eigvals(v["e"].A)) < 1) for v in vd)


def test_usample_boundary_bad_options() -> None:
    e = U.ultidyn("e", (1, 1), bound=0.3)
    with pytest.raises(ValueError, match="method = 'edge'; expected 'random' or 'boundary'"):
        U.usample(e, 1, method="edge")
    with pytest.raises(ValueError, match="state_dimension = 1; expected None with"):
        U.usample(e, 1, method="boundary", state_dimension=1)
    with pytest.raises(ValueError, match=r"wmin = 20.0; expected a frequency in \(0, wmax"):
        U.usample(e, 1, method="boundary", wmin=20.0, wmax=10.0)
    with pytest.raises(ValueError, match="wmin = 0"):
        U.usample(e, 1, wmin=0)


def test_nominal_and_results_pickle() -> None:
    k = U.ureal("k", 2.0, percent=20)
    up = k * control.tf([1.0], [1.0, 1.0]) + k
    _close(_fr(up.nominal()), _fr(U.usubs(up, k=2.0)))
    back = pickle.loads(pickle.dumps(up))
    for name in "ABCD":
        np.testing.assert_array_equal(getattr(back.P, name), getattr(up.P, name))
    assert back.P.input_labels == up.P.input_labels and back.elements == up.elements
    assert back.blk.tolist() == up.blk.tolist() and back.sizes == up.sizes


def test_discrete_operands_keep_their_period() -> None:
    """A sampled G times an uncertain gain stays sampled (dt = 0.01 s), and its usubs is
    the evaluated product (compared on the unit circle by python-control)."""
    k = U.ureal("k", 2.0, percent=20)
    Gd = control.c2d(control.ss(control.tf([1.0], [1.0, 1.0])), 0.01)
    up = U.feedback(Gd * k) + U.uss(control.ss([], [], [], [[0.5]], 0.01))
    assert up.P.dt == 0.01
    ev = U.usubs(up, k=1.9)
    assert ev.dt == 0.01
    _close(_fr(ev), _fr(control.feedback(Gd * 1.9) + 0.5))
