"""A process-global hook installed by its first user and removed by its last (reference counted).

MuJoCo's callbacks and its warning handler are process-global: each simulator acquires the hook
when it opens and releases it when it closes, and only the first acquire and the last release
touch MuJoCo.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

__all__ = ["SharedInstall"]


class SharedInstall:
    """Reference count of the users of one process-global hook, under a lock."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._users = 0

    @property
    def users(self) -> int:
        """Number of users holding the hook."""
        return self._users

    def acquire(self, install: Callable[[], None], join: Callable[[], None] | None = None) -> None:
        """Count one more user: ``install()`` for the first, ``join()`` (if given) for any later one.

        An exception from either leaves the count unchanged.
        """
        with self._lock:
            if self._users == 0:
                install()
            elif join is not None:
                join()
            self._users += 1

    def release(self, uninstall: Callable[[], None]) -> None:
        """Count one user less: ``uninstall()`` for the last (a release without users does nothing)."""
        with self._lock:
            if self._users == 0:
                return
            self._users -= 1
            if self._users == 0:
                uninstall()
