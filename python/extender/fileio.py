"""Safe file writes: atomic replace through an exclusively created temporary file.

Why not ``path.with_suffix(".tmp").write_text(...)``: a predictable temporary name is a
symlink trap (the write follows a planted ``K.json.tmp -> ~/.bashrc`` and overwrites the
target), and two writers share it. Here the temporary file is created with ``O_EXCL``
(``tempfile.mkstemp``: a random name, never an existing file or link) in the target's own
directory, so the final :func:`os.replace` is a same-filesystem atomic rename: a reader
sees the old file or the new one, never half of either.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["atomic_write_text", "numpy_default", "refuse_unknown", "strict_json"]


def atomic_write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; return the path.

    Raises
    ------
    IsADirectoryError
        ``path`` is an existing directory (nothing is left behind).
    FileNotFoundError
        The parent directory does not exist.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = atomic_write_text(d / "a.json", "{}")
    >>> (d / "a.json").read_text(), sorted(p.name for p in d.iterdir())
    ('{}', ['a.json'])
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a directory; expected a file path to write")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"directory {parent} does not exist (writing {path})")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    try:
        with os.fdopen(fd, "w", encoding=encoding) as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        # never leave the temporary file behind, whatever failed
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def refuse_unknown(
    where: str,
    data: Mapping[str, Any],
    known: Iterable[str],
    *,
    error: Callable[[str], Exception] = ValueError,
    hint: str = "",
) -> None:
    """Refuse the keys of ``data`` that are not in ``known``, naming them and the known ones.

    The one check behind every "unknown key" error of the package's files (sweep and
    problem TOML tables), so they all read alike.

    Parameters
    ----------
    where : str
        What ``data`` is, for the message: a file, or a file and its table
        (``"s.toml: [design]"``).
    data : mapping
        The keys given (a parsed table).
    known : iterable of str
        The keys accepted.
    error : callable, optional
        The exception to raise, made from the message (default ValueError; e.g. a
        subclass that callers catch by file kind).
    hint : str, optional
        What to do about it, appended to the message after "; ".

    Raises
    ------
    ValueError
        ``"{where}: unknown key(s) [...]; expected some of [...]"``, both lists sorted.

    Examples
    --------
    >>> refuse_unknown("s.toml: [design]", {"order": 6}, ("order", "mixed"))
    >>> refuse_unknown("s.toml: [design]", {"ordr": 6}, ("order", "mixed"))
    Traceback (most recent call last):
    ...
    ValueError: s.toml: [design]: unknown key(s) ['ordr']; expected some of ['mixed', 'order']
    """
    names = set(known)
    unknown = sorted(set(data) - names)
    if unknown:
        msg = f"{where}: unknown key(s) {unknown}; expected some of {sorted(names)}"
        raise error(f"{msg}; {hint}" if hint else msg)


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def numpy_default(o: Any) -> Any:
    """``json.dumps``'s ``default`` for numpy values: scalars and arrays as Python ones."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def strict_json(obj: Any, *, default: Any = numpy_default, indent: int | None = 1) -> str:
    """Standard JSON text: NaN and ±inf (which ``json.dumps`` would write as the
    non-standard ``NaN``/``Infinity``) become ``null``; numpy scalars and arrays are
    written as numbers and lists.

    Examples
    --------
    >>> import numpy as np
    >>> strict_json({"mu": float("nan"), "n": [1.0, float("inf")]}, indent=None)
    '{"mu": null, "n": [1.0, null]}'
    >>> strict_json({"k": np.float64(2.5), "x": np.array([1, 2])}, indent=None)
    '{"k": 2.5, "x": [1, 2]}'
    """
    # a first pass through ``default`` turns numpy values into Python ones
    text = json.dumps(obj, default=default)
    return json.dumps(_finite(json.loads(text)), indent=indent, allow_nan=False)
