"""Vehicle models. ``get_model(name, **overrides)`` builds one by name."""

from __future__ import annotations

from vehicles.models.base import ENV_SIZE, InputSpec, VehicleModel, make_env
from vehicles.models.bluerov2 import bluerov2
from vehicles.models.remus100 import remus100

MODELS = {"remus100": remus100, "bluerov2": bluerov2}


def get_model(name: str, **overrides: float) -> VehicleModel:
    """A vehicle model by name, with parameter overrides; unknown names are a clear error."""
    try:
        factory = MODELS[name]
    except KeyError:
        raise ValueError(f"unknown vehicle model {name!r}; known: {sorted(MODELS)}") from None
    return factory(**overrides)


__all__ = ["ENV_SIZE", "InputSpec", "VehicleModel", "get_model", "make_env"]
