"""Metadata of a settings field: its unit and the range its value must lie in.

Every block's settings are frozen dataclasses whose fields carry this metadata,
``field(metadata=meta("s", gt=0.0, le=1.0))``; ``hil.settings`` checks the bounds
when it loads a YAML file and names the unit in its message. The helper lives
here, below ``ecu`` and ``plant``, so that both may use it (the plant never
imports ``ecu``, and neither imports ``hil``).
"""

from __future__ import annotations


def meta(
    unit: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> dict[str, object]:
    """The metadata mapping of a field measured in ``unit`` (``"-"`` for a pure number).

    A value must be > ``gt``, >= ``ge``, < ``lt`` and <= ``le`` for each bound given;
    a bound left out is not checked. The keys are ``unit`` and the bounds given, as
    ``hil.settings`` reads them. The bounds are keywords, so a misspelt one is a
    ``TypeError`` when the dataclass is defined, not a bound silently ignored.
    """
    bounds = {"gt": gt, "ge": ge, "lt": lt, "le": le}
    return {"unit": unit, **{name: value for name, value in bounds.items() if value is not None}}
