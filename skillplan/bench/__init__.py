"""``skillplan bench``: speed, measured on this machine, never in tests.

Each figure compares two implementations on identical inputs, timed alternately
(:func:`skillplan.timing.interleaved`) so that load changes hit both alike, and reports
medians and the load. :mod:`~skillplan.bench.core` times batching and solver overhead,
:mod:`~skillplan.bench.solve` a full skill solve against another source tree.
"""
