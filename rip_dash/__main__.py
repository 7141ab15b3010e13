"""``python -m rip_dash``: the ``rip-dash`` command line."""

from rip_dash.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
