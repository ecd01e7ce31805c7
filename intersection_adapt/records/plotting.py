"""The one matplotlib set-up: a headless backend, and saving a figure atomically.

Every figure of the package (run curves, the report's, the dose study's) is made through
``pyplot()`` and written with ``save_figure``; matplotlib is imported only when a figure is
drawn, so commands that draw none do not pay for it.
"""

from __future__ import annotations

from typing import Any

from intersection_adapt.atomic import atomic_path


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: Any, dpi: int = 120) -> None:
    """Lay out, save atomically as PNG and close a matplotlib figure."""
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)
    pyplot().close(fig)
