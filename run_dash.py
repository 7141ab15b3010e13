"""Start the rip_dash browser dashboard.

Usage: ``python run_dash.py [--host H] [--port P] [--preset NAME] [--shared]``.

The same as ``rip-dash serve``; every option of ``rip-dash serve --help`` works here.
"""

import sys

from rip_dash.cli import main as cli_main


def main() -> int:
    """Run ``rip-dash serve`` with this script's arguments."""
    return cli_main(["serve", *sys.argv[1:]])


if __name__ == "__main__":
    raise SystemExit(main())
