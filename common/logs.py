"""Logging setup and the rejection counter for untrusted input."""
from __future__ import annotations

import collections
import logging
import sys


def setup_logging(level: str = "INFO", name: str = "") -> None:
    fmt = f"%(asctime)s %(levelname).1s {name + ' ' if name else ''}%(name)s: %(message)s"
    logging.basicConfig(level=getattr(logging, level.upper(), logging.INFO), format=fmt,
                        datefmt="%H:%M:%S", stream=sys.stderr, force=True)


class Rejections:
    """Counts rejected input by reason; logs the first of each reason, then every 1000th."""

    def __init__(self, log: logging.Logger, what: str):
        self.log, self.what = log, what
        self.counts: collections.Counter = collections.Counter()
        self.total = 0  # a plain int, safe to read from another thread

    def __call__(self, reason: str, detail: str = "", peer: str = "") -> None:
        self.counts[reason] += 1
        self.total += 1
        n = self.counts[reason]
        if n == 1 or n % 1000 == 0:
            src = f" from {peer}" if peer else ""
            self.log.warning("rejected %s%s: %s %s (%d so far with this reason)", self.what, src, reason, detail, n)


def add_log_level(parser) -> None:
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                        help="logging verbosity (default: INFO)")
