"""The ``extender-rt`` console script: the real-time binary's command line, in the wheel.

``pip install`` puts this on PATH as ``extender-rt``. It runs the same Rust code as
``target/release/extender-rt`` (compiled into ``extender._core``), so the flags, the
defaults and the exit status are the binary's. Building from source, the standalone
binary is ``cargo build --release --bin extender-rt``.
"""

from __future__ import annotations

import sys


def main() -> None:
    """Run ``extender-rt`` with this process's arguments and exit with its status."""
    from ._core import rt_main

    raise SystemExit(rt_main(["extender-rt", *sys.argv[1:]]))


if __name__ == "__main__":  # pragma: no cover - python -m extender._rt
    main()
