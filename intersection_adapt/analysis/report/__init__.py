"""The claim-by-claim report: load saved results, measure every claim, draw, render REPORT.md.

Reads only saved results (the grid study's ``per_seed.csv``, the crossing study's run folders,
the family and dose studies): ``inputs.py`` loads and checks them, ``measure.py`` turns them
into records (the claims of ``analysis/claims.py`` and the crossing's statistics),
``figures.py`` draws, and ``markdown.py`` renders ``REPORT.md``; the headline table also goes
into the README between ``<!-- claims:start -->`` and ``<!-- claims:end -->``. Results whose
run records name different commits, a dirty tree or no commit are refused unless
``allow_mixed``; the report's header names the commit(s) either way.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext

from intersection_adapt.analysis.claim_inputs import Measurement
from intersection_adapt.analysis.claims import Claim
from intersection_adapt.analysis.report import figures, markdown
from intersection_adapt.analysis.report.inputs import ReportRequest, load_inputs, provenance_line
from intersection_adapt.analysis.report.measure import measure
from intersection_adapt.atomic import write_atomic
from intersection_adapt.errors import writable_dir

__all__ = ["ReportRequest", "build_report", "provenance_line"]


def build_report(
    request: ReportRequest, hold: Callable[[], AbstractContextManager] = nullcontext
) -> list[tuple[Claim, Measurement]]:
    """Measure every claim from the saved results and write the report (and the README block).

    Args:
        request: what to read and where to write.
        hold: entered once the inputs are checked, around every write (the command passes the
            output folder's lock, ``intersection_adapt.locks.folder_lock``).

    Raises:
        UsageError: bad input (``inputs.load_inputs``), found before anything is written;
            another command holding the output folder (from ``hold``).
    """
    inputs = load_inputs(request)
    with hold():
        return _write(request, inputs)


def _write(request: ReportRequest, inputs) -> list[tuple[Claim, Measurement]]:
    measured = measure(inputs, request.config)
    figdir = writable_dir(request.out.parent / "report_figures", "report folder")
    names = figures.draw(inputs, request, figdir)
    rel = figdir.relative_to(request.out.parent)
    write_atomic(request.out, markdown.render(request, inputs, measured, names, rel))
    if inputs.readme is not None:
        write_atomic(request.readme, markdown.readme_with_claims(inputs.readme, measured))
    return measured.claims
