"""The floor under every stage: files written whole or not at all.

* :mod:`.atomic` — one file written atomically (a temporary file in the same
  folder, then ``os.replace``);
* :mod:`.transaction` — an output folder (a trial, an export, a report)
  written as one transaction: the old folder or the new one, never a mixture;
* :mod:`.tables` — CSV in and out: comma or semicolon, a header row, ``#``
  comments; every fault an :class:`~app.core.errors.InputFileError` that names
  the file, row and column;
* :mod:`.jsonio` — armcap's JSON files read with messages that name the file
  and the fault.

In: paths and rows of text or numbers.  Out: files on disk, or lists of rows.
Imports nothing of the engine but :mod:`app.core.errors`.
"""
