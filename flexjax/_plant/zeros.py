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

from .params import Params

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
    _check_params(params, "known_zeros")
    return tuple(
        name
        for name in TERMS
        if _concrete_zero(getattr(params.plant, name))
        and _concrete_zero(getattr(params.nominal, name))
    )


def pin_zeros(params: Params, zeros: tuple[str, ...]) -> Params:
    """``params`` with the terms ``zeros`` (names of :data:`TERMS`) set to a concrete zero
    in the plant and the nominal model, so that a traced copy of ``params`` (inside
    ``jax.jit`` of a function of the parameters) still leaves those terms out of the scan.

    For a caller that knows them zero, e.g. from :func:`known_zeros` of the concrete
    parameters before the trace (``tuning.Objective`` does this: g and alpha are never
    tuned). A name outside :data:`TERMS` raises ``ValueError``."""
    _check_params(params, "pin_zeros")
    if isinstance(zeros, str) or not hasattr(zeros, "__iter__"):
        raise TypeError(f"pin_zeros: zeros = {zeros!r}; allowed: a tuple of names from "
                        f"{list(TERMS)}")  # fmt: skip
    unknown = [name for name in zeros if name not in TERMS]
    if unknown:
        raise ValueError(f"zeros = {zeros!r}; allowed: names from {list(TERMS)}")
    if not zeros:
        return params
    fields = {name: np.float64(0.0) for name in zeros}
    return params.replace(
        plant=params.plant.replace(**fields), nominal=params.nominal.replace(**fields)
    )


def _check_params(params, what: str) -> None:
    if not isinstance(params, Params):
        hint = " (a flexjax.Batch: pass its .params)" if hasattr(params, "values") and hasattr(
            params, "params") else ""  # fmt: skip
        raise TypeError(f"{what}: params = {type(params).__name__}{hint}; allowed: a "
                        "flexjax.Params")  # fmt: skip
