"""Push datasets (App. E.2): rows simulated from seeds, the resumable parallel collector
(``skillplan collect``), the manifest-and-shards format with checksums, the torch loader
and a Rerun recording of a dataset's pushes.

Imports :mod:`skillplan.skills.objects` and :mod:`skillplan.skills.sim`.
"""
