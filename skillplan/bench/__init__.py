"""``skillplan bench``: speed, measured on this machine, never in tests.

Each figure compares two implementations on identical inputs, timed alternately
(:func:`skillplan.timing.interleaved`) so that load changes hit both alike, and reports
medians and the load. One module per command:

- :mod:`~skillplan.bench.core`: batching and solver overhead (``bench core``).
- :mod:`~skillplan.bench.plan`: the analytic tasks' plan times (``bench plan``), one
  module per task: :mod:`~skillplan.bench.dubins`, :mod:`~skillplan.bench.ball`,
  :mod:`~skillplan.bench.intercept`, :mod:`~skillplan.bench.arm`.
- :mod:`~skillplan.bench.collect`: the push collector's throughput (``bench collect``).
- :mod:`~skillplan.bench.solve`: the skill planner, and a full solve against another
  source tree (``bench solve``).
- :mod:`~skillplan.bench.cli`: how fast the command line answers (``bench cli``; its
  cases, read off the app, are :mod:`skillplan.cli.cases`).
"""
