"""A simulated vehicle: the state and the integrator. The hardware bridge implements the same two calls.

A simulated plant may differ from the model its controller predicts with: a scenario's ``[vehicles.plant]`` table
(:class:`PlantTable`, docs/scenarios.md) scales its mass, added mass, drag, thrust and fin lift and gives it a net
buoyancy; :func:`plant_model` makes that plant's model, a perturbed copy of the nominal one. The controller, its
estimator and the leader's predictions keep the nominal model.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from vehicles.arrays import all_finite
from vehicles.models import VehicleModel
from vehicles.models.base import PlantFactorError
from vehicles.models.dynamics import advance
from vehicles.schema import Config, Finite, decode

FACTOR_RANGE = (0.5, 2.0)  # a plant more than twice or half its model in any of these is another vehicle
FACTORS = ("mass", "added_mass", "drag", "thrust", "fin_lift")


class PlantTable(Config):
    """How a simulated plant differs from its model: scale factors (None: the model's) and a net buoyancy."""

    mass: Finite | None = None  # rigid-body mass and inertia (weight and buoyancy with them)
    added_mass: Finite | None = None
    drag: Finite | None = None  # every damping term: hull and cross-flow drag, linear and quadratic damping
    thrust: Finite | None = None  # the propeller's or thrusters' force for a command
    fin_lift: Finite | None = None  # the fins' lift for an angle (a model with fins only)
    buoyancy_n: Finite | None = None  # N, buoyancy less weight beside the model's (positive: it floats up)

    def check(self) -> None:
        lo, hi = FACTOR_RANGE
        for name in FACTORS:
            value = getattr(self, name)
            if value is not None and not lo <= value <= hi:
                raise ValueError(f"{name}: expected a factor from {lo:g} to {hi:g} (a plant further off its model "
                                 f"is another vehicle), got {value:g}")

    def given(self) -> dict[str, float]:
        """The factors and buoyancy the table sets, by name."""
        return {name: value for name in self.__struct_fields__ if (value := getattr(self, name)) is not None}


def plant_model(model: VehicleModel, table: PlantTable | None) -> VehicleModel:
    """The model a simulated plant integrates: ``model`` itself without a table (or an empty one), else a copy
    with the perturbed parameter array of the model's ``plant_params``. PlantFactorError names a factor the model
    cannot take and says why."""
    given = table.given() if table is not None else {}
    if not given:
        return model
    if model.plant_params is None:
        raise PlantFactorError(next(iter(given)), f"the {model.name} model has no plant factors")
    return dataclasses.replace(model, params=model.plant_params(**given))


def named_numbers(option: str, pairs: Sequence[str]) -> dict[str, float]:
    """``NAME=NUMBER`` pairs of a command-line option as a dict; a pair that is not one is a ValueError naming it."""
    values: dict[str, float] = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        try:
            values[name] = float(text) if sep else float("")
        except ValueError:
            raise ValueError(f"{option} {pair}: expected NAME=NUMBER") from None
    return values


def plant_from_pairs(option: str, pairs: Sequence[str], model: VehicleModel) -> PlantTable | None:
    """A command-line option's ``NAME=NUMBER`` pairs (``drag=0.6``) as a plant table for ``model``, checked as a
    scenario's ``[vehicles.plant]`` is; None for none. A ValueError names the option and what is wrong."""
    if not pairs:
        return None
    values = named_numbers(option, pairs)
    try:
        table = decode(values, PlantTable)
        plant_model(model, table)  # a factor the model has no use for (fin_lift on a BlueROV2) is refused here
    except PlantFactorError as exc:
        raise ValueError(f"{option} {exc.field}: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{option} {exc}") from None
    return table


class SimulatedPlant:
    """Owns a vehicle's true state; ``apply`` integrates it over one control period (RK4, fixed step)."""

    def __init__(self, model: VehicleModel, x0: np.ndarray, step: float = 0.05) -> None:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (model.n_state,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"plant: initial state must be {model.n_state} finite numbers")
        if not step > 0:
            raise ValueError("plant: integration step must be > 0")
        self.model = model
        self.x = x0.copy()
        self.step = step

    def state(self) -> np.ndarray:
        return self.x.copy()

    def apply(self, u: np.ndarray, env: np.ndarray, period: float) -> np.ndarray:
        """Hold command u (saturated to the actuator bounds) and environment env for one period. A step that
        would leave the state non-finite (the integration diverged) raises ValueError and keeps the state."""
        u = self.model.clip_input(np.asarray(u, dtype=float))
        if not (all_finite(u) and all_finite(env)):
            raise ValueError("plant: non-finite command or environment")
        x = advance(self.model.model_id, self.x, u, np.asarray(env, dtype=float), self.model.params, period,
                    self.step)
        if not all_finite(x):
            raise ValueError("plant: the integration diverged (a non-finite state); the state is kept")
        self.x = x
        return self.x.copy()
