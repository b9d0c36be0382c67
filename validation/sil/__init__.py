"""Software-in-the-loop plants and the disturbances the studies put on them.

The full Pinocchio model and the exact reduced model, each as a control-loop Plant.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "AngleDisturbance": "disturbances",
    "DisturbedPlant": "disturbances",
    "FullModelPlant": "plants",
    "ReducedModelPlant": "plants",
    "SensorSettings": "plants",
})
