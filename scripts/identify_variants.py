"""`wipmj identify` on robots whose truth we know: model variants of models/wip.xml, each made by
editing the MJCF text (not by the fit's own writers), run through the excite scenario with noisy
sensors, logged, and identified from models/wip.xml. Prints the table of docs/identify.md and, with
--seeds N, how often the 95 % intervals hold the truth over N noise seeds (the first variant, and
models/wip.xml itself with M and L fitted).

    python scripts/identify_variants.py [--duration 6] [--seeds 0] [--jobs 2] [--out identify-variants]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import mujoco

from wipmj.robot.model import DEFAULT_MODEL, extract_params

NOISE = """
[sensors]
gyro_noise_rad_s = 0.01
pitch_noise_deg = 0.1
encoder_counts_per_rev = 4096
encoder_rate_noise_rad_s = 0.02

[run]
seed = {seed}
"""

# name: (regex substitutions on models/wip.xml, the parameters fitted)
VARIANTS = {
    "heavier, higher CoM (M x 1.3, L x 1.2)": (
        [(r'pos="0 0 0.4" mass="20"', 'pos="0 0 0.48" mass="26"')], "M,L,Iyy,B"),
    "more hinge friction (B x 3)": ([(r'damping="0.05"', 'damping="0.15"')], "M,L,Iyy,B"),
    # wipmj's own log holds the torque the wheels got; a robot's holds what it commanded. A motor that
    # delivers 0.8 of its command: the run's log rewritten with commands 1 / 0.8 of the torques
    # delivered (scripts/foreign_log.py and a mapping), identified with gear free.
    "weaker motor (0.8 of the command)": ([], "M,L,gear"),
    "slipperier floor (mu 0.6)": ([(r'friction="1 0.005 0.0001"', 'friction="0.6 0.005 0.0001"')], "M,L,mu"),
}  # fmt: skip


def variant_xml(subs) -> str:
    text = DEFAULT_MODEL.read_text()
    for pattern, repl in subs:
        text, n = re.subn(pattern, repl, text)
        assert n, pattern
    return text


WEAK = 0.8  # the weaker motor's torque per unit command
BASE = "models/wip.xml itself"


def _foreign_writer():
    spec = importlib.util.spec_from_file_location("foreign_log", Path(__file__).parent / "foreign_log.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.write_foreign


def one(out: Path, name: str, subs, fit: str, seed: int, duration: float) -> dict:
    d = out / f"{re.sub(r'[^a-z0-9]+', '-', name.lower()).strip('-')}-{seed}"
    d.mkdir(parents=True, exist_ok=True)
    (d / "variant.xml").write_text(variant_xml(subs))
    scenario = (Path(__file__).parent.parent / "wipmj/scenarios/excite.toml").read_text() + NOISE.format(seed=seed)
    (d / "scenario.toml").write_text(scenario.replace('name = "excite"', 'name = "excite-noisy"'))
    run = [sys.executable, "-m", "wipmj", "run", str(d / "scenario.toml"), "--model", str(d / "variant.xml"),
           "--duration", str(duration), "--mcap", str(d / "log.mcap"), "-q"]  # fmt: skip
    if subprocess.run(run, capture_output=True).returncode not in (0, 1):  # 1: the run's own checks failed
        raise RuntimeError(f"{' '.join(run)} failed")
    log, extra = d / "log.mcap", []
    if "gear" in fit:
        log, mapping = d / "commanded.mcap", d / "commanded.toml"
        _foreign_writer()(d / "log.mcap", log, mapping)
        text = mapping.read_text().replace('unit = "mN m"', f'unit = "mN m"\nsign = [{1 / WEAK}, {1 / WEAK}]')
        mapping.write_text(text)
        extra = ["--mapping", str(mapping)]
    t0 = time.perf_counter()
    ident = [sys.executable, "-m", "wipmj", "identify", str(log), *extra, "--fit", fit, "--out", str(d / "fit"),
             "--force", "-q"]  # fmt: skip
    code = subprocess.run(ident, capture_output=True).returncode
    wall = time.perf_counter() - t0
    report = json.loads((d / "fit" / "report.json").read_text())
    truth = extract_params(mujoco.MjModel.from_xml_path(str(d / "variant.xml"))).as_dict()
    truth["gear"] = WEAK
    rows = []
    for p in report["parameters"]:
        t = truth[p["name"]]
        rows.append({**p, "truth": t, "error_pct": 100 * (p["fitted"] - t) / t,
                     "inside": abs(p["fitted"] - t) <= (p["ci95_half_width"] or math.inf),  # None: inf in JSON
                     "inside_pooled": abs(p["fitted"] - t) <= (p["ci95_half_width_pooled"] or math.inf)})  # fmt: skip
    return {"variant": name, "seed": seed, "exit": code, "wall_s": wall, "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=6.0, help="seconds of excite per log (default 6)")
    ap.add_argument("--seeds", type=int, default=0, help="also run the first variant over this many noise seeds")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="identify-variants")
    ap.add_argument("--table", metavar="RESULTS.json", help="only print the table of an earlier run's results.json")
    a = ap.parse_args()
    if a.table:
        print(table(json.loads(Path(a.table).read_text())))
        return
    out = Path(a.out)
    tasks = [(name, subs, fit, 1) for name, (subs, fit) in VARIANTS.items()]
    first = next(iter(VARIANTS))
    tasks += [(first, *VARIANTS[first], 100 + s) for s in range(a.seeds)]
    tasks += [(BASE, [], "M,L", 200 + s) for s in range(a.seeds)]  # the base robot itself, M and L
    with ThreadPoolExecutor(a.jobs) as pool:
        results = list(pool.map(lambda t: one(out, *t, a.duration), tasks))
    (out / "results.json").write_text(json.dumps(results, indent=1))
    print(table(results))


def _g(value, digits: int) -> str:
    return "∞" if value is None else f"{value:.{digits}g}"


def table(results: list[dict]) -> str:
    lines = ["| variant | parameter | truth | fitted ± 95 % | error | truth inside | identifiable | wall |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in [r for r in results if r["seed"] < 100]:
        for row in r["rows"]:
            lines.append(f"| {r['variant']} | {row['name']} | {row['truth']:.4g} | {row['fitted']:.4g} ± "
                         f"{_g(row['ci95_half_width'], 2)} | {row['error_pct']:+.1f} % | "
                         f"{('yes' if row['inside'] else 'no') if row['identifiable'] else 'n/a'} | "
                         f"{'yes' if row['identifiable'] else 'no'} | "
                         f"{r['wall_s']:.0f} s |")  # fmt: skip
    for name in dict.fromkeys(r["variant"] for r in results if r["seed"] >= 100):
        repeated = [r for r in results if r["seed"] >= 100 and r["variant"] == name]
        lines.append("")
        for p in [row["name"] for row in repeated[0]["rows"]]:
            hits = [next(row for row in r["rows"] if row["name"] == p) for r in repeated]
            errors = [h["error_pct"] for h in hits]
            inside, pooled = sum(h["inside"] for h in hits), sum(h["inside_pooled"] for h in hits)
            lines.append(f"- {name}, {p}: the truth inside the window-clustered 95 % interval in "
                         f"{inside} of {len(hits)} seeds, inside the pooled one in {pooled}; "
                         f"errors {min(errors):+.1f} to {max(errors):+.1f} %")  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    main()
