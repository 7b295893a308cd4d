"""Reproduce Mao et al. (2021), Section 3: read the stored paper studies, write the report and its figures.

Usage (from the repository root)::

    tbtss run paper-verification --store /work/paper-studies     # and paper-sensitivity, paper-case-study
    PYTHONPATH=. python scripts/paper_reproduction.py --store /work/paper-studies --run-missing
    PYTHONPATH=. python scripts/paper_reproduction.py --store /work/paper-studies

``--run-missing`` runs the supplementary studies the report needs beside the three bundled ones
(deterministic runs over other irregularity seeds, and the two alternative readings of the
reconstructed tables) on a local cluster, once; the report itself only reads the store. It is
written to ``docs/paper-reproduction.md`` with its figures in ``docs/figures/paper/`` (``--out``,
``--figures`` change that).

The report takes for each study the newest *completed* study of that name in the store. Every
number it prints is computed here from the stored arrays with the probability layer's own functions
(``tbtss_core.probability``): PDEM at fewer points re-solves the GDEE on the first n stored points
of the nested GP set, exactly as the pipeline's ``pdem`` stage does for all of them.

The code is the package ``scripts/paper`` (``scripts/paper/__init__.py`` says which module holds what);
this file is its command line.
"""

from __future__ import annotations

import sys

from scripts.paper.report import main

if __name__ == "__main__":
    sys.exit(main())
