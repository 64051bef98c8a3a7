"""A flag that stops route work whose asker is gone (an HTTP client that hung up).

The compiled searches read ``flag[0]`` every few thousand expansions, the Python loops between
starts and re-plans call ``check``; whoever asked sets it from another thread.
"""

from __future__ import annotations

import numpy as np

from app.domain.errors import Cancelled


class CancelFlag:
    """Set once, from any thread; work that sees it raises ``Cancelled``."""

    def __init__(self) -> None:
        self.flag = np.zeros(1, dtype=np.uint8)

    def set(self) -> None:
        self.flag[0] = 1

    @property
    def is_set(self) -> bool:
        return bool(self.flag[0])

    def check(self) -> None:
        if self.flag[0]:
            raise Cancelled("the route work was cancelled")
