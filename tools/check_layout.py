"""The layout check of ``make lint``: layers, circles and body lengths (docs/architecture.md).

Fails (exit 1, one line per finding) on

- an import circle between Python modules of ``python/extender`` (module-level imports:
  an import inside a function runs later and cannot deadlock the import, but still
  counts for the layer rules below),
- an upward import: a module importing one of a higher layer (:data:`LAYERS`),
- a paper import from the toolbox: anything outside ``extender.paper`` and the CLI
  (``extender.commands``, ``extender.cli``) importing ``extender.paper``,
- a module-circle between the Rust modules of ``crates/extender-core/src`` (``crate::``
  and ``super::`` paths; a folder module's files are nodes of their own),
- a function body over :data:`MAX_BODY` lines, Python or Rust (from the ``def``/``fn``
  line to the last line of the body),
- a private name (``_x``) imported from another package folder of ``python/extender``
  (within a folder, modules share their private helpers; across folders, a name that is
  needed is public).

Hand-written: import-linter would cover the Python layers but not the Rust ones or the
body lengths, and one small script that knows both is easier to keep than two tools.
Usage: ``python tools/check_layout.py [--root DIR]``.
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from collections.abc import Iterable
from pathlib import Path

MAX_BODY = 120

#: Python layers, lowest first. A module may import its own layer and those below.
#: Keys are module names relative to ``extender`` (a package stands for all below it);
#: the longest matching prefix decides.
LAYERS: dict[str, int] = {
    # 0: leaves: the Rust extension, files, provenance, the version, the moved-path table
    "_core": 0,
    "_version": 0,
    "blas": 0,
    "reproducible": 0,
    "fileio": 0,
    "provenance": 0,
    "pickling": 0,
    "_moved": 0,
    # 1: the robust-control toolbox and its uncertain-system algebra
    "robust": 1,
    "robust.margins": 1,
    "robust.critical": 1,
    "robust.rays": 1,
    "robust.ucover": 1,
    "robust.hinfstruct": 1,
    "robust.ties": 1,
    "robust.mu_real": 1,
    "robust.dfit_slicot": 1,
    "robust.dk_parallel": 1,
    "robust.dk_dstep": 1,
    "uncertain": 1,
    "uncertain_file": 1,
    "uncertain_ops": 1,
    "arm": 1,
    # 2: export and the files the runtime loads, identification, the loop's contracts
    "export": 2,
    "ident": 2,
    "compat": 2,
    "_rt": 2,
    # 3: what runs a controller: simulation, closed-loop analysis, plots, sweeps
    "simulate": 3,
    "analysis": 3,
    "plots": 3,
    "sweeps": 3,
    "arm.design": 3,
    "arm.schedule": 3,
    "arm.switching": 3,
    "arm_experiments": 3,
    # 4: the paper, built from all of the above
    "paper": 4,
    "paper.readings": 4,
    "paper.reading_study": 4,
    "paper.plots.readings": 4,
    # 5: the command line, over the toolbox and the paper
    "commands": 5,
    "commands.readings": 5,
    "commands.reading_study": 5,
    "cli": 5,
    "__main__": 5,
    # the package facade re-exports the toolbox (layers 0-3) and loads nothing else
    "": 3,
}

#: Modules that may import ``extender.paper`` (besides the paper itself).
PAPER_USERS = ("commands", "cli", "__main__")


def _layer(mod: str) -> int:
    parts = mod.split(".")
    for n in range(len(parts), -1, -1):
        key = ".".join(parts[:n])
        if key in LAYERS:
            return LAYERS[key]
    raise KeyError(mod)


def _module_name(pkg_root: Path, path: Path) -> str:
    rel = path.relative_to(pkg_root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _resolve(mod: str, is_pkg: bool, node: ast.ImportFrom | ast.Import) -> list[str]:
    """Modules of ``extender`` (relative names) that an import statement names."""
    if isinstance(node, ast.Import):
        return [a.name[len("extender.") :] for a in node.names if a.name.startswith("extender.")]
    if node.level == 0:
        if node.module is None or not (
            node.module == "extender" or node.module.startswith("extender.")
        ):
            return []
        base = node.module[len("extender") :].lstrip(".")
    else:
        here = mod.split(".") if mod else []
        if not is_pkg:
            here = here[:-1]
        up = node.level - 1
        if up > len(here):
            return []
        here = here[: len(here) - up]
        base = ".".join(here + ([node.module] if node.module else []))
    # ``from . import x`` names submodule x (or a name of the package; both count as x,
    # which is conservative: a facade name is in the facade's layer anyway)
    if node.module is None:
        return [f"{base}.{a.name}".strip(".") for a in node.names]
    return [base]


def python_imports(pkg_root: Path) -> dict[str, list[tuple[str, int, bool]]]:
    """module → [(imported module, line, at module level)]."""
    out: dict[str, list[tuple[str, int, bool]]] = {}
    for path in sorted(pkg_root.rglob("*.py")):
        mod = _module_name(pkg_root, path)
        tree = ast.parse(path.read_text(), str(path))
        top = {id(n) for n in tree.body}
        for stmt in tree.body:  # imports under `if TYPE_CHECKING:` are not run
            if isinstance(stmt, ast.If):
                top |= {id(n) for n in stmt.body}
        deps: list[tuple[str, int, bool]] = []
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                for target in _resolve(mod, path.name == "__init__.py", node):
                    deps.append((target, node.lineno, id(node) in top))
        out[mod] = deps
    return out


def _folder(mod: str, is_pkg: bool) -> str:
    return mod if is_pkg else mod.rpartition(".")[0]


def private_imports(pkg_root: Path) -> list[str]:
    """``path:line: name from module`` for every private name imported across folders."""
    out = []
    for path in sorted(pkg_root.rglob("*.py")):
        mod = _module_name(pkg_root, path)
        here = _folder(mod, path.name == "__init__.py")
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.ImportFrom) or node.module == "__future__":
                continue
            targets = _resolve(mod, path.name == "__init__.py", node)
            if not targets or node.module is None:
                continue  # ``from . import x``: a module, in its own folder's package
            src_pkg = (pkg_root / targets[0].replace(".", "/")).is_dir()
            there = _folder(targets[0], src_pkg)
            if there == here:
                continue
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__") and a.name != "_core":
                    rel = path.relative_to(pkg_root.parents[1])
                    out.append(
                        f"{rel}:{node.lineno}: imports the private {a.name} from "
                        f"extender.{targets[0]}: make it public, or keep it in its folder"
                    )
    return out


def _known(mod: str, modules: Iterable[str]) -> str | None:
    """The longest module of the package that ``mod`` names (``a.b.name`` → ``a.b``)."""
    mods = set(modules) | {"_core"}  # the Rust extension has no .py file
    parts = mod.split(".")
    for n in range(len(parts), -1, -1):
        key = ".".join(parts[:n])
        if key in mods:
            return key
    return None


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component of more than one node (Tarjan), as a list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return comps


def check_python(root: Path) -> list[str]:
    pkg = root / "python" / "extender"
    imports = python_imports(pkg)
    problems: list[str] = []
    graph: dict[str, set[str]] = {m: set() for m in [*imports, "_core"]}
    for mod, deps in imports.items():
        where = f"python/extender/{mod.replace('.', '/') or '__init__'}"
        for target, line, top in deps:
            dep = _known(target, imports)
            if dep is None or dep == mod:
                continue
            if top and not (mod and dep == "" or mod.startswith(dep + ".") and dep):
                # a module importing its own package's __init__ is Python's normal order
                graph[mod].add(dep)
            is_paper = dep == "paper" or dep.startswith("paper.")
            in_paper = mod == "paper" or mod.startswith("paper.")
            if is_paper and not in_paper and not mod.startswith(PAPER_USERS):
                problems.append(
                    f"{where}:{line}: imports extender.{dep}: the toolbox imports no paper module"
                )
            elif _layer(dep) > _layer(mod) and not mod.startswith(dep + "."):
                problems.append(
                    f"{where}:{line}: imports extender.{dep} (layer {_layer(dep)}) from layer "
                    f"{_layer(mod)}: an upward import"
                )
    for comp in _cycles(graph):
        problems.append("python import circle: " + " -> ".join(f"extender.{c}" for c in comp))
    return problems + private_imports(pkg)


def python_bodies(paths: Iterable[Path]) -> list[tuple[Path, int, str, int]]:
    out = []
    for path in paths:
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                first = node.body[0]
                if (
                    isinstance(first, ast.Expr)
                    and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)
                ):  # the docstring is documentation, not body
                    n -= (first.end_lineno or first.lineno) - first.lineno + 1
                out.append((path, node.lineno, node.name, n))
    return out


_RUST_FN = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?(?:const\s+|async\s+|unsafe\s+)*fn\s+(\w+)")


def _strip_rust(text: str) -> str:
    """The source with comments, strings and char literals blanked (lines kept)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == "r" and re.match(r'r#*"', text[i:]) and not text[i - 1 : i].isalnum():
            hashes = re.match(r"r(#*)\"", text[i:]).group(1)  # type: ignore[union-attr]
            end = '"' + hashes
            j = text.find(end, i + 2 + len(hashes))
            j = n if j < 0 else j + len(end)
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append(re.sub(r"[^\n]", " ", text[i : j + 1]))
            i = j + 1
        elif c == "'" and re.match(r"'(\\.|[^\\'])'|'\\u\{[0-9a-fA-F]+\}'", text[i:]):
            m = re.match(r"'(\\.|[^\\'])'|'\\u\{[0-9a-fA-F]+\}'", text[i:])
            out.append(" " * len(m.group(0)))  # type: ignore[union-attr]
            i += len(m.group(0))  # type: ignore[union-attr]
        else:
            out.append(c)
            i += 1
    return "".join(out)


