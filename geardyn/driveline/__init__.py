"""The paper's driveline (Yoon & Kim 2015) on top of the engine (docs/architecture.md).

``parameters`` (Tables 2-4, ``data/paper_tables.json``), ``model`` (the 6-DOF driveline
and its reduced System), ``measures`` (impact regimes), ``impacts`` (impact counts, energy
and rattle power of a motion), ``response`` (frequency responses: HBM and NS),
``located`` (jumps and thresholds located on the continuous branch), ``diagrams``
(bifurcation diagrams, thresholds, time-domain cross-checks), ``orbits`` (true periodic
orbits by shooting), ``maps`` (rattle maps over two parameters: HBM, NS, auto),
``cluster`` (the workers a map runs on).
How the paper is read: docs/model.md.
"""
