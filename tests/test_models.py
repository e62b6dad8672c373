"""The extender's generalized plant against transfer functions derived by hand.

References are written from the signal equations of docs/interconnection.md, independently of
the assembly code: with H(s) = Hm s² + Hd s + Hk s/(s+0.2) and the loop
x = P_m (u (1 + W_f Δa) + (d − w_h − w_e)/E) / (1 + P_m (H + k)/E).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from extender.paper.models import ExtenderProblem

W = np.logspace(-2, 5, 80)
S = 1j * W
E, ALPHA, EPS = 118.0, 0.1, 0.01


def pm(s):
    return 26 / (s * (s + 6))  # Eq. 9


def wf(s):
    return (100 * s**2 + 84000 * s + 3.6e7) / (s**2 + 26560 * s + 3.6e8)  # Eq. 10


def wpf(s):
    return 360 / (s**2 + 8.48 * s + 36)  # Eq. 12


def fs(s):
    return 2500 / (s**2 + 50 * math.sqrt(2) * s + 2500)  # Butterworth, 50 rad/s


def ef(s):
    return 1 / (s / 50 + 1) ** 4  # Eq. 13


def reference(s, hm=2.5, hd=50.0, hk=60.0, k=12500.0, da=0.0):
    """Hand-derived responses (dict of channel pair -> array) of the (perturbed) plant."""
    H = hm * s**2 + hd * s + hk * s / (s + 0.2)
    den = 1 + pm(s) * (H + k) / E
    x_d = pm(s) / E / den  # x per unit d
    x_u = pm(s) * (1 + wf(s) * da) / den
    x_wm = -x_d  # w_m enters f_h with -1, and f_h/E drives v
    r = {}
    for name, x in (("d", x_d), ("u", x_u)):
        r["e", name] = -wpf(s) * (H + ALPHA * k) * x
        r["y", name] = -(fs(s) * H + ALPHA * ef(s) * k) * x
        r["y1", name] = -fs(s) * H * x
        r["y2", name] = ef(s) * k * x
        r["z_e", name] = 12500.0 * x
        r["z_m", name] = 0.2 * 2.5 * s**2 * x
        r["z_d", name] = 0.3 * 50 * s * x
        r["z_k", name] = 0.3 * 60 * s / (s + 0.2) * x
    r["z_a", "u"] = wf(s)
    r["e", "w_m"] = wpf(s) * (-(H + ALPHA * k) * x_wm - 1)
    r["e", "w_e"] = wpf(s) * (-(H + ALPHA * k) * x_wm - ALPHA)
    r["y", "n1"] = EPS * np.ones_like(s)
    return r


def _resp(P, s):
    n = P.nstates
    out = []
    for sk in s:
        out.append(P.C @ np.linalg.solve(sk * np.eye(n) - P.A, P.B) + P.D)
    return np.array(out)


@pytest.mark.parametrize("measurement", ["one", "two"])
def test_nominal_plant_matches_hand_derivation(measurement):
    """Every hand-derived channel at 80 frequencies in [0.01, 1e5] rad/s; tolerance 1e-7
    relative to the channel's peak (rounding in a 13-state balanced realisation)."""
    P, blk, nmeas, ncon = ExtenderProblem().generalized_plant(measurement=measurement)
    G = _resp(P, S)
    ref = reference(S)
    checked = 0
    for (o, i), val in ref.items():
        if o not in P.output_labels or i not in P.input_labels:
            continue
        got = G[:, P.output_labels.index(o), P.input_labels.index(i)]
        assert np.max(np.abs(got - val)) <= 1e-7 * np.max(np.abs(val)), (o, i)
        checked += 1
    assert checked >= (14 if measurement == "one" else 17)


def test_channel_order_blk_and_minimality():
    prob = ExtenderProblem()
    P, blk, nmeas, ncon = prob.generalized_plant()
    assert P.input_labels == ["w_m", "w_d", "w_k", "w_e", "w_a", "d", "n1", "u"]
    assert P.output_labels == ["z_m", "z_d", "z_k", "z_e", "z_a", "e", "y"]
    assert blk.tolist() == [[-1, 0], [-1, 0], [-1, 0], [1, 0], [1, 0], [2, 1]]
    assert (nmeas, ncon) == (1, 1)
    Pa, blka, _, _ = prob.generalized_plant(noise=False)
    assert blka.tolist() == [[-1, 0], [-1, 0], [-1, 0], [1, 0], [1, 0], [1, 1]]
    P2, blk2, nm2, _ = prob.generalized_plant(measurement="two")
    assert P2.input_labels[-3:] == ["n1", "n2", "u"] and P2.output_labels[-2:] == ["y1", "y2"]
    assert blk2[-1].tolist() == [3, 1] and nm2 == 2
    # minimal: 13 states, PBH rank test at every eigenvalue (relative tolerance 1e-9)
    for sys in (P, Pa, P2):
        assert sys.nstates == 13
        for lam in np.linalg.eigvals(sys.A):
            M1 = np.hstack([sys.A - lam * np.eye(13), sys.B])
            M2 = np.vstack([sys.A - lam * np.eye(13), sys.C])
            for M in (M1, M2):
                sv = np.linalg.svd(M, compute_uv=False)
                assert sv[12] > 1e-9 * sv[0]


