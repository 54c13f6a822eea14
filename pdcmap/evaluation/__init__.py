"""Fusion strategies and the paper's evaluation protocol (DESIGN.md §3.6-3.7).

- :mod:`~pdcmap.evaluation.fusion`: the five strategies ``R``, ``C``, ``RC-quadratic``,
  ``RC-maxdepth`` and ``RC`` (ours) as pure functions of raw depth, completed depth,
  network sigma and the sensor model;
- :mod:`~pdcmap.evaluation.compare`: exact correct / incorrect free space of a map
  against a reference map (Morton intervals of the octree leaves);
- :mod:`~pdcmap.evaluation.mesh_accuracy`: mean point-to-mesh distances;
- :mod:`~pdcmap.evaluation.runner`: mapping a sequence with checkpoints and resume;
- :mod:`~pdcmap.evaluation.protocol`: ``evaluate`` (against ground-truth depth) and
  ``discover`` (real data);
- :mod:`~pdcmap.evaluation.report`: Markdown / HTML reports with figures;
- :mod:`~pdcmap.evaluation.view`: a rerun view (optional extra ``view``);
- :mod:`~pdcmap.evaluation.demo`: the end-to-end demo behind ``pdcmap demo``.
"""
