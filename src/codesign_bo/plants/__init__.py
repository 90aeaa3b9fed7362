"""Plants behind the :mod:`codesign_bo.nested.protocols` seam: the BAT case study (:mod:`.bat`)
and a toy plant with closed-form answers (:mod:`.toy`)."""
