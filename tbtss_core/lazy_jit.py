"""A numba kernel compiled on its first call, so that importing its module does not import numba.

For kernels that only Python code calls (a compiled kernel calling another needs the real
dispatcher at its own compile time): the spec modules that hold them are imported to validate a
spec, which must stay fast and numba-free (``tbtss validate``, ``tbtss examples``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any


def njit_on_first_call(**options: Any) -> Callable[[Callable], Callable]:
    """Like ``numba.njit(**options)``, but numba is imported and the dispatcher made on the first call.

    ``cache=True`` works as with ``numba.njit``: the cache is keyed by the kernel's own source.
    The compiled dispatcher is the wrapper's ``dispatcher`` attribute once it exists.
    """
    def decorate(function: Callable) -> Callable:
        @functools.wraps(function)
        def call(*args):
            dispatcher = call.dispatcher
            if dispatcher is None:
                import numba

                dispatcher = call.dispatcher = numba.njit(**options)(function)
            return dispatcher(*args)

        call.dispatcher = None
        return call

    return decorate
