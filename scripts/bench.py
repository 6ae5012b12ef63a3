"""Throughput benchmark: prints JSON (see wipmj/studies/bench.py).

Usage: python scripts/bench.py [--repeats N] [--studies [--jobs J]]. With --studies: validate --suite
default, validate --suite claims and a 200-episode sweep, each end to end against its episodes run bare
(validate_vs_bare, claims_vs_bare, sweep_vs_bare)."""

import argparse
import json

from wipmj.studies import bench

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per single episode")
    parser.add_argument("--studies", action="store_true", help="the studies against their episodes run bare")
    parser.add_argument("--jobs", type=int, default=2, help="with --studies: worker processes")
    args = parser.parse_args()
    if args.studies:
        print(json.dumps(bench.studies(repeats=args.repeats, jobs=args.jobs), indent=2))
    else:
        print(json.dumps(bench.run(repeats=args.repeats, seconds=args.seconds), indent=2))
