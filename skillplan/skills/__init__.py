"""The push-skill pipeline of Sec. 8.5 and App. E (PyBullet standing in for Isaac Gym).

Modules (import the one you need; this package imports nothing on its own, so
that loading a dataset does not pull in the simulator):

- :mod:`~skillplan.skills.objects`: objects as files (mesh, object TOML), their identity.
- :mod:`~skillplan.skills.object_geometry`: hull, mass, inertia, resting poses of any object.
- :mod:`~skillplan.skills.bottle`, :mod:`~skillplan.skills.bottle_mesh`: the shipped bottle's
  dimensions and the generator that wrote its mesh.
- :mod:`~skillplan.skills.sampling`: initial poses, push parameters, domain randomisation.
- :mod:`~skillplan.skills.scene`: the PyBullet scene and the push skill.
- :mod:`~skillplan.skills.pushers`: the kinematic end effector, the velocity profile.
- :mod:`~skillplan.skills.kuka`: the KUKA iiwa pusher (``--pusher kuka``).
- :mod:`~skillplan.skills.noop`: no-op augmentation by FCL swept-volume checks (App. E.4).
- :mod:`~skillplan.skills.simulate`: rows from seeds, worker processes, replay.
- :mod:`~skillplan.skills.collect`: the resumable parallel collector (``skillplan collect``).
- :mod:`~skillplan.skills.dataset`: manifest, shards, checksums, the torch loader.
- :mod:`~skillplan.skills.record`: a Rerun recording of a dataset's pushes.
- :mod:`~skillplan.skills.scene_base`: what every scene shares (object, belief, goal) and asks
  of its furniture.
- :mod:`~skillplan.skills.cabinet`, :mod:`~skillplan.skills.boxes`: scene files (TOML), the
  parametric cabinet and its boards.
- :mod:`~skillplan.skills.furniture_scene`, :mod:`~skillplan.skills.furniture`: furniture from
  a mesh or URDF (:mod:`~skillplan.skills.urdf_geometry`) with compartments as boxes, and its
  box decomposition (:mod:`~skillplan.skills.voxel_boxes`).
- :mod:`~skillplan.skills.goals`: the "object in cabinet" goal mixture (App. E.1).
- :mod:`~skillplan.skills.pushes`: the planner's push coordinates and their layout.
- :mod:`~skillplan.skills.costs`: penetration costs of pushes and predicted poses (App. E.4).
- :mod:`~skillplan.skills.push_problem`, :mod:`~skillplan.skills.planner`: push plans as core
  Problems over particle beliefs, solved by the core solvers (Sec. 8.5).
- :mod:`~skillplan.skills.execute`: running a plan in PyBullet many times.
- :mod:`~skillplan.skills.solve`, :mod:`~skillplan.skills.solve_record`: ``skillplan solve``.
"""
