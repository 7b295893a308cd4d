"""The decorator of the compiled pieces of a time step.

The kernels pass typed bundles (named tuples of 10–25 arrays) from piece to piece. With numba's
reference counting every call of a piece paid an atomic incref and decref per array of each
bundle it takes — some 600 pairs per vertical step, +30 % CPU against the former single-function
kernel. A piece allocates nothing and returns no array, so the caller's references keep every
array alive while it runs: :data:`step_piece` compiles it without reference counting
(``_nrt=False``). Whatever allocates (the work arrays, the chunk loop) keeps plain ``njit``.
"""

from __future__ import annotations

from numba import njit

#: ``njit`` for a piece of a time step: cached, no reference counting (it must not allocate).
step_piece = njit(cache=True, _nrt=False)

#: :data:`step_piece` with reassociation and contraction (reductions that should vectorise).
step_piece_fastmath = njit(cache=True, _nrt=False, fastmath={"reassoc", "contract"})
