"""Progress bars with ETA that stay quiet off a terminal or when CI is set."""

from __future__ import annotations

import os
import sys

from tqdm import tqdm


def quiet() -> bool:
    return bool(os.environ.get("CI")) or not sys.stderr.isatty()


def bar(total: int, desc: str, unit: str = "hour") -> tqdm:
    return tqdm(total=total, desc=desc, unit=unit, disable=quiet(), dynamic_ncols=True,
                smoothing=0.1, leave=True)
