"""``python -m experiments ARGS``: the ``flexjax`` command line."""

from .entry import main

main()
