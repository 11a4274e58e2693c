"""The simulator (App. E.2, PyBullet standing in for Isaac Gym): the push scene and its
settings, the pushers, the KUKA arm, the push and pose distributions and the no-op
check (App. E.4).

Imports :mod:`skillplan.skills.objects` only.
"""
