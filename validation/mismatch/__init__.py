"""The model-mismatch study: how well each reduced ball model predicts the full model.

Modules: :mod:`~stewart.validation.mismatch.runs` (settings, cases, full-model runs),
:mod:`~stewart.validation.mismatch.models` (the reduced models and their drives),
:mod:`~stewart.validation.mismatch.study` (the prediction windows, the study),
:mod:`~stewart.validation.mismatch.summary` (its results), and
:mod:`~stewart.validation.mismatch.plots` and :mod:`~stewart.validation.mismatch.report`.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "Case": "runs",
    "CaseResult": "summary",
    "MismatchResult": "summary",
    "MismatchSettings": "runs",
    "run_case": "study",
    "run_mismatch_study": "study",
    "write_plots": "plots",
    "write_study_report": "report",
})
