"""``python -m tpath.cli ...``: the same as the ``tpath`` console script."""

from . import main

main()
