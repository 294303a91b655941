"""``eed info``: the parameter tables, with symbol, unit and source per field."""

from __future__ import annotations

import json

from eed.params import GaitParams, PlannerParams, RobotParams, TerminationParams, describe


def add_arguments(parser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args) -> int:
    groups = {cls.__name__: describe(cls()) for cls in (RobotParams, GaitParams, PlannerParams,
                                                         TerminationParams)}
    if args.json:
        print(json.dumps(groups, indent=2))
        return 0
    for group, rows in groups.items():
        print(f"\n{group}")
        for r in rows:
            print(f"  {r['name']:<22} {r['value']!s:<22} {r['unit']:<10} {r['symbol']:<16} {r['source']}")
    return 0
