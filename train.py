#!/usr/bin/env python
"""Train a stable-baselines3 re-adhesion controller on railgym: ``python train.py --help``.

The same command is installed as ``railgym-train``; the code is agents/training.py.
"""

import sys

from agents.training import main

if __name__ == "__main__":
    sys.exit(main())
