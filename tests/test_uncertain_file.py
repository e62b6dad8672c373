"""Uncertain-plant files: UncertainPlant.save and uncertain.load (docs/uncertain-format.md)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import control
import numpy as np
import pytest
from example_models import own_plant

from extender import uncertain as U

ROOT = Path(__file__).resolve().parents[1]
OMEGA = np.logspace(-2, 3, 40)


def three_kinds() -> U.UncertainPlant:
    """ureal + ultidyn (2×1) + ucomplex (used twice: a repeated block), with units."""
    k = U.ureal("k", 4.0, range=(3.0, 6.0))  # asymmetric: a ≠ 0 in the LFT
    e = U.ucomplex("e", 2.0, radius=0.5)
    d = U.ultidyn("d", (2, 1), bound=0.3)
    parts = [
        control.tf([1.0], [1.0, 0.5, 0.0], inputs="fnet", outputs="x"),
        k.block("x", "fk"),
        e.block(["x", "u"], ["fe", "ue"]),
        U.named(control.tf([1.0], [0.01, 1.0]), "ue", "ud"),
        d.block("ud", ["p0", "p1"]),
        U.combine("fnet", {"d_in": 1.0, "u": 1.0, "fk": -1.0, "fe": -0.1, "p0": 1.0}),
        U.combine("y", {"x": 1.0, "p1": 0.2}),
        U.combine("e_p", {"x": 1.0}),
    ]
    up = U.assemble(parts, inputs=["d_in", "u"], outputs=["e_p", "y"])
    up.units = {"u": "N", "y": "m", "d_in": "N", "e_p": "m"}
    return up


def delta_values(up: U.UncertainPlant) -> dict[str, Any]:
    vals: dict[str, Any] = {}
    for el, (r, c) in zip(up.elements, up.sizes, strict=True):
        if el.kind == "real":
            vals[el.name] = 0.7
        elif el.kind == "complex":
            vals[el.name] = 0.3 - 0.6j
        else:
            vals[el.name] = (0.2 + 0.5j) * np.ones((r, c)) / max(r, c)
    return vals


@pytest.mark.parametrize("make", [own_plant, three_kinds], ids=["own_plant", "three_kinds"])
def test_load_of_save_has_the_same_frequency_response(make: Any, tmp_path: Path) -> None:
    up = make()
    path = up.save(tmp_path / "up.json")
    back = U.load(path)
    vals = delta_values(up)
    for v in ({}, vals):
        assert np.max(np.abs(up.freqresp(OMEGA, v) - back.freqresp(OMEGA, v))) <= 1e-9
    assert back.P.input_labels == up.P.input_labels
    assert back.P.output_labels == up.P.output_labels
    assert back.blk.tolist() == up.blk.tolist()
    assert back.elements == up.elements
    assert back.sizes == up.sizes
    assert back.units == up.units
    assert not [p.name for p in tmp_path.iterdir() if p.name != "up.json"]  # no temporary left


def test_three_kinds_has_every_block_kind() -> None:
    up = three_kinds()
    assert [el.kind for el in up.elements] == ["real", "complex", "dynamic"]
    assert up.blk.tolist() == [[-1, 0], [2, 0], [2, 1]]


def test_a_refused_save_leaves_the_existing_file(tmp_path: Path) -> None:
    up = three_kinds()
    path = up.save(tmp_path / "up.json")
    before = path.read_text()
    bad = U.UncertainPlant(up.P, up.blk, up.elements, up.sizes, {"nope": "N"})
    with pytest.raises(ValueError, match="not channels of P"):
        bad.save(path)
    A = np.array(up.P.A, dtype=float)
    A[0, 0] = np.nan
    P = control.ss(A, up.P.B, up.P.C, up.P.D, inputs=up.P.input_labels, outputs=up.P.output_labels)
    with pytest.raises(ValueError, match=r"\(not written\): field `A\[0\]\[0\]` is NaN"):
        U.UncertainPlant(P, up.blk, up.elements, up.sizes).save(path)
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["up.json"]


def _doc(tmp_path: Path) -> dict[str, Any]:
    path = three_kinds().save(tmp_path / "good.json")
    return json.loads(path.read_text())  # type: ignore[no-any-return]


def _refused(tmp_path: Path, doc: Any, *, text: str | None = None) -> str:
    path = tmp_path / "bad.json"
    path.write_text(text if text is not None else json.dumps(doc))
    with pytest.raises(ValueError) as err:
        U.load(path)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: ")
    return msg


def test_nan_is_refused_naming_the_field(tmp_path: Path) -> None:
    text = json.dumps(_doc(tmp_path)).replace('"bound": 0.3', '"bound": NaN')
    msg = _refused(tmp_path, None, text=text)
    assert "field `elements[2].bound` is NaN; expected a finite number" in msg
    doc = _doc(tmp_path)
    row = "[1e999" + ", 0.0" * (len(doc["B"][0]) - 1) + "]"  # 1e999 parses as inf
    text = json.dumps(doc).replace(json.dumps(doc["B"][0]), row, 1)
    msg = _refused(tmp_path, None, text=text)
    assert "field `B[0][0]` is Infinity; expected a finite number" in msg


def test_wrong_matrix_shape_is_refused(tmp_path: Path) -> None:
    doc = _doc(tmp_path)
    doc["C"][1] = doc["C"][1][:-1]
    msg = _refused(tmp_path, doc)
    n = len(doc["A"])
    assert "field `C[1]` is " in msg
    assert f"expected a row of {n} numbers" in msg
    doc = _doc(tmp_path)
    doc["D"].pop()
    assert "field `D` is " in _refused(tmp_path, doc)


def test_unknown_field_is_refused(tmp_path: Path) -> None:
    doc = _doc(tmp_path)
    doc["gain"] = 2
    assert "the document: unknown key(s) ['gain']" in _refused(tmp_path, doc)
    doc = _doc(tmp_path)
    doc["elements"][0]["percent"] = 20
    assert "elements[0]: unknown key(s) ['percent']" in _refused(tmp_path, doc)
    doc = _doc(tmp_path)
    doc["inputs"][0]["min"] = 0
    assert "inputs[0]: unknown key(s) ['min']" in _refused(tmp_path, doc)


def test_missing_field_is_refused(tmp_path: Path) -> None:
    doc = _doc(tmp_path)
    del doc["sizes"]
    assert "field `sizes` is missing from the document" in _refused(tmp_path, doc)
    doc = _doc(tmp_path)
    del doc["elements"][1]["radius"]
    assert "field `elements[1].radius` is missing" in _refused(tmp_path, doc)


def test_wrong_version_and_format_are_refused(tmp_path: Path) -> None:
    doc = _doc(tmp_path)
    doc["version"] = 2
    msg = _refused(tmp_path, doc)
    assert "field `version` is 2; expected one of the supported versions [1]" in msg
    doc["version"] = True
    assert "field `version` is true" in _refused(tmp_path, doc)
    doc = _doc(tmp_path)
    doc["format"] = "extender.plant"
    assert 'field `format` is "extender.plant"; expected "extender.uncertain-plant"' in _refused(
        tmp_path, doc
    )


def test_bool_for_a_number_is_refused(tmp_path: Path) -> None:
    doc = _doc(tmp_path)
    doc["elements"][0]["nominal"] = True
    msg = _refused(tmp_path, doc)
    assert "field `elements[0].nominal` is true; expected a finite number" in msg
    doc = _doc(tmp_path)
    doc["A"][0][0] = False
    assert "field `A[0][0]` is false; expected a finite number" in _refused(tmp_path, doc)
    doc = _doc(tmp_path)
    doc["dt"] = False
    assert "field `dt` is false" in _refused(tmp_path, doc)


def test_inconsistent_blocks_are_refused(tmp_path: Path) -> None:
    doc = _doc(tmp_path)
    doc["blk"][1] = [-2, 0]
    msg = _refused(tmp_path, doc)
    assert "field `blk[1]` is [-2, 0]; expected [2, 0] (the complex element `e`)" in msg
    doc = _doc(tmp_path)
    doc["sizes"][2] = [1, 1]
    assert "field `sizes[2]` is [1, 1]; expected [2, 1]" in _refused(tmp_path, doc)
    doc = _doc(tmp_path)
    doc["elements"][0]["lo"] = 5.0
    assert "lo < nominal < hi" in _refused(tmp_path, doc)


def test_not_json_and_duplicate_keys_are_refused(tmp_path: Path) -> None:
    assert "not JSON" in _refused(tmp_path, None, text='{"format": ')
    text = json.dumps(_doc(tmp_path)).replace('"dt": 0.0', '"dt": 0.0, "dt": 0.0')
    assert "key `dt` appears twice" in _refused(tmp_path, None, text=text)
