"""What is pushed: objects as files (mesh, object TOML) and their identity, their hull,
mass, inertia and resting poses, the shipped bottle, pose helpers and push-hull clearance.

The lowest room of :mod:`skillplan.skills`; it imports no other sub-package.
"""
