"""Neighbourhood operators ``H`` (Sec. 2.6), registered by name.

>>> from meshmark.operators import build_operator, operator_names
>>> "mean" in operator_names() and "bezier" in operator_names()
True
"""

from .base import (
    LinearisedOperator,
    NeighbourhoodOperator,
    build_operator,
    operator_choices,
    operator_names,
    operator_parameters,
    register_operator,
)
from .ring import KnnOperator, MeanOperator, MedianOperator

__all__ = [
    "KnnOperator",
    "LinearisedOperator",
    "MeanOperator",
    "MedianOperator",
    "NeighbourhoodOperator",
    "build_operator",
    "operator_choices",
    "operator_names",
    "operator_parameters",
    "register_operator",
]
