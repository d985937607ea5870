"""Reference data stored with the package (gpmtree/analysis/data/*.npz), read once per file."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

import numpy as np


@lru_cache(maxsize=None)
def stored_arrays(filename: str) -> dict[str, np.ndarray]:
    """Every array of the stored file ``filename``, read-only (callers copy the dict, not the
    arrays)."""
    ref = resources.files("gpmtree.analysis") / "data" / filename
    with resources.as_file(ref) as path, np.load(path) as z:
        out = {k: np.array(z[k]) for k in z.files}
    for v in out.values():
        v.setflags(write=False)
    return out
