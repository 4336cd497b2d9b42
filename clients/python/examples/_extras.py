"""What the examples need beyond the package itself: matplotlib, for the figures, is the
package's ``examples`` extra. Without it every example that does not draw still runs
(``experiment_a.py`` writes a plain PNG instead), and the ones that draw stop at once with
a one-line hint."""

from __future__ import annotations

import sys

#: How to get the figures.
HINT = "pip install './clients/python[examples]'"


def require_matplotlib(example: str) -> None:
    """Exits (status 1) with a one-line hint when matplotlib is missing, before any work."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        sys.exit(f"{example} draws with matplotlib, which is not installed: {HINT}")
