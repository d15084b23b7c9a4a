"""brakehil law info: the figures of an explicit-law artifact, computed from the artifact itself."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ecu.codegen import stats
from ecu.explicit import artifact, packed, roads, zero
from hil.cli import UsageError

INFO_DESCRIPTION = """\
Print the figures of a law artifact: partitions, regions, tree depth, parameter box, tolerances,
the layer 3 slack, the synthesis statistics and the hashes. With --tables, also pack the law as
brakehil codegen does (this takes a few seconds) and print what the packing does: table sizes,
the worst-case operation count, output rows stored at the lowest exponent, the nodes a descent
visits on the sine-with-dwell points, and the points without output in the artifact and in the
tables."""


ROADS_DESCRIPTION = """\
Print, for every road friction level with a law (ecu/explicit/roads), the law's regions, table
bytes and worst-case operation count (packed as brakehil codegen does), whether its generated
tables are current and its library built, and the totals against the budgets: each road's
tables within 1 MiB, all roads together within 4 MiB. Exit status 1 when a budget is exceeded."""


def add_law_option(p: argparse.ArgumentParser) -> None:
    """``--law FILE`` or ``--road NAME``: the law artifact a command reads (the same in every subcommand)."""
    p.add_argument(
        "--law",
        type=Path,
        metavar="FILE",
        help="law artifact (default: the road's, ecu/explicit/law.json for the dry road)",
    )
    p.add_argument(
        "--road",
        choices=roads.NAMES,
        help="the law of this road friction (ecu/explicit/roads): dry (default) or mu<level>; "
        "with it the command uses that road's artifact, settings, tables and library",
    )


def selected_road(args: argparse.Namespace) -> tuple[roads.Road, Path]:
    """The road of ``--road`` (dry by default) and the artifact to read (``--law`` or the road's)."""
    if args.law is not None and args.road is not None:
        raise UsageError("--law and --road exclude each other (--road names the road's artifact)")
    road = roads.by_name(args.road or "dry")
    return road, args.law if args.law is not None else road.law_path


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "law",
        help="inspect an explicit-law artifact",
        description="Inspect an explicit-law artifact (ecu/explicit/law.json).",
    )
    sub = p.add_subparsers(dest="law_command", metavar="COMMAND")
    sub.required = True
    info = sub.add_parser("info", help="print the figures of the law", description=INFO_DESCRIPTION)
    add_law_option(info)
    info.add_argument("--json", type=Path, metavar="FILE", help="also write the figures to FILE (JSON)")
    info.add_argument(
        "--tables", action="store_true", help="also pack the law and print the figures of its C tables"
    )
    info.add_argument(
        "--samples",
        type=int,
        default=40_000,
        metavar="N",
        help="with --tables: random points at which holes are counted (default 40000)",
    )
    info.add_argument("--seed", type=int, default=1, metavar="S", help="seed of those points (default 1)")
    info.set_defaults(func=run_info)
    rd = sub.add_parser(
        "roads", help="the laws of every road friction and their budgets", description=ROADS_DESCRIPTION
    )
    rd.add_argument("--json", type=Path, metavar="FILE", help="also write the figures to FILE (JSON)")
    rd.set_defaults(func=run_roads)


def summary(law: artifact.Law) -> dict:
    """The artifact's own figures."""
    return {
        "partitions": len(law.partitions),
        "regions": law.n_regions,
        "depth_max": law.tree.depth_max(),
        "box": {"lo": list(law.box_lo), "hi": list(law.box_hi), "params": list(artifact.PARAMS)},
        "tolerances": dict(law.tolerances),
        "u_feas_n": law.u_feas_n,
        "zero_move": None if law.zero_move is None else {
            "bound_n": law.zero_move["bound_n"],
            "flops": zero.flops(int(law.zero_move["np_steps"])),
        },
        "synthesis": dict(law.stats),
        "config_hash": law.config_hash,
        "law_hash": law.law_hash,
    }


