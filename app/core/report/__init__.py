"""Study and trial reports: one document model written as HTML and PDF.

* :mod:`.report_table` — the table object (display layout for HTML / PDF,
  long-form data for CSV, flagged cells) and the shared cell formatting;
* :mod:`.tables`, :mod:`.tables_ranges` — the study's tables (SPEC §7, the
  thesis's tables) built from the processed trials;
* :mod:`.trial_sections`, :mod:`.settings_rows` — a trial report's sections;
* :mod:`.figures` — stick diagrams, angle–time graphs (matplotlib, no pyplot);
* :mod:`.document` — the report document model and its files,
  :mod:`.html_writer` and :mod:`.pdf_layout` its HTML and PDF forms,
  :mod:`.made_stamp` the time of making stamped into them at every write;
* :mod:`.trial_report`, :mod:`.study_report` — the trial and the study report;
* :mod:`.figure_cache` — drawn figures, PDF pages and whole reports kept by
  the SHA-256 of what they are made of (size-limited, oldest out).

In: processed trial and study folders (:mod:`app.core.formats.trial_folder`).
Out: report.html / report.pdf, figures (PNG / SVG / PDF) and tables (CSV).
No Qt.
"""
