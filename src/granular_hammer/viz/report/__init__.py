"""``granular-hammer report``: the paper's analysis of a data set, as a short paper.

Writes ``phenomenology.csv`` (one row per experiment), the figures of the paper
regenerated from the data (:mod:`granular_hammer.viz.paper_figures`) and
``report.md``, a page that shows them with the key numbers. Given the output
folder of ``infer`` (it holds ``posterior.nc`` and a copy of the data in
``data/``), the report adds the ODE posterior and compares it with the scaling
fits and with the paper's estimates.
"""

from granular_hammer.viz.report.inputs import ReportInputs, check_side_files, resolve_inputs
from granular_hammer.viz.report.page import write_report

__all__ = ["ReportInputs", "check_side_files", "resolve_inputs", "write_report"]
