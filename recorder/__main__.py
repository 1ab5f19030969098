"""``python -m recorder``: run the recorder process (same options as ``supcov record``)."""

import argparse
import sys

from supcov.node import entry_point
from recorder.node import add_arguments, run_from_args

if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m recorder", description=__doc__)
    add_arguments(parser)
    sys.exit(entry_point(run_from_args, parser.parse_args()))
