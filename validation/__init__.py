"""Studies that judge the models and controllers against the full Pinocchio model.

The package ``stewart.validation`` (folder ``validation/``).

- :mod:`~stewart.validation.validate`: ``stewart validate`` and its report.
- :mod:`~stewart.validation.ik_validation`: eq. 6 against the closed-loop IK.
- :mod:`~stewart.validation.workspace`: the reachable workspace and its maps.
- :mod:`~stewart.validation.mismatch`: the model-mismatch study.
- :mod:`~stewart.validation.sil`: the software-in-the-loop plants and disturbances.
- :mod:`~stewart.validation.thesis`: the thesis's section V experiments.
- :mod:`~stewart.validation.bench_control`: ``stewart bench control``.

Imports the physics (:mod:`stewart`) and :mod:`stewart.control`, never hil.
"""
