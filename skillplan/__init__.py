"""skillplan: planning robot actions under uncertainty to goal distributions.

Layers, each importing only those before it: ``distributions`` -> ``losses`` ->
``propagation`` -> ``planning`` -> ``solvers`` -> ``tasks`` / ``skills`` -> ``cli``.
"""

__version__ = "0.1.0"
