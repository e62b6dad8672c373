"""``python -m extender``: the ``extender`` command line (design, analyze, identify, ...)."""

from __future__ import annotations

from .cli import main

if __name__ == "__main__":
    raise SystemExit(main())
