"""``skillplan reproduce``: every experiment of the paper that skillplan implements, one table.

:mod:`~skillplan.reproduce.experiments` holds the runs (each one CLI command),
:mod:`~skillplan.reproduce.rows` pairs each run's report with the paper's figures, and
:mod:`~skillplan.reproduce.table` renders the rows.
"""
