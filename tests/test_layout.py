"""The house: the toolbox loads no paper module, the old paths still work (with a warning),
and the layout check (tools/check_layout.py, docs/architecture.md) passes here and catches
what it is for on a small tree made to break it."""

from __future__ import annotations

import importlib
import importlib.util
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _checker():  # noqa: ANN202 - the script's module
    spec = importlib.util.spec_from_file_location("check_layout", ROOT / "tools/check_layout.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_toolbox_loads_no_paper_module() -> None:
    code = (
        "import sys, extender, extender.robust, extender.uncertain, extender.analysis, "
        "extender.export, extender.simulate, extender.ident, extender.sweeps, extender.plots\n"
        "print(sorted(m for m in sys.modules if m.startswith('extender.paper')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.parametrize("old", sorted(importlib.import_module("extender._moved").MOVED))
def test_an_old_module_path_is_the_new_module_with_a_warning(old: str) -> None:
    from extender._moved import MOVED

    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=MOVED[old].replace(".", r"\.")):
        mod = importlib.import_module(old)
    assert mod is importlib.import_module(MOVED[old])
    assert mod.__spec__ is not None and mod.__spec__.name == MOVED[old]  # its own spec


def test_old_attribute_paths_warn_and_give_the_paper_objects() -> None:
    import extender
    from extender import ident
    from extender.paper import ExtenderProblem
    from extender.paper import ident as paper_ident

    with pytest.warns(DeprecationWarning, match=r"extender\.paper\.ExtenderProblem"):
        assert extender.ExtenderProblem is ExtenderProblem
    with pytest.warns(DeprecationWarning, match=r"extender\.paper\.ident\.reproduce_table1"):
        assert ident.reproduce_table1 is paper_ident.reproduce_table1
    import extender.sweeps
    from extender.paper import sweep as paper_sweep

    with pytest.warns(DeprecationWarning, match=r"extender\.paper\.sweep\.DesignOptions"):
        assert extender.sweeps.DesignOptions is paper_sweep.DesignOptions  # type: ignore[attr-defined]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(AttributeError, match="no attribute 'nope'"):
            _ = extender.nope  # type: ignore[attr-defined]


def test_the_repository_passes_its_layout_check(capsys: pytest.CaptureFixture[str]) -> None:
    assert _checker().main(["--root", str(ROOT)]) == 0, capsys.readouterr().out


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    (tmp_path / "crates/extender-core/src").mkdir(parents=True, exist_ok=True)
    return tmp_path


def test_the_layout_check_finds_circles_upward_paper_and_private_imports(
    tmp_path: Path,
) -> None:
    root = _tree(
        tmp_path,
        {
            "python/extender/__init__.py": "",
            "python/extender/robust/__init__.py": "",
            "python/extender/robust/a.py": "from . import b\n",
            "python/extender/robust/b.py": "from . import a\n",
            "python/extender/export.py": "def f():\n    from .simulate import x\n",
            "python/extender/simulate.py": "from .paper.models import P\n",
            "python/extender/paper/__init__.py": "",
            "python/extender/paper/models.py": "from ..robust.a import _helper, public\nP = 1\n",
        },
    )
    found = "\n".join(_checker().check_python(root))
    assert "python import circle: extender.robust.a -> extender.robust.b" in found
    assert "export:2: imports extender.simulate (layer 3) from layer 2" in found
    assert "simulate:1: imports extender.paper.models: the toolbox imports no paper" in found
    assert "paper/models.py:1: imports the private _helper from extender.robust.a" in found
    assert "public" not in found.replace("make it public", "")


def test_the_layout_check_finds_a_long_body_and_a_rust_circle(tmp_path: Path) -> None:
    # both count from the def/fn line to the last line of the body (docstring excluded)
    long_py = "def f():\n    '''doc\n    string'''\n" + "    x = 1\n" * 120
    ok_py = "def g():\n    '''doc\n" + "    more doc\n" * 200 + "    '''\n" + "    x = 1\n" * 119
    long_rs = "fn big() {\n" + "    let _x = 1;\n" * 119 + "}\n"
    ok_rs = "fn small() {\n" + '    let _s = "}";\n' * 118 + "}\n"
    root = _tree(
        tmp_path,
        {
            "python/f.py": long_py,
            "python/g.py": ok_py,
            "crates/extender-core/src/lib.rs": "mod a;\nmod b;\n",
            "crates/extender-core/src/a.rs": "use crate::b::X;\n" + long_rs,
            "crates/extender-core/src/b.rs": "use crate::a::Y;\n" + ok_rs,
        },
    )
    mod = _checker()
    bodies = "\n".join(mod.check_bodies(root))
    assert "python/f.py:1: f is 121 lines" in bodies
    assert "python/g.py" not in bodies  # its docstring does not count
    assert "a.rs:2: big is 121 lines" in bodies
    assert "small" not in bodies  # a brace in a string does not count
    assert mod.check_rust(root) == ["rust module circle: a -> b"]
