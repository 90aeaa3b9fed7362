"""The one-command reproduction of the paper's case study (``codesign-bo reproduce``).

:func:`reproduce` runs the nested co-design of the lab-scale BAT for each batch size
(:mod:`.study`), then re-simulates the initial and final designs, draws Figs. 6 to 10
(:mod:`.figures`), prices each run with the experiment cost model and writes ``summary.json``,
``table5.json`` and ``report.html`` (:mod:`.report`) into the output directory, next to the
SQLite store the runs live in.
"""

from __future__ import annotations

from .pipeline import reproduce
from .study import StudySettings, run_name

__all__ = ["StudySettings", "reproduce", "run_name"]
