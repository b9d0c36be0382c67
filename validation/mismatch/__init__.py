"""The model-mismatch study: how well each reduced ball model predicts the full model."""
