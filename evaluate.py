#!/usr/bin/env python
"""railgym's main job: benchmark re-adhesion controllers on the same scenarios and metrics.

A thin wrapper over :mod:`agents.evaluate_cli` (installed as the ``railgym-evaluate`` command);
``python evaluate.py --help`` lists the options.
"""

from __future__ import annotations

import sys

from agents.evaluate_cli import main

if __name__ == "__main__":
    sys.exit(main())
