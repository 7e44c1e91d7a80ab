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
    p.add_argument("path", metavar="STUDY|TRIAL", help="study folder / study.json, or a processed trial folder")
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
    from app.core.formats.export import FORMATS, export_trial
    from app.core.formats.trial_folder import open_input, read_trial
    fmts = parse_formats(args.format, FORMATS)
    out = Path(args.out)
    from app.core.files.place import check_output_place
    check_output_place(out)                 # a writable folder, before any trial is read or drawn
    kind, data = open_input(args.path)
    kept: list[str] = []
    if kind == "trial" or args.trial:
        if kind == "trial" and args.trial and args.trial != data.id:
            raise ArmcapError(f"{args.path} is the trial {data.id}, not {args.trial}")
        trial = data if kind == "trial" else read_trial(data.ref(args.trial).path)
        written = export_trial(trial, out, fmts, overwrite=args.force, kept=kept)
        print(f"trial {trial.id}: {len(written)} files written to {out}")
        _say_kept(out, kept)
        return 0
    return _export_study(data, out, fmts, args)


def _export_study(study, out: Path, fmts, args) -> int:
    """Every trial to OUT/<subject>/<task>/<trial>/ and (csv) the study tables to OUT/tables/, all in
    one transaction: the export folder holds the earlier export or this one, never both; stopped
    (Ctrl-C) or with every trial failing it stays as it was."""
    from app.core.files.transaction import write_outputs
    from app.core.formats.export import export_into_job, format_of
    from app.core.formats.trial_folder import read_trial
    from app.core.study.batch import run_batch, summary_line
    from app.core.study.pool import quiet_pool
    for tid in study.unprocessed:
        print(f"armcap export: {tid}: not processed yet, left out (armcap study process)", file=sys.stderr)
    if not args.force:
        _refuse_earlier_export(out, fmts)       # once for the folder, before any trial is exported
    refs = study.trials
    state: dict = {}

    def write(stage: Path):
        jobs = [{"id": r.id, "path": str(r.path), "outdir": str(stage / r.subject / r.task / r.trial),
                 "formats": fmts, "stage": str(stage)} for r in refs]
        with quiet_pool(args.jobs, len(jobs)) if len(jobs) > 1 and (args.jobs or 2) > 1 else _no_pool() as ex:
            results = run_batch(export_into_job, jobs, executor=ex, workers=1 if ex is None else None,
                                progress=_progress)
        state["results"] = results
        written = [Path(p) for r in results if r.ok for p in r.value]
        done = {r.item["id"] for r in results if r.ok}
        if not done:
            return [], True                          # nothing exported: the folder stays as it was
        if "csv" in fmts:
            from app.core.report.study_report import build_study_report
            rep = build_study_report(study, {t.id: read_trial(t.path) for t in refs if t.id in done},
                                     angles=args.angles, examples=False)
            tables = [t.write_csv(stage / "tables" / f"{t.key}.csv", overwrite=True) for t in rep.tables]
            state["tables"] = len(tables)
            written += [Path(p) for p in tables]
        return written, False

    kept: list[str] = []
    _paths, cancelled = write_outputs(out, args.force, write, kept=kept,
                                      keep=lambda n: format_of(n) not in fmts or _of_failed(n, state))
    results = state.get("results", [])
    print(summary_line(results))
    failed = [r for r in results if r.error]
    if cancelled:
        print(f"nothing exported: {out} is left as it was", file=sys.stderr)
    else:
        if "tables" in state:
            print(f"study tables: {state['tables']} CSV files in {out / 'tables'}")
        for r in failed:
            print(f"armcap export: {r.item['id']}: not exported; an earlier export of it in {out} is kept",
                  file=sys.stderr)
        _say_kept(out, kept)
    if failed and len(failed) == len(results):
        return 2                            # nothing exported: as a refused single trial
    return 1 if failed else 0               # some trials exported, some not


def _refuse_earlier_export(out: Path, fmts) -> None:
    """Without --force, a folder already holding an export in a format asked for is refused in one
    line (its other formats are kept by an export, so they do not count)."""
    from app.core.formats.export import format_of
    if not out.is_dir():
        return
    hits = sorted(p.relative_to(out).as_posix() for p in out.rglob("*")
                  if p.is_file() and format_of(p.relative_to(out).as_posix()) in fmts)
    if hits:
        raise ArmcapError(f"{out / hits[0]} already exists; add --force to replace the earlier export in {out} "
                          f"({len(hits)} {', '.join(fmts)} file(s); nothing was written)")


def _of_failed(name: str, state: dict) -> bool:
    """A file of a trial that failed this time (its earlier export is kept, and said so): the
    export's folders are OUT/<subject>/<task>/<trial>/, the trial's id."""
    return any(name.startswith(f"{r.item['id']}/") for r in state.get("results", []) if r.error)


def _no_pool():
    import contextlib
    return contextlib.nullcontext(None)


def _say_kept(out: Path, kept: list[str]) -> None:
    """Name the earlier export's files kept beside this one (formats not asked for this time)."""
    if not kept:
        return
    from app.core.formats.export import format_of
    by = {}
    for n in kept:
        by.setdefault(format_of(n) or "other", []).append(n)
    parts = ", ".join(f"{len(v)} {k}" for k, v in sorted(by.items()))
    print(f"kept in {out} from the earlier export (formats not asked for this time): {parts} file(s)")
