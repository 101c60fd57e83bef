"""Vehicle models. ``get_model(name, **overrides)`` builds one by name."""

from __future__ import annotations

import math

from vehicles.models.base import ENV_SIZE, InputSpec, VehicleModel, make_env
from vehicles.models.bluerov2 import bluerov2
from vehicles.models.remus100 import remus100

MODELS = {"remus100": remus100, "bluerov2": bluerov2}


def get_model(name: str, **overrides: float) -> VehicleModel:
    """A vehicle model by name, with parameter overrides; unknown names, and values that are not finite numbers
    (a NaN in a scenario's model_params would reach the dynamics), are clear errors."""
    try:
        factory = MODELS[name]
    except KeyError:
        raise ValueError(f"unknown vehicle model {name!r}; known: {sorted(MODELS)}") from None
    for key, value in overrides.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"parameter {key!r} must be a finite number, not {value!r}")
    return factory(**overrides)


__all__ = ["ENV_SIZE", "InputSpec", "VehicleModel", "get_model", "make_env"]
