"""``stewart study thesis``: the thesis's section V experiments on both plants, reported.

Modules: :mod:`~stewart.validation.thesis.study` (the experiments and one run),
:mod:`~stewart.validation.thesis.parallel` (where the runs run),
:mod:`~stewart.validation.thesis.analysis` (their figures) and
:mod:`~stewart.validation.thesis.report` (tables, figures, the page).
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "RunResult": "study",
    "RunSpec": "study",
    "StudySettings": "study",
    "analyse": "analysis",
    "experiment_specs": "study",
    "format_tables": "report",
    "offset_removed": "analysis",
    "run_one": "study",
    "run_specs": "parallel",
    "write_thesis_report": "report",
})
