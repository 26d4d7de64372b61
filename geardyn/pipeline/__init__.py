"""The reproduction pipeline on top of the driveline (docs/architecture.md).

``claims`` (the claims table ``data/claims.csv``, judging, recording, measurement helpers),
``report`` (REPORT.md), ``plotting`` (the paper's figure layout), ``mapplots`` (the
rattle-map figures), ``tables`` (Tables 1-4), ``files`` (atomic files, the result cache and
its code versions), ``runner`` (a notebook run in a worker process of its own), ``check``
(a fresh run against the committed outputs, within tolerances). Imported on demand:
``import geardyn`` does not load it (nor matplotlib).
"""
