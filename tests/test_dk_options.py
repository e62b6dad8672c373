"""musyn's options as one dataclass (robust.dk_options.MusynOptions): validation, the
keyword form, the self-description for command lines, and the checkpoint fingerprint."""

from __future__ import annotations

import argparse
import dataclasses
import typing

import numpy as np
import pytest
from test_dk import BLK, OMEGA, _small_plant

from extender.robust import MusynOptions
from extender.robust.dk import musyn
from extender.robust.dk_checkpoint import fingerprint
from extender.robust.dk_options import MusynKeywords


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"iterations": True}, r"iterations is True; expected an integer >= 0"),
        ({"iterations": -1}, r"iterations is -1; expected an integer >= 0"),
        ({"dscale_order": True}, r"dscale_order is True; expected an integer in \[0, 20\]"),
        ({"dscale_order": 21}, r"dscale_order is 21"),
        ({"patience": 0}, r"patience is 0; expected an integer >= 1"),
        ({"fit_tol": True}, r"fit_tol is True; expected a relative tolerance in \(0, 1\]"),
        ({"fit_tol": 0.0}, r"fit_tol is 0.0"),
        ({"gamma_tol": float("nan")}, r"gamma_tol is nan"),
        ({"stop_tol": -0.1}, r"stop_tol is -0.1; expected a relative improvement in \[0, 1\]"),
        ({"gamma_relax": 0.2}, r"gamma_relax is 0.2; expected a relative margin in \(0, 0.1\]"),
        ({"band_weight": False}, r"band_weight is False"),
        ({"mixed": 1}, r"mixed is 1; expected True or False"),
        ({"gscales": "yes"}, r"gscales is 'yes'"),
        ({"omega": [[1.0, 2.0, 3.0]]}, r"omega has shape \(1, 3\)"),
        ({"starts": (1.0, 1.0)}, r"starts is \(1.0, 1.0\); expected distinct values"),
        ({"start_iterations": 2.0}, r"start_iterations is 2.0"),
        ({"dfit_method": "lm"}, r"dfit_method is 'lm'; expected one of \('batch', 'trf'\)"),
        ({"slicot_fits": 1}, r"slicot_fits is 1; expected True or False"),
        ({"use_parallel": "yes"}, r"use_parallel is 'yes'; expected True or False"),
    ],
)
def test_bad_option_names_field_value_and_expectation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MusynOptions(**kwargs)


def test_values_are_normalised_exactly():
    """omega and starts become tuples of the same floats (bit for bit), so options hash
    and compare by value; numpy scalars are accepted where numbers are."""
    w = np.logspace(-2, 3, 17)
    o = MusynOptions(omega=w, starts=[1, np.float64(0.6)], dscale_order=np.int64(3))
    assert o.omega is not None and np.array_equal(np.asarray(o.omega), w)
    assert o.starts == (1.0, 0.6) and type(o.dscale_order) is int
    assert o == MusynOptions(omega=tuple(w), starts=(1.0, 0.6), dscale_order=3)
    assert hash(o) == hash(MusynOptions(omega=tuple(w), starts=(1.0, 0.6), dscale_order=3))
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.iterations = 3  # type: ignore[misc]
    # replace() re-validates
    with pytest.raises(ValueError, match="iterations"):
        dataclasses.replace(o, iterations=-2)


def test_keywords_typeddict_matches_the_fields():
    fields = [f.name for f in dataclasses.fields(MusynOptions)]
    assert list(typing.get_type_hints(MusynKeywords)) == fields


