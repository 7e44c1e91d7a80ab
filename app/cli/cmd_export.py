"""armcap export — a trial's or a study's data as CSV, C3D, OpenSim TRC/MOT or DLTdv8 files."""
from __future__ import annotations

import sys
from pathlib import Path

from app.core.errors import ArmcapError


def register(sub) -> None:
    p = sub.add_parser(
        "export", help="export 2-D, 3-D and angle data (csv, c3d, trc, dltdv)",
        description="csv: armcap CSVs (2-D per camera, 3-D, angles, ranges; units and convention in the "
        "header); c3d: markers 1..7 with gaps as invalid samples and gap-filled samples listed in ARMCAP:FILLED; "
        "trc: OpenSim markers (.trc) and angles (.mot); dltdv: DLTdv8 xypts/xyzpts/xyzres/offsets CSVs and "
        "DLT coefficients. For a study every trial goes to OUT/<subject>/<task>/<trial>/ (in parallel) and, "
        "with csv, the study tables to OUT/tables/.")
    p.add_argument("path", metavar="PROJECT|DIR", help="study folder / study.json, or a processed trial folder")
    p.add_argument("--format", required=True, help="c3d, trc, csv or dltdv (several: comma-separated)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--trial", default=None, help="only this trial of a study (id SUBJECT/TASK/TRIAL)")
    p.add_argument("--angles", choices=["raw", "corrected", "both"], default="both",
                   help="study tables (csv): without and/or with the initial deviation")
    p.add_argument("--jobs", type=int, default=None, help="parallel trial jobs (default: all cores)")
    p.add_argument("--force", action="store_true", help="replace existing files")
    p.set_defaults(func=run)


def _progress(done, total, r):
    """One line per trial: done ones on stdout, a refusal or error once, on stderr."""
    ident = r.item["id"] if isinstance(r.item, dict) else r.item
    if r.error:
        print(f"armcap export: [{done}/{total}] {ident}: {r.error}", file=sys.stderr, flush=True)
    else:
        print(f"[{done}/{total}] {ident}: {'cancelled' if r.cancelled else f'{len(r.value)} files'}", flush=True)


def run(args) -> int:
    from app.cli.cmd_report import parse_formats
    from app.core.formats.export import FORMATS, export_trial, export_trial_job
    from app.core.formats.trial_folder import open_input
    from app.core.study.batch import run_batch, summary_line
    fmts = parse_formats(args.format, FORMATS)
    out = Path(args.out)
    from app.core.files.place import check_output_place
    check_output_place(out)                 # a writable folder, before any trial is read or drawn
    kind, data = open_input(args.path)
    if kind == "trial":
        if args.trial and args.trial != data.id:
            raise ArmcapError(f"{args.path} is the trial {data.id}, not {args.trial}")
        written = export_trial(data, out, fmts, overwrite=args.force)
        print(f"trial {data.id}: {len(written)} files written to {out}")
        return 0
    study = data
    refs = [study.ref(args.trial)] if args.trial else study.trials
    jobs = [{"id": r.id, "path": str(r.path),
             "outdir": str(out if args.trial else out / r.subject / r.task / r.trial),
             "formats": fmts, "overwrite": args.force} for r in refs]
    results = run_batch(export_trial_job, jobs, workers=args.jobs, progress=_progress)
    print(summary_line(results))
    failed = [r for r in results if r.error]
    done = {r.item["id"] for r in results if not r.error and not r.cancelled}   # a failed trial is left out
    if "csv" in fmts and not args.trial and done:
        from app.core.formats.trial_folder import read_trial
        from app.core.report.report import build_study_report
        rep = build_study_report(study, {t.id: read_trial(t.path) for t in refs if t.id in done},
                                 angles=args.angles, examples=False)
        from app.core.files.transaction import write_outputs  # the tables folder: one transaction
        paths, _ = write_outputs(out / "tables", args.force, lambda d: (
            [t.write_csv(d / f"{t.key}.csv", overwrite=True) for t in rep.tables], False))
        print(f"study tables: {len(paths)} CSV files in {out / 'tables'}")
    if failed and len(failed) == len(results):
        return 2                            # nothing exported: as a refused single trial
    return 1 if failed else 0               # some trials exported, some not
