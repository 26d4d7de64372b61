"""Drivelines on top of the engine (docs/architecture.md): the paper's (Yoon & Kim 2015)
and any a user describes.

``parameters`` (the paper's Tables 2-4, ``data/paper_tables.json``), ``model`` (a
torsional driveline model and its reduced System: the model seam every entry point takes),
``description`` (the driveline file format, ``load_driveline``; ``data/paper.toml``,
``data/gear_pair.toml``), ``measures`` (impact regimes), ``impacts`` (impact counts, energy
and rattle power of a motion), ``response`` (frequency responses: HBM and NS),
``results`` (the typed results of the entry points), ``located`` (jumps and thresholds located on the continuous branch), ``diagrams``
(bifurcation diagrams, thresholds, time-domain cross-checks), ``orbits`` (true periodic
orbits by shooting), ``maps`` (rattle maps over two parameters: HBM, NS, auto),
``cluster`` (the workers a map runs on).
How the paper is read: docs/model.md.
"""