def test_describe_generates_argparse_options():
    """Every field has a type, a default and help text: enough to build an argparse
    parser (as a future ``extender musyn`` would) whose defaults are MusynOptions()'s."""
    desc = MusynOptions.describe()
    assert [d.name for d in desc] == [f.name for f in dataclasses.fields(MusynOptions)]
    assert all(d.help and d.help[-1] == "." for d in desc)
    parser = argparse.ArgumentParser()
    scalar = {int: int, float: float, str: str}
    for d in desc:
        flag = "--" + d.name.replace("_", "-")
        if d.type is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=d.default)
        elif d.type in scalar:
            parser.add_argument(flag, type=scalar[d.type], default=d.default, choices=d.choices)
        else:  # tuples of floats, optional numbers
            parser.add_argument(flag, type=float, nargs="*", default=d.default, help=d.help)
    ns = parser.parse_args(["--iterations", "2", "--no-gscales", "--starts", "1", "0.5"])
    opts = MusynOptions(**vars(ns))
    assert opts == MusynOptions(iterations=2, gscales=False, starts=(1.0, 0.5))
    assert {d.name for d in desc if not d.fingerprint} == {
        "iterations",
        "starts",
        "start_iterations",
        "use_parallel",
        "final_gamma_tol",
    }


def test_options_and_keywords_give_the_same_run():
    P = _small_plant()
    kw = {"iterations": 0, "omega": OMEGA, "dscale_order": 3}
    a = musyn(P, BLK, 1, 1, progress=False, **kw)
    b = musyn(P, BLK, 1, 1, progress=False, options=MusynOptions(**kw))
    for m in "ABCD":
        assert np.array_equal(getattr(a.K, m), getattr(b.K, m))
    with pytest.raises(TypeError, match="options= and the option keyword"):
        musyn(P, BLK, 1, 1, options=MusynOptions(**kw), iterations=1)
    with pytest.raises(TypeError, match="unexpected keyword argument 'iteration'"):
        musyn(P, BLK, 1, 1, iteration=1)
    with pytest.raises(TypeError, match="expected a MusynOptions"):
        musyn(P, BLK, 1, 1, options={"iterations": 0})  # type: ignore[arg-type]


def test_fingerprint_follows_the_fingerprinted_fields():
    P = _small_plant()
    base = MusynOptions(omega=tuple(OMEGA))

    def fp(o: MusynOptions, **kw) -> str:
        args = {"start": 1.0, "accept": False, "score": False, **kw}
        return fingerprint(P, BLK, 1, 1, o, **args)

    ref = fp(base)
    unprinted = ("iterations", "starts", "start_iterations", "use_parallel", "final_gamma_tol")
    for name in unprinted:
        other = {"iterations": 9, "starts": (0.5,), "start_iterations": 0,
                 "use_parallel": True, "final_gamma_tol": None}[name]  # fmt: skip
        assert fp(dataclasses.replace(base, **{name: other})) == ref, name
    changed = {
        "dscale_order": 4, "omega": tuple(OMEGA[:-1]), "mixed": True, "gscales": False,
        "fit_tol": 0.01, "stop_tol": 0.0, "patience": 3, "gamma_tol": 1e-4,
        "band_weight": None, "gamma_relax": 0.02, "dfit_method": "trf", "slicot_fits": False,
    }  # fmt: skip
    assert set(changed) | set(unprinted) == {f.name for f in dataclasses.fields(MusynOptions)}
    for name, value in changed.items():
        assert fp(dataclasses.replace(base, **{name: value})) != ref, name
    assert fp(base, start=0.6) != ref
    assert fp(base, accept=True) != ref and fp(base, score=True) != ref
    with pytest.raises(ValueError, match="omega is None"):
        fp(MusynOptions())


def test_resume_with_options(tmp_path):
    """A checkpoint written by a run given options resumes under the keyword form of the
    same options (and more iterations) to the uninterrupted run, bit for bit."""
    P = _small_plant()
    ck = tmp_path / "ck.json"
    opts = MusynOptions(iterations=1, dscale_order=3, omega=tuple(OMEGA), starts=(1.0,))
    musyn(P, BLK, 1, 1, options=opts, progress=False, checkpoint=ck)
    kw = {"dscale_order": 3, "omega": OMEGA, "starts": (1.0,), "progress": False}
    resumed = musyn(P, BLK, 1, 1, iterations=2, checkpoint=ck, **kw)
    fresh = musyn(P, BLK, 1, 1, iterations=2, **kw)
    assert [h.mu_upper_peak for h in resumed.history] == [h.mu_upper_peak for h in fresh.history]
    for m in "ABCD":
        assert np.array_equal(getattr(resumed.K, m), getattr(fresh.K, m))
