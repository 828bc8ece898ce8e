"""The exceptions of ``rpgc``: every error the library reports carries its diagnostic code.

``RpgcError`` is the base class; ``SpecError`` is a spec that does not check (it holds every
diagnostic); ``ArgumentError`` is a bad argument of a Python call (also a ``ValueError``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

from ._native import ARGUMENT_CODE

__all__ = ["Diagnostic", "RpgcError", "SpecError", "ArgumentError"]

#: The code of a bad argument of a Python call, ``rpgc::python::argument``: the library's
#: own constant, so the text lives in one place.
ARGUMENT: str = ARGUMENT_CODE


@dataclass(frozen=True)
class Diagnostic:
    """One problem of a spec, as ``rpgc check --format json`` reports it.

    ``line`` and ``column`` (1-based) are those of the primary label, ``None`` for a problem
    of the file as a whole. ``labels`` holds every label (``start``/``end`` byte offsets,
    ``line``, ``column``, ``text``); :meth:`to_dict` gives the CLI's JSON object back.
    """

    code: str
    severity: str
    message: str
    line: Optional[int]
    column: Optional[int]
    help: Optional[str]
    labels: List[Dict[str, Any]] = field(default_factory=list)

    @property
    def is_error(self) -> bool:
        """Whether this is an error (not a warning)."""
        return self.severity == "error"

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "Diagnostic":
        """The diagnostic of one entry of the CLI's ``diagnostics`` list."""
        labels = list(d.get("labels") or [])
        first = labels[0] if labels else {}
        return cls(
            code=d["code"],
            severity=d["level"],
            message=d["message"],
            line=first.get("line"),
            column=first.get("column"),
            help=d.get("help"),
            labels=labels,
        )

    def to_dict(self) -> Dict[str, Any]:
        """The CLI's JSON object of this diagnostic."""
        return {
            "code": self.code,
            "level": self.severity,
            "message": self.message,
            "labels": list(self.labels),
            "help": self.help,
        }

    def __str__(self) -> str:
        where = f"{self.line}:{self.column}: " if self.line is not None else ""
        return f"{where}{self.severity}[{self.code}]: {self.message}"


class RpgcError(Exception):
    """An error reported by rpgc.

    Attributes:
        message: what is wrong (names the file and field where there is one).
        code: the diagnostic code, e.g. ``rpgc::train::config`` or ``rpgc::unknown_agent``.
        help: how to fix it, when rpgc knows.
    """

    def __init__(
        self,
        message: str,
        code: Optional[str] = None,
        help: Optional[str] = None,
        diagnostics_json: Optional[str] = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.code = code
        self.help = help

    def __str__(self) -> str:
        text = self.message
        if self.code:
            text = f"{text} [{self.code}]"
        if self.help:
            text = f"{text}\nhelp: {self.help}"
        return text


class SpecError(RpgcError):
    """A spec with errors: ``code`` is the first error's; ``diagnostics`` lists them all
    (warnings too), and ``file`` names the spec."""

    def __init__(
        self,
        message: str,
        code: Optional[str] = None,
        help: Optional[str] = None,
        diagnostics_json: Optional[str] = None,
    ) -> None:
        super().__init__(message, code, help)
        entry = json.loads(diagnostics_json) if diagnostics_json else {}
        self.file: Optional[str] = entry.get("file")
        self.diagnostics: List[Diagnostic] = [
            Diagnostic.from_dict(d) for d in entry.get("diagnostics", [])
        ]

    @property
    def codes(self) -> List[str]:
        """The code of every diagnostic, in order."""
        return [d.code for d in self.diagnostics]


class ArgumentError(RpgcError, ValueError):
    """A bad argument of a Python call (a wrong shape, an out-of-range value)."""
