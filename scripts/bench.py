"""Throughput benchmark: prints JSON (see wipmj/studies/bench.py). Usage: python scripts/bench.py [--repeats N]."""

import argparse
import json

from wipmj.studies import bench

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per single episode")
    args = parser.parse_args()
    print(json.dumps(bench.run(repeats=args.repeats, seconds=args.seconds), indent=2))
