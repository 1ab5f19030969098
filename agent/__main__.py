"""``python -m agent``: run one agent process (same options as ``supcov agent``)."""

import argparse
import sys

from supcov.node import entry_point
from agent.node import add_arguments, run_from_args

if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m agent", description=__doc__)
    add_arguments(parser)
    sys.exit(entry_point(run_from_args, parser.parse_args()))
