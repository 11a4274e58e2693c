"""``python -m skillplan.cli``."""

from skillplan.cli import main

main()
