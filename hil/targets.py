"""Sine-with-dwell targets of a campaign: the ESC judged against the passive car run by run.

A campaign matrix file may give ``swd_targets`` (:class:`SwdTargets`); the campaign then
collects its sine-with-dwell runs (every manoeuvre of kind ``swd``: both directions) per
friction level and controller (:func:`swd_table`) and judges each ESC row:

- J1 and J2 of every run below their limits (the R13-H limits by default);
- the largest sideslip of every run no larger than the passive car's in the same conditions (the
  same manoeuvre, friction, speed and amplitude; within ``beta_tolerance_deg``: where the ESC has
  nothing to do, a small amplitude, it must not brake, and then equals the passive car), and at
  most ``beta_max_deg`` (below ``low_mu_below``: ``beta_max_low_mu_deg``); the table counts the
  runs strictly below the passive car's;
- the yaw rate's swing back past straight ahead after the steer (``yaw_overshoot_dps``) at most
  ``overshoot_max_dps``;
- the lateral displacement of every run at least the passive car's;
- an explicit law within ``dj_max_pp`` of its online NMPC in J1 and J2, run by run (the
  pairs of :data:`PARTNERS`, when both ran).

A row's verdict is the conjunction of those checks; every miss is named with its run. The
passive rows give the figures only. A check that cannot be made (no passive run of a cell,
no partner) is reported as missing, not as met.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from dbc.fieldmeta import meta

PASSIVE = "passive"
# explicit law -> the online NMPC it is the explicit solution of
PARTNERS = {"explicit": "implicit", "explicit_adaptive": "implicit_adaptive"}


@dataclass(frozen=True)
class SwdTargets:
    """What every ESC run of the sine-with-dwell series must reach (campaign ``swd_targets``)."""

    j1_max_pct: float = field(default=35.0, metadata=meta("%", gt=0.0))
    j2_max_pct: float = field(default=20.0, metadata=meta("%", gt=0.0))
    beta_max_deg: float = field(default=5.0, metadata=meta("deg", gt=0.0))
    beta_max_low_mu_deg: float = field(default=8.0, metadata=meta("deg", gt=0.0))
    low_mu_below: float = field(default=0.5, metadata=meta("-", gt=0.0))
    overshoot_max_dps: float = field(default=5.0, metadata=meta("deg/s", ge=0.0))
    dj_max_pp: float = field(default=1.0, metadata=meta("pp", ge=0.0))
    beta_tolerance_deg: float = field(default=0.05, metadata=meta("deg", ge=0.0))

    def beta_limit(self, mu: float) -> float:
        return self.beta_max_low_mu_deg if mu < self.low_mu_below else self.beta_max_deg


def _cell(e: dict[str, Any]) -> tuple[Any, ...]:
    return (e["scenario"], e["mu"], e["speed_kph"], e["amplitude"])


def finite_or_nan(v: Any) -> float:
    """A summary value as a float: NaN for a missing or non-finite one."""
    return float(v) if isinstance(v, int | float) and math.isfinite(float(v)) else math.nan


def _worst(values: Iterable[float]) -> float:
    vals = [v for v in values if not math.isnan(v)]
    return max(vals) if vals else math.nan


def swd_table(
    entries: list[dict[str, Any]], kinds: Mapping[str, str], targets: SwdTargets
) -> list[dict[str, Any]]:
    """One row per (friction, controller) over the runs whose scenario is of kind ``swd``
    (``kinds``: scenario name -> kind), friction levels from high to low, passive first."""
    swd = [e for e in entries if kinds.get(e["scenario"]) == "swd"]
    by_cell = {(_cell(e), e["controller"]): e for e in swd}
    groups: dict[tuple[float, str], list[dict[str, Any]]] = {}
    for e in swd:
        groups.setdefault((e["mu"], e["controller"]), []).append(e)
    order = sorted(groups, key=lambda k: (-k[0], k[1] != PASSIVE, k[1]))
    return [_row(mu, ctrl, groups[(mu, ctrl)], by_cell, targets) for mu, ctrl in order]


def _row(
    mu: float,
    ctrl: str,
    runs: list[dict[str, Any]],
    by_cell: dict[tuple[Any, str], dict[str, Any]],
    targets: SwdTargets,
) -> dict[str, Any]:
    misses: list[str] = []
    below = compared = 0
    disp_margin: list[float] = []
    dj: list[float] = []
    partner = PARTNERS.get(ctrl)
    esc = ctrl != PASSIVE
    for e in runs if esc else []:  # the passive rows give the figures only
        rid = e["id"]
        beta = finite_or_nan(e.get("max_beta_deg"))
        for key, what, unit, limit, strict in (
            ("J1_pct", "J1", "%", targets.j1_max_pct, True),
            ("J2_pct", "J2", "%", targets.j2_max_pct, True),
            ("max_beta_deg", "sideslip", "deg", targets.beta_limit(mu), False),
            ("yaw_overshoot_dps", "overshoot", "deg/s", targets.overshoot_max_dps, False),
        ):
            v = finite_or_nan(e.get(key))
            if math.isnan(v):
                misses.append(f"{rid}: {what} not measured")
            elif not (v < limit if strict else v <= limit):
                misses.append(f"{rid}: {what} {v:.1f} {unit} (limit {limit:g})")
        p = by_cell.get((_cell(e), PASSIVE))
        if p is None:
            misses.append(f"{rid}: no passive run in the same conditions")
        else:
            compared += 1
            p_beta = finite_or_nan(p.get("max_beta_deg"))
            below += int(beta < p_beta)
            if not beta <= p_beta + targets.beta_tolerance_deg:
                misses.append(f"{rid}: sideslip {beta:.2f} deg above the passive car's {p_beta:.2f}")
            disp, p_disp = (finite_or_nan(x.get("lateral_displacement_m")) for x in (e, p))
            margin = disp - p_disp
            disp_margin.append(margin)
            if not margin >= 0.0:
                misses.append(f"{rid}: lateral displacement {margin:+.2f} m against the passive car's")
        if partner is not None:
            q = by_cell.get((_cell(e), partner))
            if q is None:
                misses.append(f"{rid}: no {partner} run in the same conditions")
            else:
                d = max(abs(finite_or_nan(e.get(k)) - finite_or_nan(q.get(k))) for k in ("J1_pct", "J2_pct"))
                dj.append(d)
                if not d <= targets.dj_max_pp:
                    misses.append(f"{rid}: |dJ| {d:.2f} pp against {partner} (limit {targets.dj_max_pp:g})")
    return {
        "mu": mu,
        "controller": ctrl,
        "runs": len(runs),
        "worst_J1_pct": _worst(finite_or_nan(e.get("J1_pct")) for e in runs),
        "worst_J2_pct": _worst(finite_or_nan(e.get("J2_pct")) for e in runs),
        "max_beta_deg": _worst(finite_or_nan(e.get("max_beta_deg")) for e in runs),
        "beta_limit_deg": targets.beta_limit(mu) if esc else None,
        "below_passive": f"{below}/{compared}" if esc else None,
        "max_overshoot_dps": _worst(finite_or_nan(e.get("yaw_overshoot_dps")) for e in runs),
        "min_displacement_margin_m": min(disp_margin) if disp_margin else None,
        "r13h_fails": sum(1 for e in runs if not finite_or_nan(e.get("r13h_pass")) >= 1.0),
        "partner": partner,
        "max_dJ_pp": max(dj) if dj else None,
        "runs_over_dJ": sum(1 for d in dj if not d <= targets.dj_max_pp) if partner else None,
        "met": (not misses) if esc else None,
        "misses": misses,
    }


def _fmt(v: Any, spec: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and math.isnan(v):
        return "n/a"
    return format(v, spec)


HEADERS = (
    "mu", "controller", "runs", "worst J1 / J2 %", "max sideslip deg (limit)", "below passive",
    "max overshoot deg/s", "displacement - passive, min m", "R13-H fails", "max |dJ| pp (runs over)",
    "targets",
)  # fmt: skip


def row_cells(row: dict[str, Any]) -> list[str]:
    """The cells of one row, in the order of :data:`HEADERS`."""
    met = row["met"]
    verdict = "-" if met is None else ("met" if met else f"{len(row['misses'])} missed")
    return [
        f"{row['mu']:g}",
        row["controller"],
        str(row["runs"]),
        f"{_fmt(row['worst_J1_pct'], '.1f')} / {_fmt(row['worst_J2_pct'], '.1f')}",
        f"{_fmt(row['max_beta_deg'], '.1f')} ({_fmt(row['beta_limit_deg'], 'g')})",
        row["below_passive"] or "-",
        _fmt(row["max_overshoot_dps"], ".1f"),
        _fmt(row["min_displacement_margin_m"], "+.2f"),
        str(row["r13h_fails"]),
        f"{_fmt(row['max_dJ_pp'], '.2f')} ({_fmt(row['runs_over_dJ'], 'd')})",
        verdict,
    ]


def markdown(rows: list[dict[str, Any]]) -> str:
    """The table as Markdown (the campaign prints it; the README quotes it)."""
    lines = ["| " + " | ".join(HEADERS) + " |", "|" + "---|" * len(HEADERS)]
    lines += ["| " + " | ".join(row_cells(r)) + " |" for r in rows]
    return "\n".join(lines)
