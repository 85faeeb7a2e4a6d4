#!/usr/bin/env python3
"""The paper's Tables II-IV under both models (see :mod:`pollinate.paper_tables`).

    .venv/bin/python scripts/paper_tables.py [--runs 30] [--seed 0] [--out FILE.md]
"""
import sys

from pollinate.paper_tables import main

if __name__ == "__main__":
    sys.exit(main())
