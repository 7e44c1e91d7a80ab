"""Study and trial reports: tables (:mod:`.tables`), figures (:mod:`.figures`)
and the HTML / PDF documents that hold them (:mod:`.report`).  No Qt."""
