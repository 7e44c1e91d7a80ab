"""armcap report — trial and study reports (PDF, HTML, figures, table CSVs)."""
from __future__ import annotations

import sys
from pathlib import Path

from app.core.errors import ArmcapError

REPORT_FORMATS = ("pdf", "html", "svg", "png")


def register(sub) -> None:
    p = sub.add_parser(
        "report", help="reports of a processed trial or a whole study",
        description="Writes a report (tables, stick diagrams, angle-time graphs, calibration and sync "
        "summaries, settings) as PDF and/or self-contained HTML, the figures as SVG/PNG and every table as "
        "CSV. PATH is a processed trial folder (trial.json) or a study folder (study.json); for a study "
        "the study report is written to OUT and each trial's report to OUT/trials/<subject>/<task>/<trial>/, "
        "the trials in parallel.")
    p.add_argument("path", metavar="STUDY|TRIAL", help="study folder / study.json, or a processed trial folder")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--trial", default=None, help="only this trial of a study (id SUBJECT/TASK/TRIAL)")
    p.add_argument("--format", default="pdf,html",
                   help="comma-separated: pdf, html, svg, png (svg/png: the figures as files); default pdf,html")
    p.add_argument("--angles", choices=["raw", "corrected", "both"], default="both",
                   help="study tables without (4.1) and/or with (4.2) the initial deviation; default both")
    p.add_argument("--no-trials", action="store_true", help="study: only the study report, no per-trial reports")
    p.add_argument("--jobs", type=int, default=None, help="parallel trial jobs (default: all cores)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    p.set_defaults(func=run)


def parse_formats(text: str, allowed) -> list[str]:
    fmts = [f.strip().lower() for f in (text or "").split(",") if f.strip()]
    bad = [f for f in fmts if f not in allowed]
    if bad or not fmts:
        raise ArmcapError(f"--format {text!r}: choose from {', '.join(allowed)} (comma-separated)")
    return list(dict.fromkeys(fmts))


def _progress(done, total, r):
    """One line per trial: done ones on stdout, an error once, on stderr."""
    ident = r.item["id"] if isinstance(r.item, dict) else r.item
    if r.error:
        print(f"armcap report: [{done}/{total}] {ident}: {r.error}", file=sys.stderr, flush=True)
        return
    print(f"[{done}/{total}] {ident}: {'cancelled' if r.cancelled else f'{len(r.value)} files'}", flush=True)


def _study_and_trials(study, out: Path, fmts, args):
    """The trial reports on a process pool (``--jobs``, default every core) and,
    meanwhile, the study report made in this process; it is written into OUT
    when the trial reports are done (its folder transaction then carries them
    in).  The trials whose figures the study report shows are queued first, and
    the study report, once built, waits for their reports before it draws: it
    takes their figures from the figure cache instead of drawing them again."""
    import concurrent.futures as cf
    import threading

    from app.core.report.document import write_report_files
    from app.core.report.study_report import (
        example_trial_ids,
        make_study_report,
        trial_report_links,
    )
    from app.core.report.trial_report import trial_report_job
    from app.core.study.batch import default_workers, mp_context, run_batch
    first = set(example_trial_ids(study))
    refs = sorted(study.trials, key=lambda r: r.id not in first)
    jobs = [{"id": r.id, "path": str(r.path), "outdir": str(out / "trials" / r.subject / r.task / r.trial),
             "formats": fmts, "overwrite": args.force} for r in refs]
    results: list = []
    stop = threading.Event()
    examples_done = threading.Event()       # every example trial's report written (or failed, or cancelled)
    waiting = set(first)

    def progress(done, total, r):
        _progress(done, total, r)
        waiting.discard(r.item["id"])
        if not waiting:
            examples_done.set()

    def batch_run():
        try:
            results.extend(run_batch(trial_report_job, jobs, executor=pool, progress=progress,
                                     should_stop=stop.is_set))
        finally:
            examples_done.set()
    if not waiting:
        examples_done.set()
    with cf.ProcessPoolExecutor(max_workers=max(1, min(args.jobs or default_workers(), len(jobs))),
                                mp_context=mp_context()) as pool:
        batch = threading.Thread(target=batch_run, daemon=True)
        batch.start()
        try:
            files = make_study_report(study, out, fmts, angles=args.angles,
                                      trial_links=trial_report_links(study, fmts),
                                      before_drawing=examples_done.wait)
        except KeyboardInterrupt:
            stop.set()                      # the trials not started yet are not started
            raise
        finally:
            batch.join()
    order = {r.id: k for k, r in enumerate(study.trials)}
    results.sort(key=lambda r: order.get(r.item["id"], len(order)))
    return write_report_files(out, files, args.force), results


def run(args) -> int:
    from app.core.formats.trial_folder import open_input
    from app.core.report.figure_cache import limit_bytes
    from app.core.report.study_report import write_study_report
    from app.core.report.trial_report import build_trial_report, trial_report_job
    from app.core.study.batch import summary_line
    fmts = parse_formats(args.format, REPORT_FORMATS)
    limit_bytes()                           # a bad ARMCAP_FIGURE_CACHE_MB is said once, before any work
    out = Path(args.out)
    from app.core.files.place import check_output_place
    check_output_place(out)                 # a writable folder, before any trial is read or drawn
    kind, data = open_input(args.path)
    if kind == "trial":
        if args.trial and args.trial != data.id:
            raise ArmcapError(f"{args.path} is the trial {data.id}, not {args.trial}")
        written = build_trial_report(data).write(out, fmts, overwrite=args.force)
        print(f"trial {data.id}: {len(written)} files written to {out}")
        return 0
    study = data
    for tid in study.unprocessed:
        print(f"armcap report: {tid}: not processed yet, left out (armcap study process)", file=sys.stderr)
    if args.trial:
        ref = study.ref(args.trial)
        written = trial_report_job({"path": str(ref.path), "outdir": str(out), "formats": fmts,
                                    "overwrite": args.force})
        print(f"trial {ref.id}: {len(written)} files written to {out}")
        return 0
    if not args.force:                      # an earlier report: refused once, before any trial is drawn
        from app.core.formats.export import check_targets
        check_targets([out / f"study_report.{f}" for f in ("pdf", "html") if f in fmts], False)
    if args.no_trials:
        written = write_study_report(study, out, fmts, angles=args.angles, overwrite=args.force)
        print(f"study {study.name}: {len(written)} files written to {out}", flush=True)
        return 0
    written, results = _study_and_trials(study, out, fmts, args)
    print(f"study {study.name}: {len(written)} files written to {out}", flush=True)
    print(summary_line(results))
    return 1 if any(r.error for r in results) else 0
