"""Studies that judge the models and controllers against the full Pinocchio model."""