def _lines(info: dict) -> list[str]:
    box = info["box"]
    tol = info["tolerances"]
    ranges = zip(box["params"], box["lo"], box["hi"], strict=True)
    lines = [
        f"law {info['law_hash']} (configuration {info['config_hash']})",
        f"  {info['partitions']} partitions, {info['regions']} regions, k-d tree depth {info['depth_max']}",
        "  box: " + ", ".join(f"{n} [{lo:g}, {hi:g}]" for n, lo, hi in ranges),
        "  tolerances: "
        + ", ".join(f"{k} {v:g}" for k, v in sorted(tol.items()))
        + f"; layer 3 slack {info['u_feas_n']:.6g} N",
    ]
    zm = info.get("zero_move")
    lines.append(
        "  layer 0: none"
        if zm is None
        else f"  layer 0: zero move where the NLP's optimum is proven within {zm['bound_n']:g} N of 0 "
        f"on every wheel ({zm['flops']} arithmetic ops)"
    )
    syn = info["synthesis"]
    if syn:
        lines.append("  synthesis: " + ", ".join(f"{k} {_num(v)}" for k, v in sorted(syn.items())))
    tab = info.get("packing")
    if tab:
        t, o = tab["tables"], tab["tables"]["ops"]
        rows, d, h = tab["output_rows"], tab["descent"], tab["no_output"]
        lines += [
            f"tables (search {tab['search']}, tree rows {tab['tree_rows']}): {t['table_bytes']} bytes",
            f"  entry grid {t['grid_cells']} cells ({' x '.join(str(n) for n in t['grid_dims'])}), "
            f"{t['nodes']} k-d nodes, {t['faces']} faces ({t['row_refs']} row references), "
            f"{t['laws']} affine laws, {t['urows']} output rows",
            f"  layer 2: search trees in {t['tree_partitions']} partitions ({t['tree_nodes']} nodes, "
            f"{t['leaves']} leaves, {t['leaf_candidates']} leaf candidates, largest step "
            f"{tab['leaf_step_max']}), sequential in {t['partitions'] - t['tree_partitions']}",
            f"  worst case: {o['depth_max']} nodes, {o['rows_worst']} half-planes, "
            f"{o['flops_worst']} arithmetic ops (layer 0 included: {o['zero_move_flops']})",
            f"  output rows at the lowest exponent {rows['exp_min']} above their own: "
            f"{rows['raised_to_exp_min']} of {rows['distinct']} "
            f"(error <= {rows['raised_error_n_per_term']:.3g} N per term)",
            f"  descent over {d['points']} sine-with-dwell points: {d['from_grid_mean']:.2f} nodes on "
            f"average, at most {d['from_grid_max']} (from the root: {d['from_root_mean']:.2f}, "
            f"at most {d['from_root_max']})",
            f"  no output at {h['samples']} random points (seed {h['seed']}): artifact {h['artifact']}, "
            f"tables {h['tables']}, both {h['both']}",
        ]
    return lines


def _num(v: object) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def run_info(args: argparse.Namespace) -> int:
    if args.samples < 1:
        raise UsageError(f"--samples must be >= 1, got {args.samples}")
    road, law_path = selected_road(args)
    try:
        law = artifact.load(law_path)
    except artifact.LawError as exc:
        raise UsageError(str(exc)) from None
    info = summary(law)
    if args.law is None:
        info["road"] = {"name": road.name, "mu": road.mu}
    if args.tables:
        from hil.benchmarks.implicit import sample_points

        print("brakehil law info: packing the tables ...", file=sys.stderr, flush=True)
        pk = packed.pack(law)
        info["packing"] = {
            "search": packed.DEFAULT_SEARCH,
            "tree_rows": packed.TREE_ROWS,
            **stats.table_figures(law, pk, sample_points(2000), args.samples, args.seed),
        }
    print("\n".join(_lines(info)), flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
    return 0


def road_figures() -> dict:
    """Every synthesised road's figures (:data:`ROADS_DESCRIPTION`) and the totals."""
    from ecu import codegen

    rows: list[dict[str, Any]] = []
    for road in roads.synthesised():
        gen = codegen.generate_file(road.law_path)
        rows.append(
            {
                "road": road.name,
                "mu": road.mu,
                "law_hash": gen.law_hash,
                "partitions": gen.stats.partitions,
                "regions": gen.stats.regions,
                "table_bytes": gen.stats.table_bytes,
                "ops": gen.ops.to_json(),
                "tables_current": gen.is_current(road.generated_dir),
                "library_built": road.lib_path.is_file(),
                "within_budget": gen.stats.table_bytes <= roads.ROAD_BUDGET_BYTES,
            }
        )
    total = sum(r["table_bytes"] for r in rows)
    return {
        "roads": rows,
        "total_table_bytes": total,
        "road_budget_bytes": roads.ROAD_BUDGET_BYTES,
        "total_budget_bytes": roads.TOTAL_BUDGET_BYTES,
        "within_budget": total <= roads.TOTAL_BUDGET_BYTES and all(r["within_budget"] for r in rows),
    }


def run_roads(args: argparse.Namespace) -> int:
    try:
        info = road_figures()
    except artifact.LawError as exc:
        raise UsageError(str(exc)) from None
    for r in info["roads"]:
        o = r["ops"]
        print(
            f"{r['road']:>6} (mu {r['mu']:g}) law {r['law_hash']}: {r['partitions']} partitions, "
            f"{r['regions']} regions, {r['table_bytes']} table bytes; worst case {o['depth_max']} nodes + "
            f"{o['rows_worst']} half-planes ({o['flops_worst']} arithmetic ops); tables "
            f"{'current' if r['tables_current'] else 'STALE (brakehil codegen --road ' + r['road'] + ')'}, "
            f"library {'built' if r['library_built'] else 'MISSING (make -C firmware_c)'}"
        )
    print(
        f"total {info['total_table_bytes']} table bytes (budget {info['total_budget_bytes']}, "
        f"{info['road_budget_bytes']} per road): {'within' if info['within_budget'] else 'OVER'} budget",
        flush=True,
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
    return 0 if info["within_budget"] else 1
