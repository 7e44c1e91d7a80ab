"""Study and trial reports: tables (:mod:`.tables`, which re-exports the table
object of :mod:`.report_table` and the range tables of :mod:`.tables_ranges`),
figures (:mod:`.figures`) and the HTML / PDF documents that hold them
(:mod:`.report`, with the PDF page layout in :mod:`.pdf_layout`).  No Qt."""
