"""``python -m experiments.bench``: the suite, ``... batch`` or ``... core``."""

import argparse
import sys

from . import __doc__ as description
from . import add_arguments, run

parser = argparse.ArgumentParser(
    prog="python -m experiments.bench",
    description=description,
    formatter_class=argparse.RawDescriptionHelpFormatter,
)
add_arguments(parser)
try:
    code = run(parser.parse_args())
except ValueError as exc:
    print(f"bench: error: {' '.join(str(exc).split())}", file=sys.stderr)
    code = 2
sys.exit(code)