def test_perturbed_plant_matches_direct_formulas():
    """δ and Δ substituted in the LFT (complex Δe and Δa, real δ) against the direct
    formulas with the perturbed human, environment and actuator."""
    up = ExtenderProblem().uncertain_plant(noise=False)
    el = {e.name: e for e in up.elements}
    dm, dd, dk, de, da = 0.7, -0.4, 1.0, -0.3 + 0.5j, 0.2 - 0.6j
    G = up.freqresp(W, {"m": dm, "d": dd, "k": dk, "e": de, "a": np.array([[da]])})
    ref = reference(
        S, hm=el["m"].value(dm), hd=el["d"].value(dd), hk=el["k"].value(dk),
        k=12500 * (1 + de), da=da,
    )  # fmt: skip
    names_in, names_out = up.P.input_labels[5:], up.P.output_labels[5:]
    for o in ("e", "y"):
        for i in ("d", "u"):
            got = G[:, names_out.index(o), names_in.index(i)]
            val = ref[o, i]
            assert np.max(np.abs(got - val)) <= 1e-7 * np.max(np.abs(val)), (o, i)
    # real values through the state-space closure (Δe = -1: k_e = 0, free space)
    cl = up.close({"m": -1.0, "k": 0.5, "e": -1.0})
    ref = reference(S, hm=2.0, hk=69.0, k=0.0)
    got = _resp(cl, S)
    val = ref["e", "d"]
    assert np.max(np.abs(got[:, 0, 0] - val)) <= 1e-7 * np.max(np.abs(val))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"Hk": -60.0}, "Hk"),
        ({"k_n": -1.0}, "k_n"),
        ({"alpha": 0.0}, "alpha"),
        ({"alpha": -0.1}, "alpha"),
        ({"Wpf_num": (1.0, 0.0, 0.0, 0.0)}, "Wpf_num"),
        ({"Wf_den": (1.0, -26560.0, 3.6e8)}, "Wf_den"),
        ({"Pm_den": (1.0, 6.0)}, "Pm_num"),
        ({"E": float("nan")}, "E"),
        ({"Hm_percent": 100.0}, "Hm_percent"),
        ({"k_percent": 150.0}, "k_percent"),
        ({"noise": 0.0}, "noise"),
    ],
)
def test_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"ExtenderProblem\.{field} ="):
        ExtenderProblem(**kwargs)


def test_toml_round_trip(tmp_path):
    prob = ExtenderProblem(k_n=5000.0, alpha=0.2, Wpf_num=[300.0], Hk_percent=25.0)
    path = tmp_path / "problem.toml"
    prob.to_toml(path)
    back = ExtenderProblem.from_toml(path)
    assert back == prob
    assert ExtenderProblem.from_toml(path).Wpf_num == (300.0,)
    (tmp_path / "bad.toml").write_text("alpha = 0.1\nstiffness = 3\n")
    with pytest.raises(ValueError, match="stiffness"):
        ExtenderProblem.from_toml(tmp_path / "bad.toml")
    (tmp_path / "neg.toml").write_text("alpha = -1.0\n")
    with pytest.raises(ValueError, match="alpha"):
        ExtenderProblem.from_toml(tmp_path / "neg.toml")


def test_weights_are_the_papers():
    w = ExtenderProblem().weights()
    for name, fn in (("Wf", wf), ("Wpf", wpf), ("Fs", fs), ("Ef", ef)):
        np.testing.assert_allclose([complex(w[name](s)) for s in S[::10]], fn(S[::10]), rtol=1e-12)


def test_tradeoff_example_differs_from_the_paper_only_in_wpf():
    """examples/tradeoff_wpf_0p5.toml: the paper's problem with W_pf's corner at 0.5 rad/s."""
    from dataclasses import asdict
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "tradeoff_wpf_0p5.toml"
    ex, paper = asdict(ExtenderProblem.from_toml(path)), asdict(ExtenderProblem())
    assert {k for k in paper if ex[k] != paper[k]} == {"Wpf_num", "Wpf_den"}
    w = ExtenderProblem.from_toml(path).tf("Wpf")
    # Same 10 % at DC as Eq. 12; a 2nd-order Butterworth corner: |W_pf(j0.5)| = 10/√2.
    assert abs(complex(w(0))) == pytest.approx(10.0, rel=1e-12)
    assert abs(complex(w(0.5j))) == pytest.approx(10 / math.sqrt(2), rel=1e-3)


def test_real_environment_example_and_structure():
    """k_real: the environment's block becomes a real scalar (mussv's [-1, 0]) with the
    same range, the plant is unchanged (the flag only says how Δe may vary), and
    examples/real_environment.toml is the paper's problem with only that flag set."""
    from dataclasses import asdict
    from pathlib import Path

    P0, blk0, *_ = ExtenderProblem().generalized_plant(noise=False, disturbance="human")
    P1, blk1, *_ = ExtenderProblem(k_real=True).generalized_plant(noise=False, disturbance="human")
    assert np.asarray(blk0)[3].tolist() == [1, 0] and np.asarray(blk1)[3].tolist() == [-1, 0]
    np.testing.assert_array_equal(np.delete(blk0, 3, 0), np.delete(blk1, 3, 0))
    # the same LFT: equal frequency responses (both realisations come from one assembly)
    for w in (0.1, 3.0, 300.0):
        np.testing.assert_allclose(P1(1j * w), P0(1j * w), rtol=1e-12, atol=1e-12)
    el = ExtenderProblem(k_real=True).uncertain_elements()["e"]
    assert (el.lo, el.hi) == (0.0, 25000.0)
    path = Path(__file__).resolve().parents[1] / "examples" / "real_environment.toml"
    ex, paper = asdict(ExtenderProblem.from_toml(path)), asdict(ExtenderProblem())
    assert {k for k in paper if ex[k] != paper[k]} == {"k_real"} and ex["k_real"] is True
    with pytest.raises(ValueError, match=r"k_real = 1: expected true or false"):
        ExtenderProblem(k_real=1)  # type: ignore[arg-type]
