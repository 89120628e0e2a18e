"""``python -m services.sim``: the same as ``gripsight sim``."""

import argparse
import sys

from services.sim.cli import add_arguments, run

if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="python -m services.sim",
                                description="run the simulated cell (robot TCP, gripper pty, camera stream)")
    add_arguments(p)
    sys.exit(run(p.parse_args()))
