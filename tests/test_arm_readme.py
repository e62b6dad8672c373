"""The README's three-joint tables print what the commands printed.

``docs/results/arm3_design.txt`` is the output of ``extender design-arm --config
examples/arm3.toml --out DIR`` and ``docs/results/arm3_experiments.txt`` that of
``extender arm-experiments --design DIR --out DIR --duration 10`` (the README names the
commands). Every number in a row of the README's per-pose, per-cell and experiments
tables must be one the command printed on the matching line (the same digits: the README
copies them, it does not round them again); and every line the commands printed for a
pose, a cell or an experiment has its row in the README.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
DESIGN = (ROOT / "docs" / "results" / "arm3_design.txt").read_text(encoding="utf-8")
EXPERIMENTS = (ROOT / "docs" / "results" / "arm3_experiments.txt").read_text(encoding="utf-8")
NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


def _section() -> str:
    start = README.index("### The three-joint arm")
    return README[start : README.index("\n## ", start)]


def _rows(tag: str) -> dict[str, list[str]]:
    """README rows whose first cell is ``tag N`` (or an experiment's name): key → numbers."""
    out = {}
    for line in _section().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells and cells[0].startswith(tag):
            out[cells[0]] = NUMBER.findall(" ".join(cells[1:]))
    return out


def _printed(text: str, start: str) -> list[str]:
    """The output's lines from the line starting ``start`` (a table's header) on."""
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith(start))
    return lines[i + 1 :]


def _design_lines(header: str) -> dict[str, str]:
    out = {}
    for line in _printed(DESIGN, header):
        m = re.match(r"\s*(\d+)\s", line)
        if not m:
            break
        out[m.group(1)] = line
    return out


@pytest.mark.parametrize(("tag", "header"), [("pose ", "pose  order"), ("cell ", "cell  pose")])
def test_design_tables_are_the_commands(tag: str, header: str) -> None:
    printed = _design_lines(header)
    rows = _rows(tag)
    assert sorted(k.split()[1] for k in rows) == sorted(printed), (rows.keys(), printed.keys())
    for key, numbers in rows.items():
        line = printed[key.split()[1]]
        tokens = set(NUMBER.findall(line))
        missing = [n for n in numbers if n not in tokens]
        assert not missing, (key, missing, line)


def test_experiments_table_is_the_commands() -> None:
    printed = {
        line.split()[0]: line
        for line in _printed(EXPERIMENTS, "experiment")
        if line and not line.startswith("wrote")
    }
    rows = _rows("`")
    names = {k.strip("`") for k in rows}
    assert names == set(printed), (names, printed.keys())
    for key, numbers in rows.items():
        line = printed[key.strip("`")]
        tokens = set(NUMBER.findall(line))
        missing = [n for n in numbers if n not in tokens]
        assert not missing, (key, missing, line)


def test_the_readme_names_the_commands_and_the_figures() -> None:
    sec = _section()
    assert "extender design-arm --config examples/arm3.toml --out" in sec
    assert "extender arm-experiments --design" in sec and "--duration 10" in sec
    for name in re.findall(r"^(\S+)\s", EXPERIMENTS, flags=re.M):
        if name.startswith(("free_", "spring_", "wire_")):
            fig = f"docs/figures/arm3_{name}.png"
            assert fig in sec and (ROOT / fig).is_file(), fig


def test_the_recheck_the_readme_quotes() -> None:
    """docs/results/arm3_verify.txt (examples/arm3_verify.py --cells): the least robstab
    over the cells is the one the README states, and every cell passed."""
    text = (ROOT / "docs" / "results" / "arm3_verify.txt").read_text(encoding="utf-8")
    cells = re.findall(r"^cell \d+: .*robstab (\S+), .*; (True|False)$", text, flags=re.M)
    assert cells and all(ok == "True" for _, ok in cells)
    least = min(cells, key=lambda c: float(c[0]))[0]
    assert f"the least robstab {least}" in _section().replace("\n", " ")
