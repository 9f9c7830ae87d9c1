"""Shared numba decorator so every kernel compiles the same way.

``NUMBA_DISABLE_JIT=1`` turns every kernel back into plain Python (used by the equivalence
tests to check that the compiled and interpreted versions agree).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])


def njit(fn: F) -> F:
    """Compile ``fn`` in nopython mode, cached on disk, releasing the GIL."""
    return numba.njit(cache=True, nogil=True)(fn)  # type: ignore[return-value]
