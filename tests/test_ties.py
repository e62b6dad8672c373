"""The tie rules of D-K's decisions (extender.robust.ties) and where they are applied.

References are exact: each case is built so that the rule's answer is known by hand (a
tie within the band, a win outside it), and the old strict comparison would have
answered otherwise.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import control
import numpy as np
import pytest

from extender.robust import gamma_grid, hinfsyn
from extender.robust import hinf as hinf_mod
from extender.robust.dk_checkpoint import becomes_best
from extender.robust.dk_dstep import _least_bound
from extender.robust.reduce import balred, hsvd, order_for_tol
from extender.robust.ties import MERIT_RTOL, first_least, is_lower, meets


def test_rules_by_hand() -> None:
    """In the band: a tie (the first / the earlier wins); outside: a win; NaN never wins."""
    assert not is_lower(1.0, 1.0 + 0.5 * MERIT_RTOL)
    assert is_lower(1.0, 1.0 + 2 * MERIT_RTOL)
    assert not is_lower(math.nan, 1.0) and is_lower(1.0, math.nan)
    assert meets(1.0 + 0.5 * MERIT_RTOL, 1.0) and not meets(1.0 + 2 * MERIT_RTOL, 1.0)
    # strict argmin would say 2 (1.0 < 1.0004); the rule says 1, the first within the band
    assert first_least([1.1, 1.0004, 1.0]) == 1
    assert first_least([math.nan, 2.0]) == 1 and first_least([math.inf, math.nan]) == 0


@pytest.mark.parametrize("bad", [-0.1, 1.0, math.nan, "0.1"])
def test_bad_rtol_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="rtol"):
        is_lower(1.0, 2.0, bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="values is empty"):
        first_least([])


def _rec(merit: float, accepted: bool = True) -> SimpleNamespace:
    return SimpleNamespace(merit=merit, mu_upper_peak=merit, accepted=accepted)


def test_best_iterate_ties_go_to_the_earlier() -> None:
    """A later iterate 0.05 % lower (inside 1e-3) does not replace the best; 0.5 % does."""
    earlier = [_rec(1.10), _rec(1.05)]
    assert not becomes_best(earlier, _rec(1.05 * (1 - 5e-4)))
    assert becomes_best(earlier, _rec(1.05 * (1 - 5e-3)))
    # a rejected controller counts only while nothing was accepted, by the same rule
    assert not becomes_best([_rec(1.0, False)], _rec(1.0 - 1e-4, False))


def _fit(order: int) -> SimpleNamespace:
    return SimpleNamespace(order=order)


def test_round_choice_prefers_the_lower_order_among_tied_bounds() -> None:
    """Rounds 0 (total order 9, bound 1.0004) and 1 (order 10, bound 1.0000) are tied
    within 1e-3: round 0 wins (the lower total order), where the strict minimum took 1.
    Round 2's bound is far above; its grid peak (1.2) lets it go uncertified."""
    tried = [([_fit(4), _fit(5), None], 0.99), ([_fit(5), _fit(5), None], 0.98),
             ([_fit(1), _fit(1), None], 1.2)]  # fmt: skip
    bounds_of = {0: 1.0004, 1: 1.0, 2: 1.3}
    seen: list[int] = []

    def certify(fits: list) -> float:
        i = next(k for k, t in enumerate(tried) if t[0] is fits)
        seen.append(i)
        return bounds_of[i]

    bounds: dict[int, float] = {}
    assert _least_bound(tried, bounds, certify) == 0  # type: ignore[arg-type]
    assert sorted(seen) == [0, 1]


def test_balred_tol_keeps_tied_values_together() -> None:
    """Hankel singular values 1, 0.5, 0.49999 with tol 0.4999999: the strict count keeps
    3; with tol = 0.5 the strict count keeps 1 (0.5 is not > 0.5) and the rule keeps 3 (0.5
    is at the cut, 0.49999 within 1e-3 of it). Checked on a decoupled 3×3 system whose
    Hankel singular values are known in closed form: b_i²/(2 a_i) for each b_i²/(s + a_i)."""
    a = np.array([1.0, 2.0, 3.0])
    hsv_want = np.array([1.0, 0.5, 0.49999])
    b = np.sqrt(2 * a * hsv_want)
    sys = control.ss(np.diag(-a), np.diag(b), np.diag(b), np.zeros((3, 3)))
    assert np.allclose(hsvd(sys), hsv_want, rtol=1e-10)  # closed form, to rounding
    assert order_for_tol(hsv_want, 0.5) == 3
    assert int(np.sum(hsv_want > 0.5)) == 1
    assert balred(sys, tol=0.5).nstates == 3
    assert balred(sys, tol=0.7).nstates == 1


@pytest.mark.filterwarnings("ignore:connect:FutureWarning")
def test_hinfsyn_tries_grid_points_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every γ SB10AD is asked for is a grid point (1 + gamma_tol)^k, with or without a
    hint; γ ends within the grid's two steps above SB10AD's own optimum (S&P Example
    2.11, as python-control's tests build it; its hinfsyn bisects to √eps)."""
    tried: list[float] = []
    real = hinf_mod._Oracle.synth

    def spy(self: hinf_mod._Oracle, gam: float) -> object:
        tried.append(gam)
        return real(self, gam)

    monkeypatch.setattr(hinf_mod._Oracle, "synth", spy)
    s = control.tf([1, 0], [1])
    g = 200 / (10 * s + 1) / (0.05 * s + 1) ** 2
    P = control.augw(g, (s / 1.5 + 10) / (s + 10 * 1e-4), control.tf(1, 1))
    tol = 1e-3
    for hint in (None, 1.7):
        tried.clear()
        _, _, gam = hinfsyn(P, 1, 1, gamma_tol=tol, gamma_hint=hint)
        ks = [round(math.log(g) / math.log1p(tol)) for g in tried]
        assert all(g == gamma_grid(k, tol) for g, k in zip(tried, ks, strict=True))
        ref = control.hinfsyn(P, 1, 1)[2]
        assert len(tried) > 2
        assert ref * (1 - 1e-6) <= gam <= ref * (1 + tol) ** 2
