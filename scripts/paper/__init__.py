"""Reproduce Mao et al. (2021), Section 3, from stored studies: the code behind docs/paper-reproduction.md.

Where each number comes from:

- ``paper_values``: the paper's numbers (the only place they are written);
- ``studies``: the bundled paper examples and the supplementary runs, opened from a store;
- ``analyses``: every number of ours, computed from the stored arrays (no text, no figures);
- ``verdicts``: ``Row``, one number of the paper beside ours, and the rule that says whether a
  difference is explained;
- ``figures``: the service's plots as files and the report's own figures;
- ``car_body_runs`` and ``model_comparison``: figures kept as JSON in docs/figures/paper (the car body's
  candidate causes, run; the studies on the 3D model beside the vertical one), for §8–§10;
- ``markdown`` and the ``*_text`` modules: the sections' text; ``report``: assembles it all.
"""
