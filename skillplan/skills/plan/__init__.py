"""Push plans (Sec. 8.5): push coordinates and their layout, the scene costs, push plans
as core :class:`~skillplan.planning.Problem` s over particle beliefs, the planner,
execution in PyBullet, and ``skillplan solve`` with its report, figure and recording.

The top room of :mod:`skillplan.skills`; it may import every other one.
"""
