"""The campaign report: ``DIR/report.html`` with the pass/fail heat map, the ESC-on minus passive
differences (the key metric's map, and a table of the common metrics per cell), the table of
failures and every run's figure (``DIR/plots/<id>.png``).

Heat map rows are the conditions of a manoeuvre (scenario, speed, amplitude), columns the
friction levels x controllers; a cell is green when the run passed, red when it failed,
and carries the manoeuvre's key metric (``key_metric`` of its file). The difference map
shows, per row and friction level, the key metric of each ESC controller minus the
passive car's (the figures are differences of the metric, negative = lower with the ESC).
"""

from __future__ import annotations

import html
import io
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap

from hil.scenarios import ScenarioResult
from hil.targets import HEADERS, row_cells
from hil.targets import finite_or_nan as _num


def run_figure(result: ScenarioResult) -> bytes:
    """Six panels of one run (path, yaw rate, sideslip, pressures, steering-wheel angle, speed) as
    PNG bytes."""
    ts, extra = result.timeseries, result.extra
    fig, ax = plt.subplots(3, 2, figsize=(10, 9))
    a = ax[0, 0]
    if "path" in extra:
        a.plot(extra["path"][0], extra["path"][1], color="0.6", lw=1, label="path")
    if extra.get("cones"):
        c = np.asarray(extra["cones"])
        a.plot(c[:, 0], c[:, 1], "^", color="orange", ms=4, label="cones")
    a.plot(ts.x_m, ts.y_m, color="C0", lw=1.5, label="CG")
    a.set(xlabel="X (m)", ylabel="Y (m)", title="path")
    a.legend(fontsize=7)
    a = ax[0, 1]
    a.plot(ts.t_s, np.degrees(ts.yaw_rate_radps), label="yaw rate")
    if np.any(np.isfinite(ts.yaw_rate_ref_radps)):
        a.plot(ts.t_s, np.degrees(ts.yaw_rate_ref_radps), "--", label="ECU reference")
    a.set(xlabel="t (s)", ylabel="deg/s", title="yaw rate")
    a.legend(fontsize=7)
    a = ax[1, 0]
    a.plot(ts.t_s, np.degrees(ts.beta_rad), label="beta")
    a.plot(ts.t_s, np.degrees(ts.alpha_r_rad), label="alpha_R")
    a.set(xlabel="t (s)", ylabel="deg", title="sideslip and rear slip")
    a.legend(fontsize=7)
    a = ax[1, 1]
    for i, w in enumerate(("FL", "FR", "RL", "RR")):
        a.plot(ts.t_s, ts.p_act_bar[:, i], color=f"C{i}", label=f"{w} actual")
        a.plot(ts.t_s, ts.p_req_bar[:, i], color=f"C{i}", ls=":", lw=1)
    a.set(xlabel="t (s)", ylabel="bar", title="caliper pressures (dotted: ESC request)")
    a.legend(fontsize=7, ncol=2)
    a = ax[2, 0]
    a.plot(ts.t_s, np.degrees(ts.swa_rad), color="C4")
    a.set(xlabel="t (s)", ylabel="deg", title="steering-wheel angle (driver or robot)")
    a = ax[2, 1]
    a.plot(ts.t_s, 3.6 * np.hypot(ts.vx_mps, ts.vy_mps), color="C5")
    a.set(xlabel="t (s)", ylabel="km/h", title="speed")
    s = result.spec
    fig.suptitle(f"{s.run_id}: {'pass' if result.passed else 'FAIL ' + '; '.join(result.why)}", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()


def _row_label(e: dict[str, Any]) -> str:
    amp = "" if e["amplitude"] is None else f" {e['amplitude']:g}{e['amplitude_unit']}"
    return f"{e['scenario']} {e['speed_kph']:g} km/h{amp}"


def heat_maps(summary: dict[str, Any], out_dir: Path) -> list[str]:
    """The two heat maps as PNG files in ``out_dir``; returns their names."""
    runs = [e for e in summary["runs"]]
    rows = sorted({_row_label(e) for e in runs})
    mus = sorted({e["mu"] for e in runs}, reverse=True)
    ctrls = [c for c in ("passive", "implicit", "explicit") if any(e["controller"] == c for e in runs)]
    ctrls += sorted({e["controller"] for e in runs} - set(ctrls))
    cols = [(m, c) for m in mus for c in ctrls]
    key = summary["key_metrics"]
    by = {(_row_label(e), e["mu"], e["controller"]): e for e in runs}
    status = np.full((len(rows), len(cols)), np.nan)
    fig, ax = plt.subplots(figsize=(1.0 + 0.75 * len(cols), 1.0 + 0.38 * len(rows)))
    for i, r in enumerate(rows):
        for j, (m, c) in enumerate(cols):
            e = by.get((r, m, c))
            if e is None:
                continue
            status[i, j] = 1.0 if e["pass"] else 0.0
            v = _num(e.get(key[e["scenario"]]))
            ax.text(j, i, "-" if math.isnan(v) else f"{v:.3g}", ha="center", va="center", fontsize=6)
    ax.imshow(status, cmap=ListedColormap(["#e8837c", "#8fd18f"]), vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(len(cols)), [f"mu {m:g}\n{c}" for m, c in cols], fontsize=6)
    ax.set_yticks(range(len(rows)), [f"{r} [{key[r.split()[0]]}]" for r in rows], fontsize=6)
    ax.set_title("pass (green) / fail (red); text: the scenario's key metric", fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "heatmap.png", dpi=110, bbox_inches="tight")  # the row labels whole
    plt.close(fig)
    esc = [c for c in ctrls if c != "passive"]
    names = ["heatmap.png"]
    if "passive" in ctrls and esc:
        dcols = [(m, c) for m in mus for c in esc]
        diff = np.full((len(rows), len(dcols)), np.nan)
        for i, r in enumerate(rows):
            for j, (m, c) in enumerate(dcols):
                e, p = by.get((r, m, c)), by.get((r, m, "passive"))
                if e is not None and p is not None:
                    k = key[e["scenario"]]
                    diff[i, j] = _num(e.get(k)) - _num(p.get(k))
        fig, ax = plt.subplots(figsize=(1.0 + 0.75 * len(dcols), 1.0 + 0.38 * len(rows)))
        lim = float(np.nanmax(np.abs(diff))) if np.any(np.isfinite(diff)) else 1.0
        ax.imshow(diff, cmap="coolwarm", vmin=-lim, vmax=lim, aspect="auto")
        for i in range(len(rows)):
            for j in range(len(dcols)):
                if math.isfinite(diff[i, j]):
                    ax.text(j, i, f"{diff[i, j]:+.3g}", ha="center", va="center", fontsize=6)
        ax.set_xticks(range(len(dcols)), [f"mu {m:g}\n{c} - passive" for m, c in dcols], fontsize=6)
        ax.set_yticks(range(len(rows)), [f"{r} [{key[r.split()[0]]}]" for r in rows], fontsize=6)
        ax.set_title("key metric: ESC on minus passive", fontsize=8)
        fig.tight_layout()
        fig.savefig(out_dir / "difference.png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        names.append("difference.png")
    return names


# the common metrics compared per cell between each ESC controller and the passive car
DIFFERENCE_METRICS = ("max_beta_deg", "max_yaw_rate_error_dps", "speed_loss_kph", "brake_time_s")


def difference_rows(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Per cell (conditions, friction) and ESC controller with a passive run of the same cell: both
    verdicts and, for ``DIFFERENCE_METRICS`` and the key metric, the ESC run's value, the passive
    car's and their difference (ESC minus passive)."""
    runs = summary["runs"]
    passive = {(_row_label(e), e["mu"]): e for e in runs if e["controller"] == "passive"}
    out = []
    for e in runs:
        p = passive.get((_row_label(e), e["mu"]))
        if e["controller"] == "passive" or p is None:
            continue
        key = summary["key_metrics"][e["scenario"]]
        metrics = [*DIFFERENCE_METRICS, *([key] if key not in DIFFERENCE_METRICS else [])]
        out.append({
            "row": _row_label(e), "mu": e["mu"], "controller": e["controller"],
            "pass": e["pass"], "passive_pass": p["pass"],
            "values": {k: (_num(e.get(k)), _num(p.get(k)), _num(e.get(k)) - _num(p.get(k))) for k in metrics},
        })
    return out


def _difference_html(rows: list[dict[str, Any]]) -> list[str]:
    h = ["<h2>ESC on vs passive, per cell</h2><p>Each cell: the ESC run's value / the passive car's "
         "(difference, ESC minus passive); verdicts ESC / passive.</p>"]
    h.append("<table border=1 cellpadding=3><tr><th>conditions</th><th>mu</th><th>controller</th>"
             "<th>verdict</th><th>metrics</th></tr>")
    for r in rows:
        verdict = f"{'pass' if r['pass'] else 'FAIL'} / {'pass' if r['passive_pass'] else 'FAIL'}"
        cells = "; ".join(
            f"{html.escape(k)} {v:.3g} / {q:.3g} ({d:+.3g})" for k, (v, q, d) in r["values"].items()
        )
        h.append(
            f"<tr><td>{html.escape(r['row'])}</td><td>{r['mu']:g}</td><td>{html.escape(r['controller'])}</td>"
            f"<td>{verdict}</td><td>{cells}</td></tr>"
        )
    h.append("</table>")
    return h


def _targets_html(block: dict[str, Any]) -> list[str]:
    verdict = "met" if block["met"] else "NOT met"
    h = [f"<h2>Sine-with-dwell targets: {verdict}</h2><p>Targets: "
         + html.escape(", ".join(f"{k} {v:g}" for k, v in block["targets"].items())) + "</p>"]
    heads = "".join(f"<th>{html.escape(c)}</th>" for c in HEADERS)
    h.append(f"<table border=1 cellpadding=3><tr>{heads}</tr>")
    for row in block["rows"]:
        h.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row_cells(row)) + "</tr>")
    h.append("</table>")
    misses = [m for row in block["rows"] for m in row["misses"]]
    if misses:
        h.append("<p>Missed:</p><ul>" + "".join(f"<li>{html.escape(m)}</li>" for m in misses) + "</ul>")
    return h


def failure_table(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """(run id, why) of every failed run, in the campaign's order."""
    return [(e["id"], "; ".join(e["why"])) for e in summary["runs"] if not e["pass"]]


def write_report(summary: dict[str, Any], out_dir: Path, extras: dict[str, Any]) -> Path:
    """``out_dir/report.html`` (heat maps, the transport, the manoeuvres' descriptions, pass rates,
    the ESC-on vs passive table, failures, per-run figures)."""
    maps = heat_maps(summary, out_dir)
    h = ["<html><head><meta charset='utf-8'><title>brakehil campaign</title></head><body>"]
    h.append("<h1>brakehil campaign</h1>")
    h.append(
        f"<p>{len(summary['runs'])} runs ({summary['ran']} run now, {summary['kept']} kept), "
        f"{html.escape(summary['executor'])}, wall {summary['wall_s']} s, CPU of the runs "
        f"{summary['cpu_s_runs']} s</p>"
    )
    for m in maps:
        h.append(f"<p><img src='{m}'></p>")
    transport = "in-process" if not summary.get("bus") else f"over the bus {summary['bus']['kind']}"
    h.append(f"<p>Every run {html.escape(transport)}.</p>")
    h.append("<h2>Manoeuvres</h2><table border=1 cellpadding=3><tr><th>scenario</th><th>what it is</th></tr>")
    for name, text in summary.get("descriptions", {}).items():
        h.append(f"<tr><td>{html.escape(name)}</td><td>{html.escape(text)}</td></tr>")
    h.append("</table>")
    h.append("<h2>Pass rates</h2><table border=1 cellpadding=3><tr><th>scenario</th><th>pass rate</th>")
    ctrls = sorted({c for s in summary["pass_rates"].values() for c in s["by_controller"]})
    h += [f"<th>{html.escape(c)}</th>" for c in ctrls] + ["</tr>"]
    for name, s in summary["pass_rates"].items():
        cells = "".join(
            f"<td>{s['by_controller'][c]['passed']}/{s['by_controller'][c]['runs']}</td>"
            if c in s["by_controller"]
            else "<td></td>"
            for c in ctrls
        )
        h.append(f"<tr><td>{html.escape(name)}</td><td>{s['pass_rate']:.2f}</td>{cells}</tr>")
    h.append("</table>")
    h += _difference_html(difference_rows(summary))
    if summary.get("swd_targets") is not None:
        h += _targets_html(summary["swd_targets"])
    h.append("<h2>Failures</h2><table border=1 cellpadding=3><tr><th>run</th><th>why</th></tr>")
    for rid, why in failure_table(summary):
        link = f"<a href='plots/{html.escape(rid)}.png'>{html.escape(rid)}</a>"
        h.append(f"<tr><td>{link}</td><td>{html.escape(why)}</td></tr>")
    h.append("</table><h2>Runs</h2>")
    for e in summary["runs"]:
        if (out_dir / "plots" / f"{e['id']}.png").exists():
            rid = html.escape(e["id"])
            h.append(f"<h3>{rid}</h3><img src='plots/{rid}.png' loading='lazy'>")
    h.append("</body></html>")
    path = out_dir / "report.html"
    path.write_text("\n".join(h))
    return path
