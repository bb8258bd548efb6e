"""The calibration's search: differential evolution over one stage of parameters from a
seeded Latin hypercube whose first member is the stage's start, and the budget arithmetic
of its population (docs/calibration.md)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import differential_evolution
from scipy.stats import qmc

from service.calibration.space import Stage
from service.errors import InvalidInput

#: Called after each evaluation with (evaluations so far, total, best objective so far).
Progress = Callable[[int, int, float], None]


def population_size(budget: int) -> int:
    """Differential evolution's population for a budget (scipy needs at least 5)."""
    if budget < 5:
        raise InvalidInput("the budget must be at least 5 evaluations", field="budget")
    return 10 if budget >= 30 else 5


def search_stage(
    stage: Stage, seed: int, trace: list[float], progress: Progress | None, total: int
) -> np.ndarray:
    """Differential evolution over one stage from a seeded Latin hypercube whose first
    member is the stage's start; the best vector."""
    pop = population_size(stage.budget)
    generations = (stage.budget - pop) // pop

    def objective(x: np.ndarray) -> float:
        value = stage.objective(x)
        trace.append(value)
        if progress is not None:
            progress(len(trace), total, min(trace))
        return value

    lo = [b[0] for b in stage.bounds]
    hi = [b[1] for b in stage.bounds]
    unit = qmc.LatinHypercube(d=len(stage.dims), rng=np.random.default_rng(seed)).random(pop)
    result = differential_evolution(
        objective,
        stage.bounds,
        maxiter=generations,
        init=qmc.scale(unit, lo, hi),
        x0=np.clip(stage.x0, lo, hi),
        rng=np.random.default_rng(seed),
        polish=False,
        tol=0.0,
        atol=-1.0,  # never "converged": KS is quantised, a population often ties on a plateau
        updating="immediate",
    )
    return np.asarray(result.x, dtype=float)


def stage_evaluations(budget: int) -> int:
    """The evaluations differential evolution makes for a stage's budget."""
    pop = population_size(budget)
    return pop * ((budget - pop) // pop + 1)
