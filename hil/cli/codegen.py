"""brakehil codegen: write the C tables of the explicit law (firmware_c/generated)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ecu import codegen
from ecu.config import DEFAULT_PATH as CONTROLLER_CONFIG
from ecu.config import ControllerConfig
from ecu.explicit import artifact
from ecu.explicit.roads import Road
from hil import settings
from hil.cli import UsageError
from hil.cli.law import add_law_option, selected_road

DESCRIPTION = """\
Write enmpc_law_data.c and enmpc_law_data.h (the law's tables) and enmpc_abi.h (the constants
the C shares with Python) from the law artifact, and firmware_c/include/enmpc_consts.h (the wheel
order and the request deadband of ecu/controller.yaml, the same for every law), and print the
worst-case operation count of one evaluation. With --road, the law of that road friction
(ecu/explicit/roads) into its own directory firmware_c/generated/<road>. Then rebuild the
libraries: make -C firmware_c."""


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "codegen",
        help="write the C tables of the explicit law (firmware_c/generated[/<road>])",
        description=DESCRIPTION,
    )
    add_law_option(p)
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="output directory (default: the road's, firmware_c/generated for the dry road and "
        "firmware_c/generated/<road> for the others)",
    )
    p.add_argument(
        "--search",
        choices=codegen.SEARCH_MODES,
        default=codegen.DEFAULT_SEARCH,
        help="how a partition's regions are searched: 'tree' (default) gives a search tree to every "
        "partition whose sequential search would test more than --tree-rows half-planes; "
        "'sequential' tests the regions one after the other everywhere (the smallest tables)",
    )
    p.add_argument(
        "--tree-rows",
        type=int,
        default=codegen.TREE_ROWS,
        metavar="N",
        help=f"with --search tree: the most half-planes (tree tests included) one search may test; "
        f"a larger partition gets a tree, split until each leaf is within N "
        f"(default {codegen.TREE_ROWS}; 0: split as far as the faces allow)",
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="write nothing; exit with status 1 if the files in --out are not up to date",
    )
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the summary to FILE (JSON)")
    p.set_defaults(func=run)


def request_deadband(road: Road) -> float:
    """The hydraulic unit's request deadband (bar) the shared constants header holds: ecu/controller.yaml's,
    which ``road``'s controller settings must repeat (one C header serves every road's library)."""
    p_deadband_bar = settings.load(ControllerConfig, CONTROLLER_CONFIG).brakes.p_deadband_bar
    theirs = settings.load(ControllerConfig, road.controller_path).brakes.p_deadband_bar
    if theirs != p_deadband_bar:
        raise UsageError(
            f"{codegen.display(road.controller_path)}: brakes.p_deadband_bar is {theirs} bar, "
            f"{codegen.display(CONTROLLER_CONFIG)} {p_deadband_bar} bar: the deadband is the hydraulic "
            "unit's, the same for every road"
        )
    return p_deadband_bar


def run(args: argparse.Namespace) -> int:
    """Generate (or check) the files; print the summary with the worst-case operation count."""
    if args.tree_rows < 0:
        raise UsageError(f"--tree-rows must be >= 0, got {args.tree_rows}")
    road, law_path = selected_road(args)
    out = args.out if args.out is not None else road.generated_dir
    p_deadband_bar = request_deadband(road)
    try:
        gen = codegen.generate_file(law_path, search=args.search, tree_rows=args.tree_rows)
    except artifact.LawError as exc:
        raise UsageError(str(exc)) from None
    if args.check:
        stale = gen.stale(out)
        if codegen.consts_stale(p_deadband_bar, codegen.CONSTS_HEADER):
            stale.append(codegen.display(codegen.CONSTS_HEADER))
        if stale:
            print(
                f"{codegen.display(out)}: {', '.join(stale)} out of date for law {gen.law_hash}: "
                "run brakehil codegen",
                file=sys.stderr,
            )
            return 1
    else:
        gen.write(out)
        codegen.write_consts(p_deadband_bar, codegen.CONSTS_HEADER)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(gen.to_json(), indent=2, sort_keys=True) + "\n")
    st, o = gen.stats, gen.ops
    print(
        f"law {gen.law_hash}: {st.partitions} partitions, {st.regions} regions, "
        f"{st.faces} half-planes, {st.laws} laws, {st.table_bytes} table bytes (search {gen.search}); "
        f"worst case {o.depth_max} nodes + {o.rows_worst} half-planes ({o.flops_worst} arithmetic ops)"
    )
    return 0
