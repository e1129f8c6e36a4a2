"""Progress of long work, on stderr: a live bar on a terminal, plain lines otherwise.

On a terminal `progress` returns a tqdm bar.  When stderr is a file or a pipe
(a log, CI, ``2> log``) a bar's carriage-return redraws turn into thousands of
lines, so it returns a `LineProgress` instead: one line per completed step
(``explore winslow: 3/40 tests, 12 s | …``), and the detail text given by
`set_postfix_str` is only remembered for the next line.  Both take the same
calls (``update``, ``set_postfix_str``, ``close``, ``with``), so a study writes
one code path:

    bar = progress(total=n, desc="infer a", unit="test", enabled=show)
    ...
    bar.set_postfix_str(f"best {fit:.4f}")    # detail for the next line
    bar.update(1)                            # a step is done
    bar.close()
"""
from __future__ import annotations

import sys
import time


class LineProgress:
    """One plain line per `update`, for streams that are not terminals."""

    def __init__(self, total: int | None, desc: str, unit: str = "step", initial: int = 0,
                 file=None):
        self.total, self.desc, self.unit = total, desc, unit
        self.n = int(initial)
        self.file = file
        self.postfix = ""
        self._t0 = time.perf_counter()

    def set_postfix_str(self, text: str = "", refresh: bool = True) -> None:  # noqa: ARG002
        """Remember detail text for the next line (a non-terminal is not redrawn)."""
        self.postfix = str(text)

    def update(self, n: int = 1) -> None:
        """``n`` more steps done: print one line."""
        if n <= 0:
            return
        self.n += int(n)
        of = f"/{self.total}" if self.total is not None else ""
        unit = self.unit if (self.total or self.n) == 1 else self.unit + "s"
        line = f"{self.desc}: {self.n}{of} {unit}, {time.perf_counter() - self._t0:.0f} s"
        if self.postfix:
            line += f" | {self.postfix}"
        print(line, file=self.file or sys.stderr, flush=True)

    def write(self, text: str) -> None:
        print(text, file=self.file or sys.stderr, flush=True)

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Silent(LineProgress):
    def update(self, n: int = 1) -> None:
        self.n += int(n)

    def write(self, text: str) -> None:
        pass


def progress(total: int | None, desc: str, unit: str = "step", initial: int = 0,
             enabled: bool = True, file=None):
    """A progress reporter on ``file`` (default stderr): a tqdm bar on a terminal,
    a `LineProgress` elsewhere, a silent one when not ``enabled``."""
    stream = file or sys.stderr
    if not enabled:
        return _Silent(total, desc, unit, initial, stream)
    isatty = getattr(stream, "isatty", None)
    if isatty is not None and isatty():
        from tqdm import tqdm

        return tqdm(total=total, initial=initial, desc=desc, unit=unit, file=stream,
                    dynamic_ncols=True)
    return LineProgress(total, desc, unit, initial, stream)
