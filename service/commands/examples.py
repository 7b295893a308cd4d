"""``tbtss examples`` and ``tbtss example NAME``."""

from __future__ import annotations

import json

from service.commands import EXIT_NOT_FOUND, CommandError


def add_commands(subparsers) -> None:
    listing = subparsers.add_parser("examples", help="list the bundled example specs")
    listing.set_defaults(handler=list_examples)
    show = subparsers.add_parser("example", help="print a bundled example spec as JSON")
    show.add_argument("name", metavar="NAME")
    show.set_defaults(handler=show_example)


def list_examples(args) -> int:
    from workers.examples import example_descriptions

    descriptions = example_descriptions()
    width = max(map(len, descriptions), default=0)
    for name, line in descriptions.items():
        print(f"{name:<{width}}  {line}")
    return 0


def show_example(args) -> int:
    from workers.examples import example_data

    try:
        data = example_data(args.name)
    except KeyError as error:
        raise CommandError(error.args[0], EXIT_NOT_FOUND) from None
    print(json.dumps(data, indent=2))
    return 0
