"""Skill-effect models (Sec. 8.5, App. E.3): SE(3) helpers, the input features, the
mixture density network and baselines, checkpoints and cards, training and the E.3
comparison.

Imports :mod:`skillplan.skills.objects`, :mod:`~skillplan.skills.sim` and
:mod:`~skillplan.skills.data`.
"""
