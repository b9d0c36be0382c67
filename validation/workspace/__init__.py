"""Workspace study: which plate poses the full Pinocchio model reaches, and why not.

For a platform the study classifies plate poses with the closed-loop Pinocchio model
(:class:`stewart.kinematics.closed_loop.Kinematics`, limits checked here, not by the solver):

* a tilt map: poses ``[0, 0, z_home, alpha, beta, 0]`` on an (alpha, beta) grid;
* a translation map: poses ``[x, y, z_home, 0, 0, 0]`` on an (x, y) grid;
* rays from the home pose (tilt directions, translation directions, and up/down in z),
  scanned outward and bisected, which give the largest full-circle tilt and translation
  and the z range, and, per limit, where that limit alone would end the ray;
* the thesis's operating box ``|alpha|, |beta| <= 0.2 rad`` (corners and edges sampled
  exactly, in addition to the grid points inside it).

Each pose gets one reason code (:class:`Reason`): reachable, or the first failure in the
order loop closure, servo limit, universal-joint limit, spherical-joint limit, collision.
All failures of a closed pose are kept as a bit mask (:class:`Flag`), so that a plot can
show what would be reachable without one of the limits. "Loop closure" means: the loops
do not close in the home assembly mode (checked per leg, see
:class:`~stewart.validation.workspace.classifier.Classifier`); the
closed form (:func:`~stewart.kinematics.analytic.analytic_ik`) is used only as a cross-check
and as a last-resort starting guess, never for the verdict.

Separately from the classification, the study marks reachable poses that lie beyond a
forward-kinematic (type II) singularity seen from home (the determinant of the FK
Jacobian changed sign) and gives "well-conditioned" full-circle figures (condition number
at most ``condition_limit`` and no such singularity crossed).

Collisions are checked with coal through Pinocchio (:class:`CollisionChecker`) between the
bodies that must not touch; the pairs that are not checked are listed, with the reason,
in :attr:`WorkspaceResult.excluded_pairs`.

Tilt magnitudes are ``sqrt(alpha^2 + beta^2)`` in the (alpha, beta) plane of eq. 3's
angles (``R = Rz(0) Ry(beta) Rx(alpha)``); internally everything is radians and metres,
plots are labelled in degrees and millimetres.

Modules: :mod:`~stewart.validation.workspace.reasons` (reason codes and flags),
:mod:`~stewart.validation.workspace.settings`, :mod:`~stewart.validation.workspace.result`
(maps, rays, the box, the summary), :mod:`~stewart.validation.workspace.classifier` (one
pose), :mod:`~stewart.validation.workspace.study` (:func:`run_workspace_study`) and
:mod:`~stewart.validation.workspace.plots`.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "CLOSURE_TOLERANCE": "classifier",
    "CRITERIA": "reasons",
    "REASON_LABELS": "reasons",
    "Flag": "reasons",
    "GridMap": "result",
    "PoseSet": "result",
    "RaySet": "result",
    "Reason": "reasons",
    "WorkspaceResult": "result",
    "WorkspaceSettings": "settings",
    "reason_from_flags": "reasons",
    "run_workspace_study": "study",
    "write_plots": "plots",
})
