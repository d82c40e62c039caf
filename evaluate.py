#!/usr/bin/env python
"""railgym's main job.

    python evaluate.py                  # the default job (for now: the plant demo)
    python evaluate.py plant [--out D]  # adhesion curves and an uncontrolled slip transient
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command")
    p_plant = sub.add_parser("plant", help="adhesion curves (paper Fig. 3) and a slip transient")
    p_plant.add_argument("--out", default="out/plant", help="output folder (default: out/plant)")
    args = parser.parse_args(argv)
    command = args.command or "plant"
    if command == "plant":
        from railgym.experiments import plant_demo

        out = getattr(args, "out", "out/plant")
        summary = plant_demo.run(out)
        s = summary["slip_transient"]
        print(f"plant demo written to {out}/")
        for name, pk in summary["adhesion_peaks_15mps"].items():
            print(f"  peak {name:>18}: creepage {pk['peak_creepage']:.4f}, force {pk['peak_force_n'] / 1e3:7.2f} kN")
        print(f"  uncontrolled slip after dry -> very low: max creepage {s['max_creepage']:.3f}, "
              f"final slip speed {s['final_slip_speed_mps']:.2f} m/s")
        return 0
    parser.error(f"unknown command {command!r}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
