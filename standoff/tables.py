"""Tables and progress bars for people at a terminal (CLI output only): tabulate and tqdm, with the project's
number formatting."""
from __future__ import annotations

import sys
from typing import Any, Sequence

from tabulate import tabulate
from tqdm import tqdm


def fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x, digits) for x in v) if v else "—"
    return str(v)


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """Rows of values (formatted by `fmt`) under their headers, in columns."""
    return tabulate([[fmt(c) for c in row] for row in rows], headers=list(headers), tablefmt="simple",
                    disable_numparse=True)


class Progress:
    """A progress bar on stderr (tqdm: rate and time left), only when stderr is a terminal; called as
    `progress(done, total)` by the runners."""

    def __init__(self, label: str, stream: Any = sys.stderr) -> None:
        self.label, self.stream = label, stream
        self.enabled = hasattr(stream, "isatty") and stream.isatty()
        self.bar: Any = None

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            self.bar = tqdm(total=total, desc=self.label, file=self.stream, leave=True, dynamic_ncols=True)
        self.bar.update(done - self.bar.n)
        if done >= total:
            self.bar.close()
            self.bar = None
