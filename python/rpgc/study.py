"""Studies from Python (``rpgc study run | status | report``): a study file (``studies/NAME.ron``)
plans many training runs at a budget, runs them, and evaluates them into a report.

Each run is a ``python -m rpgc train …`` process of this interpreter, the same command line as
``rpgc train``, so its run dir is the one the ``rpgc`` binary makes.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Dict, Optional, Union

from . import _native

__all__ = ["run", "status", "report"]

PathLike = Union[str, "os.PathLike[str]"]


def _out(out: Optional[PathLike]) -> Optional[str]:
    return None if out is None else os.fspath(out)


def run(
    path: PathLike,
    budget: str = "smoke",
    jobs: Optional[int] = None,
    out: Optional[PathLike] = None,
    retrain_stale: bool = False,
) -> str:
    """Run every run of the study not yet done (resuming interrupted ones), then write its
    report; returns the report's path.

    Args:
        path: the study file.
        budget: ``"smoke"``, ``"small"``, ``"paper"`` or any budget the file names.
        jobs: runs at once (default one per core).
        out: output folder (default ``runs/studies/NAME/BUDGET``).
        retrain_stale: retrain runs whose run dirs hold other runs than the study file asks
            for (``--retrain-stale``), instead of refusing them.

    Raises:
        KeyboardInterrupt: Ctrl-C killed the runs in progress; running the study again
            resumes each from its last checkpoint.
        RpgcError: a bad study file, or a run that failed (``code`` ``rpgc::study::run``,
            the message names its log).
    """
    return _native.study_run(os.fspath(path), budget, _out(out), jobs, bool(retrain_stale), sys.executable)


def status(path: PathLike, budget: str = "smoke", out: Optional[PathLike] = None) -> Dict[str, Any]:
    """Where the study stands: ``{"runs": [{"id", "wave", "state", "dir"}], "report",
    "text"}``, ``state`` being ``"done"``, ``"partial"`` (will resume) or ``"not_started"``,
    ``report`` the report's path once written (else ``None``) and ``text`` the table
    ``rpgc study status`` prints."""
    st = _native.study_status(os.fspath(path), budget, _out(out))
    runs = [{"id": r.id, "wave": r.wave, "state": r.state, "dir": os.fspath(r.dir)} for r in st.runs]
    report = None if st.report is None else os.fspath(st.report)
    return {"runs": runs, "report": report, "text": st.text}


def report(
    path: PathLike, budget: str = "smoke", out: Optional[PathLike] = None, partial: bool = False
) -> str:
    """Evaluate a finished study and write its report (``report.md``, CSVs, figures);
    returns the report's path. With ``partial=True``, the study so far (``rpgc study report
    --partial``): every run started, the unfinished ones read at their latest checkpoint, and
    the report says so."""
    return _native.study_report(os.fspath(path), budget, _out(out), bool(partial))
