"""The public names of docs/conventions.md exist where users and tests look for them."""

from __future__ import annotations

import inspect

import extender


def test_api_names():
    for name in ("mussv", "mu_sweep", "hinfsyn", "hinfnorm", "musyn", "balred", "hsvd"):
        assert callable(getattr(extender.robust, name)), name
    assert callable(extender.paper.ExtenderProblem)
    for name in (
        "export_controller",
        "load_controller",
        "Controller",
        "PotterRls",
        "ForceEstimator",
        "simulate",
        "ExtenderError",
    ):
        assert hasattr(extender, name), name


def test_musyn_signature_matches_api():
    """musyn(P, blk, nmeas, ncon, *, options=MusynOptions(...), progress, checkpoint, ...)
    and the options' defaults as docs/api.md gives them."""
    params = inspect.signature(extender.robust.musyn).parameters
    for kw, default in (("options", None), ("progress", True), ("checkpoint", None)):
        assert params[kw].default == default, kw
        assert params[kw].kind is inspect.Parameter.KEYWORD_ONLY, kw
    assert params["keywords"].kind is inspect.Parameter.VAR_KEYWORD  # the options, one by one
    defaults = {f.name: f.default for f in extender.robust.MusynOptions.describe()}
    for kw, default in (("dscale_order", 5), ("mixed", False), ("omega", None)):
        assert defaults[kw] == default, kw
    assert "iterations" in defaults


def test_export_controller_signature_matches_api():
    params = inspect.signature(extender.export_controller).parameters
    assert params["dt"].default == 1e-3
    assert params["method"].default == "tustin"
