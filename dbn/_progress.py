"""A small dependency-free progress bar for long loops (EM iterations, E-step chunks)."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Prints ``desc [####....] i/n  extra`` on one stderr line, updated in place.

    Parameters
    ----------
    total : int
    desc : str
    enabled : bool
        False makes every call a no-op (``progress=False`` / ``--quiet``).
    """

    def __init__(self, total: int, desc: str = "", enabled: bool = True, stream=None):
        self.total, self.desc, self.enabled = max(int(total), 1), desc, bool(enabled)
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self.count = 0

    def update(self, n: int = 1, info: str = "") -> None:
        self.count += n
        if not self.enabled:
            return
        done = min(self.count / self.total, 1.0)
        bar = "#" * int(24 * done) + "." * (24 - int(24 * done))
        elapsed = time.perf_counter() - self.start
        self.stream.write(
            f"\r{self.desc} [{bar}] {self.count}/{self.total} {elapsed:5.1f}s {info}".rstrip()
            + "   "
        )
        self.stream.flush()

    def close(self, info: str = "") -> None:
        if self.enabled:
            if info:
                self.stream.write(f"\r{self.desc}: {info}" + " " * 30)
            self.stream.write("\n")
            self.stream.flush()
            self.enabled = False

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
