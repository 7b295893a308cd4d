"""``tbtss report STUDY --out DIR``: the plots (PNG) and a summary (Markdown + JSON) of a stored study."""

from __future__ import annotations

from service.commands import EXIT_NOT_FOUND, CommandError, add_store_option, default_store
from workers.location import store_location


def add_commands(subparsers) -> None:
    report = subparsers.add_parser("report", help="write the plots and a summary (Markdown + JSON) of a stored study")
    report.add_argument("study", metavar="STUDY", help="a study id of the store, or the path of a study's .zarr folder")
    add_store_option(report)
    report.add_argument("--out", metavar="DIR", required=True, help="folder to write into (created if needed)")
    report.set_defaults(handler=report_command)


def report_command(args) -> int:
    from service.report import write_report
    from workers import store

    store_dir, study_id = args.store or default_store(), args.study
    given = store_location(args.study)          # a study folder, or a study's URL (s3://bucket/prefix/<id>.zarr)
    if given.suffix == ".zarr" and (given / "zarr.json").is_file():
        store_dir, study_id = str(given.resolve().parent), given.name[: -len(".zarr")]
    try:
        report = write_report(store_dir, study_id, args.out)
    except store.StudyNotFound as error:
        raise CommandError(str(error), EXIT_NOT_FOUND) from None
    print(f"{len(report.plots)} plots, {report.summary_markdown.name} and {report.summary_json.name} in {report.out_dir}")
    return 0
