"""``Row``: one number the paper reports beside ours, and the rule that says whether a difference
is explained."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def relative_percent(ours: float, paper: float) -> float:
    return 100.0 * (ours - paper) / abs(paper)


@dataclass
class Row:
    """One number the paper reports, ours beside it.

    ``readings``: our number under each alternative reading of the missing tables; ``samples``: our
    number over other irregularity samples of the same spectrum (the paper's sample is unknown too).
    The verdict counts a reading or a sample as explaining the difference only if it moves ours
    toward the paper's by at least the gap (``moves_to_paper``).
    """

    section: str
    quantity: str
    paper: float
    ours: float
    unit: str
    readings: dict[str, float] = field(default_factory=dict)
    samples: dict[str, float] = field(default_factory=dict)
    note: str = ""                     # what else the reader needs to weigh the number
    explanation: str = ""
    limit: bool = False                # the paper gives a bound ("< 1 %"), not a value
    key: str = ""                      # names the row's explanation (EXPLANATIONS)

    @property
    def relative(self) -> float | None:
        return None if self.limit or self.paper == 0 or not np.isfinite(self.ours) else relative_percent(self.ours, self.paper)

    def _distance(self, values: dict[str, float]) -> float | None:
        finite = [v for v in values.values() if np.isfinite(v)]
        return max(abs(v - self.ours) for v in finite) if finite else None

    @property
    def uncertainty(self) -> float | None:
        """Largest change of ours under the alternative readings, % of ours."""
        d = self._distance(self.readings)
        return None if d is None or not self.ours else 100 * d / abs(self.ours)

    @property
    def sample(self) -> float | None:
        """Largest change of ours over the other irregularity samples, % of ours."""
        d = self._distance(self.samples)
        return None if d is None or not self.ours else 100 * d / abs(self.ours)

    def moves_to_paper(self, values: dict[str, float]) -> bool:
        """Whether one of the values moves ours *toward* the paper's by at least the gap.

        A reading (or a sample) explains a difference only if it lies at or beyond the paper's
        number as seen from ours: one as far away but on the other side explains nothing.
        """
        gap = self.paper - self.ours
        return any(np.isfinite(v) and (v - self.ours) * gap >= gap * gap for v in values.values())

    def verdict(self) -> str:
        """'within the reconstruction', 'within the sample spread', 'unexplained' (or, for a bound the
        paper gives, 'meets it' / 'exceeds it'; '–' when there is nothing to weigh the difference with)."""
        if self.limit:
            return "meets it" if abs(self.ours) < abs(self.paper) else "exceeds it"
        if self.relative is None or not (self.readings or self.samples):
            return "–"
        if self.moves_to_paper(self.readings):
            return "within the reconstruction"
        if self.samples and self.moves_to_paper(self.samples):
            return "within the sample spread"
        return "unexplained"
