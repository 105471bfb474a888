"""One-line reports of faults the code works around (a rebuilt cache, a
skipped checkpoint): a command's stderr then holds one line per fault, never
a traceback, and a notebook shows the line in its output."""
from __future__ import annotations

import sys


def describe(error: BaseException) -> str:
    """``<type>: <message>`` of ``error`` on one line (library messages may span several)."""
    text = " ".join(str(error).split())
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def warn(message: str) -> None:
    """Print ``riskpred: warning: <message>`` as one line on stderr."""
    print(f"riskpred: warning: {' '.join(message.split())}", file=sys.stderr)
