"""Pure analysis of run datasets: EMT theory (:mod:`.emt`) and hysteresis loops (:mod:`.hysteresis`).

No simulation here: functions on numpy arrays and xarray Datasets.
"""

from .emt import (
    EC_FACTOR_G123,
    EC_FACTOR_PAPER,
    EMTSolution,
    G0,
    G_asymptotic,
    G_emt,
    collapse_quality,
    e_critical,
    emt_stable,
    excess_rigidity,
    fit_marginal,
    p_c,
    solve_emt,
)
from .hysteresis import branch_view, loop_area, phi_p0, seed_average, zero_pressure_mask

__all__ = [
    "EC_FACTOR_G123",
    "EC_FACTOR_PAPER",
    "EMTSolution",
    "G0",
    "G_asymptotic",
    "G_emt",
    "branch_view",
    "collapse_quality",
    "e_critical",
    "emt_stable",
    "excess_rigidity",
    "fit_marginal",
    "loop_area",
    "p_c",
    "phi_p0",
    "seed_average",
    "solve_emt",
    "zero_pressure_mask",
]
