"""The fractional operators ``Config.fractional`` names: "gl", "soe", "oustaloup", and
any operator given to :func:`register_operator`."""

from __future__ import annotations

from .._base.registry import Registry
from .gl import GrunwaldLetnikov
from .operator import FractionalOperator
from .oustaloup import Oustaloup
from .soe import SumOfExponentials

_OPERATORS = Registry("fractional operator")


def register_operator(name: str, operator: type[FractionalOperator]) -> type[FractionalOperator]:
    """Make the operator class ``operator`` selectable as ``Config(fractional=name)``.

    Returns the class. Raises ``ValueError`` if it is not a subclass of
    :class:`FractionalOperator`, if the name is not an identifier, or if another class is
    registered under ``name`` (registering the same class again is allowed).
    """
    if not isinstance(operator, type) or not issubclass(operator, FractionalOperator):
        raise ValueError(
            f"operator = {operator!r}; allowed: a subclass of flexjax.FractionalOperator"
        )
    return _OPERATORS.add(name, operator, describe=lambda known: known.__name__)


def get_operator(name: str) -> type[FractionalOperator]:
    """The operator class registered as ``name``; ``ValueError`` naming the registered ones."""
    return _OPERATORS.get(name)


def operator_names() -> tuple[str, ...]:
    """Names of every registered operator, built-ins first, in registration order."""
    return _OPERATORS.names()


register_operator("gl", GrunwaldLetnikov)
register_operator("soe", SumOfExponentials)
register_operator("oustaloup", Oustaloup)

FRACTIONAL_METHODS = operator_names()  # the built-in operators
