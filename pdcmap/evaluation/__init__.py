"""Fusion strategies and the paper's evaluation protocol (DESIGN.md §3.6-3.7).

- :mod:`~pdcmap.evaluation.fusion`: the five strategies ``R``, ``C``, ``RC-quadratic``,
  ``RC-maxdepth`` and ``RC`` (ours) as pure functions of raw depth, completed depth,
  network sigma and the sensor model;
- :mod:`~pdcmap.evaluation.compare`: exact correct / incorrect free space of a map
  against a reference map (Morton intervals of the octree leaves);
- :mod:`~pdcmap.evaluation.mesh_accuracy`: mean point-to-mesh distances;
- :mod:`~pdcmap.evaluation.map_setup`: the map configuration for a sequence (sensor
  preset, grid, cube centred on the scene);
- :mod:`~pdcmap.evaluation.frame_fusion`: one frame (and its completion) into one map;
- :mod:`~pdcmap.evaluation.runner`: mapping a sequence with checkpoints and resume;
- :mod:`~pdcmap.evaluation.outputs`: per-frame CSV, meshes, cross-section images;
- :mod:`~pdcmap.evaluation.protocol`: ``evaluate`` (against ground-truth depth) and
  ``discover`` (real data), returning :mod:`~pdcmap.evaluation.results`;
- :mod:`~pdcmap.evaluation.real`: ``evaluate_real`` (real data without ground truth:
  hide real depth, score the completions on it and the maps against the full raw
  depth's map);
- :mod:`~pdcmap.evaluation.report`: Markdown / HTML reports with figures;
- :mod:`~pdcmap.evaluation.view`: a rerun view (optional extra ``view``);
- :mod:`~pdcmap.evaluation.demo`: the end-to-end demo behind ``pdcmap demo``.
"""
