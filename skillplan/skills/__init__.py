"""The push-skill pipeline of Sec. 8.5 and App. E (PyBullet standing in for Isaac Gym).

Six rooms, each importing only those above it in this list; none is imported by this
package on its own, so that loading a dataset does not pull in the simulator:

- :mod:`~skillplan.skills.objects`: objects as files, their geometry and resting poses.
- :mod:`~skillplan.skills.sim`: the PyBullet scene, pushers, push sampling, no-ops (App. E.2, E.4).
- :mod:`~skillplan.skills.data`: simulated rows, the parallel collector, datasets.
- :mod:`~skillplan.skills.model`: skill-effect models, their training and the E.3 comparison.
- :mod:`~skillplan.skills.scenes`: scene files, furniture and the goal mixture (App. E.1).
- :mod:`~skillplan.skills.plan`: push plans as core Problems, execution, ``skillplan solve``.

``model`` and ``scenes`` do not import each other.
"""
