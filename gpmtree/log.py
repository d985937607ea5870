"""Rank-aware logging: rank 0 speaks at INFO, other ranks only warn; every line names its rank."""

from __future__ import annotations

import logging
import sys


def setup_logging(rank: int, size: int, verbose: bool = False) -> logging.Logger:
    logger = logging.getLogger("gpmtree")
    logger.handlers.clear()
    handler = logging.StreamHandler(sys.stderr)
    tag = f"[rank {rank}/{size}] " if size > 1 else ""
    handler.setFormatter(logging.Formatter(f"%(levelname)s {tag}%(message)s"))
    logger.addHandler(handler)
    level = logging.DEBUG if verbose else logging.INFO
    logger.setLevel(level if rank == 0 else logging.WARNING)
    logger.propagate = False
    return logger


def get_logger() -> logging.Logger:
    return logging.getLogger("gpmtree")
