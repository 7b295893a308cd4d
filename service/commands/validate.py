"""``tbtss validate SPEC``: every problem with its field path; exit 1 if any; nothing written; no numba."""

from __future__ import annotations

import sys

from service.commands import EXIT_FAILED


def add_commands(subparsers) -> None:
    parser = subparsers.add_parser("validate", help="check a spec file (JSON or YAML)")
    parser.add_argument("spec", metavar="SPEC", help="a spec file, or the name of a bundled example")
    parser.set_defaults(handler=validate)


def validate(args) -> int:
    # the spec's rules and the responses resolved on the track alone: no vehicle, no compiled kernels,
    # no numba (well under 2 s; tests/test_pipeline_cli.py); `tbtss run` builds the whole model
    from service.commands.run import load_spec_argument
    from workers import response_names
    from workers.study_spec import SpecError

    try:
        spec = load_spec_argument(args.spec)
        problems = response_names.problems(spec)
    except SpecError as error:
        problems = error.problems
    if problems:
        print(f"{args.spec}: {len(problems)} problem(s)", file=sys.stderr)
        for problem in problems:
            print(f"  {problem}", file=sys.stderr)
        return EXIT_FAILED
    print(f"{args.spec}: valid {spec.analysis} study ({spec.model} model), {simulations_text(spec)}, "
          f"{len(spec.responses)} response(s)")
    return 0


def simulations_text(spec) -> str:
    """Every simulation the study will run, and where they come from (a verification's Monte Carlo
    samples run besides its points)."""
    n = spec.n_simulations
    total = f"{n} simulation{'s' if n != 1 else ''}"
    if spec.analysis == "verification":
        return f"{total} ({spec.n_points} PDEM point(s) + {spec.mcs.n_samples} Monte Carlo sample(s))"
    if spec.analysis == "mcs":
        return f"{total} (Monte Carlo samples)"
    if spec.analysis == "pdem":
        return f"{total} (PDEM points)"
    if spec.analysis == "sensitivity":
        settings = spec.sensitivity_settings()
        return f"{total} ({len(settings.factors)} factor(s) × {settings.n_levels} levels)"
    return total
