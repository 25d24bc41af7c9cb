"""Terms of the model that are known to vanish, found from the parameters before tracing.

With the paper's preset the arm moves in a horizontal plane (g = 0, Assumption 4) and
alpha = 0, so the gravity terms m g l cos(theta) of (6), (17), (26) are zero and
cos(alpha delta) of (6), (17) is one, at every sample. Leaving them out of the scan saves
13 ``cos`` per sample without changing any result: a term is left out only when its
parameter is a concrete zero in the true plant and in the nominal model, never when it is
traced (under ``jax.grad``, ``vmap`` or ``jit`` of the parameters the full model is kept, so
derivatives with respect to g and alpha stay exact).
"""

from __future__ import annotations

import jax
import numpy as np

from ._params import Params

TERMS = ("g", "alpha")  # Plant fields whose zero removes a term


def _concrete_zero(value) -> bool:
    if isinstance(value, jax.core.Tracer):
        return False
    try:
        return bool(np.all(np.asarray(value) == 0))
    except (TypeError, jax.errors.ConcretizationTypeError):
        return False


def known_zeros(params: Params) -> tuple[str, ...]:
    """The names of :data:`TERMS` that are concretely zero in ``params.plant`` and
    ``params.nominal`` (a static key of the compiled loop)."""
    return tuple(
        name
        for name in TERMS
        if _concrete_zero(getattr(params.plant, name))
        and _concrete_zero(getattr(params.nominal, name))
    )
