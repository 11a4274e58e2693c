"""Scenes (App. E.1): the scene file, the furniture (a parametric cabinet, or a mesh or
URDF with box compartments and its box decomposition), the start belief and the
"object in compartment" goal mixture.

A scene is where a goal distribution comes from, so goal generation lives here.
Imports :mod:`skillplan.skills.objects` and :mod:`~skillplan.skills.sim`.
"""
