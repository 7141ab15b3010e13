"""Regenerate the ``your-rig`` lab's recording, rip_dash/data/labs/your-rig.csv.

    PYTHONPATH=$PWD python scripts/make_your_rig.py [--check]

The rig and its recording are defined in rip_dash/lab/your_rig.py (deterministic: the same
file on every run). ``--check`` only compares the shipped file with a fresh one (exit 1 if
they differ).
"""

from __future__ import annotations

import sys

from rip_dash.lab.your_rig import RIG_CSV, make_recording


def main(argv: list[str]) -> int:
    text = make_recording()
    if "--check" in argv:
        same = RIG_CSV.is_file() and RIG_CSV.read_text(encoding="utf-8") == text
        print(f"{RIG_CSV}: {'up to date' if same else 'differs from a fresh regeneration'}")
        return 0 if same else 1
    RIG_CSV.write_text(text, encoding="utf-8")
    print(f"wrote {RIG_CSV} ({text.count(chr(10))} lines)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
