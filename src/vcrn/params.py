"""Bounded number types for the tunable parameters of every stage: the stages' frozen config
dataclasses annotate their fields with these, and ``vcrn.config`` refuses a value out of bounds."""

from __future__ import annotations

from typing import Annotated

from annotated_types import Ge, Gt, Le, Lt

Positive = Annotated[float, Gt(0)]
"""A length, sigma, threshold or ratio that must be above zero."""
NonNegative = Annotated[float, Ge(0)]
"""The same where zero switches the effect off."""
Fraction = Annotated[float, Ge(0), Le(1)]
"""A share between 0 and 1."""
AboveOne = Annotated[float, Gt(1)]
"""A factor that must exceed one: a pyramid's scale step, a growth, a condition number's limit."""
Tilt = Annotated[float, Ge(0), Lt(90)]
"""A slope or tilt in degrees, from 0 to below 90 (its tangent is finite)."""
Count = Annotated[int, Ge(1)]
"""A number of things or iterations, at least one."""
NonNegativeInt = Annotated[int, Ge(0)]
"""A count where zero is allowed (no levels, no margin)."""
Seed = Annotated[int, Ge(0)]
"""A random seed."""
