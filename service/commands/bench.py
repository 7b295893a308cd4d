"""``tbtss bench [--json]``: the core's, the probability layer's and the pipeline's benchmark cases."""

from __future__ import annotations

import json


def add_commands(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="run the benchmark cases and print their figures")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout, a key per case")
    parser.add_argument("--repeats", type=int, default=3, help="runs per case (the median is reported)")
    parser.add_argument("cases", nargs="*", metavar="CASE", help="only these cases (default: all)")
    parser.set_defaults(handler=bench)


def bench(args) -> int:
    from service.commands import EXIT_NOT_FOUND, CommandError
    from workers.bench import available_cases, run_cases

    names = args.cases or list(available_cases())
    unknown = [n for n in names if n not in available_cases()]
    if unknown:
        raise CommandError(f"unknown case(s) {', '.join(unknown)}; cases: {', '.join(available_cases())}",
                           EXIT_NOT_FOUND)
    results = run_cases(names, repeats=args.repeats, progress=None if args.json else _announce)
    if args.json:
        print(json.dumps(results, indent=2, sort_keys=True))
        return 0
    for name, figures in results.items():
        shown = ", ".join(f"{k}={_short(v)}" for k, v in figures.items() if not isinstance(v, (list, dict)))
        print(f"{name:<22} {shown}")
    return 0


def _announce(name: str) -> None:
    import sys

    print(f"running {name} ...", file=sys.stderr, flush=True)


def _short(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)
