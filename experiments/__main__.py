"""``python -m experiments ARGS``: the ``flexjax`` command line."""

from .cli import main

raise SystemExit(main())