def rust_bodies(paths: Iterable[Path]) -> list[tuple[Path, int, str, int]]:
    out = []
    for path in paths:
        lines = _strip_rust(path.read_text()).split("\n")
        for k, line in enumerate(lines):
            m = _RUST_FN.match(line)
            if not m:
                continue
            depth, started = 0, False
            for j in range(k, len(lines)):
                for ch in lines[j]:
                    if ch == "{":
                        depth, started = depth + 1, True
                    elif ch == "}":
                        depth -= 1
                    elif ch == ";" and not started and depth == 0:
                        break  # a declaration without a body (trait item, extern fn)
                else:
                    if started and depth == 0:
                        out.append((path, k + 1, m.group(1), j - k + 1))
                        break
                    continue
                if started and depth == 0:
                    out.append((path, k + 1, m.group(1), j - k + 1))
                break
    return out


def _rust_node(src: Path, path: Path) -> str:
    rel = path.relative_to(src).with_suffix("")
    parts = [p for p in rel.parts if p not in ("mod", "lib", "main")]
    return "::".join(parts) or "crate"


def check_rust(root: Path) -> list[str]:
    src = root / "crates" / "extender-core" / "src"
    files = [p for p in sorted(src.rglob("*.rs")) if "bin" not in p.relative_to(src).parts]
    nodes = {_rust_node(src, p): p for p in files}
    graph: dict[str, set[str]] = {n: set() for n in nodes}
    for node, path in nodes.items():
        text = _strip_rust(path.read_text())
        # the code of `mod tests` may use anything of its own module's parent
        body = re.split(r"#\[cfg\(test\)\]\s*mod\s+tests", text)[0]
        parent = node.rsplit("::", 1)[0] if "::" in node else ""
        refs = [r for r in re.findall(r"\bcrate((?:::\w+)+)", body)]
        refs += [
            (f"::{parent.replace('::', '::')}" if parent else "") + r
            for r in re.findall(r"\bsuper((?:::\w+)+)", body)
        ]
        for ref in refs:
            parts = ref.strip(":").split("::")
            for n in range(len(parts), 0, -1):
                target = "::".join(parts[:n])
                if target in nodes:
                    break
            else:
                continue
            # a folder's mod.rs re-exports its children: that is not a dependency
            if target != node and not target.startswith(node + "::"):
                if node.startswith(target + "::"):
                    continue  # a child naming its folder's own items
                graph[node].add(target)
    return ["rust module circle: " + " -> ".join(comp) for comp in _cycles(graph)]


def check_bodies(root: Path) -> list[str]:
    py = [
        p
        for d in ("python", "tests", "benches", "examples", "tools")
        for p in sorted((root / d).rglob("*.py"))
    ]
    rs = [p for d in ("crates", "benches") for p in sorted((root / d).rglob("*.rs"))]
    rs = [p for p in rs if "target" not in p.parts]
    out = []
    for path, line, name, n in python_bodies(py) + rust_bodies(rs):
        if n > MAX_BODY:
            out.append(
                f"{path.relative_to(root)}:{line}: {name} is {n} lines; "
                f"expected at most {MAX_BODY} (cut it into named steps)"
            )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    args = ap.parse_args(argv)
    problems = check_python(args.root) + check_rust(args.root) + check_bodies(args.root)
    for p in problems:
        print(p)
    if problems:
        print(f"layout check: {len(problems)} problem(s) (docs/architecture.md)")
        return 1
    print(f"layout check: no circle, no upward or paper import, no body over {MAX_BODY} lines")
    return 0


if __name__ == "__main__":
    sys.exit(main())
