"""wipmj roa: the bisection and the region's area against hand-worked cases, and its brackets
against fresh episodes built the ordinary way (a scenario file, a new plant per episode)."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from wipmj import assembly, scenario
from wipmj.loop import metrics
from wipmj.loop.runner import run_episode
from wipmj.studies import roa


def test_bisection_brackets_a_known_boundary():
    calls = []

    def recovers(r):
        calls.append(r)
        return r < 0.37

    inside, outside = roa.bisect(recovers, 1.0, 6)
    assert inside < 0.37 <= outside and outside - inside == pytest.approx(1 / 64)
    assert len(calls) == 7  # the edge, then one per step
    assert roa.bisect(lambda r: True, 1.4, 6) == (1.4, None)  # all recovered: the box's edge, no outside
    assert roa.bisect(lambda r: False, 1.0, 3) == (0.0, 0.125)


def test_a_slices_second_coordinate_is_its_state_entry():
    """zeta_dot = [omega, v, alpha_dot] (the paper's order): the rate slice sets alpha_dot, the speed slice v."""
    base = roa.base_scenario()
    rate, speed = roa.scenario_at(base, "rate", 12.0, 2.5), roa.scenario_at(base, "speed", -7.0, 1.5)
    assert list(rate.zeta_dot0) == [0.0, 0.0, 2.5] and list(speed.zeta_dot0) == [0.0, 1.5, 0.0]
    assert rate.zeta0[2] == pytest.approx(math.radians(12.0)) and speed.zeta0[2] == pytest.approx(math.radians(-7.0))


def _rays(box, slice_, inside_of):
    n = 8
    return [
        {"controller": "c", "plant": "p", "slice": slice_, "ray": k, "phi": float(phi), "inside": inside_of(phi),
         "outside": None, "episodes": 1, "error": None}
        for k, phi in enumerate(roa.directions(n))
    ]  # fmt: skip


def test_region_area_and_largest_tilt_by_hand():
    box = roa.Box(tilt_deg=40.0, rate_rad_s=2.0, speed_m_s=3.0)
    # Every ray to the box's edge: the region is the box, 80 deg x 4 rad/s.
    whole = roa.region(_rays(box, "rate", roa.reach), box)
    assert whole["area"] == pytest.approx(80 * 4) and whole["area_share"] == pytest.approx(1.0)
    assert whole["largest_tilt_from_rest_deg"] == pytest.approx(40.0) and whole["resolution_deg"] == 0.0
    # Every ray to the diamond |u| + |w| = 0.5 of the scaled box: half-diagonals 20 deg and 1.5 m/s, area 2 a b.
    diamond = roa.region(_rays(box, "speed", lambda phi: 0.5 / (abs(math.cos(phi)) + abs(math.sin(phi)))), box)
    assert diamond["area"] == pytest.approx(2 * 20 * 1.5)
    assert diamond["largest_tilt_deg"] == {"positive": pytest.approx(20.0), "negative": pytest.approx(20.0)}
    assert not diamond["empty"] and roa.region(_rays(box, "rate", lambda phi: 0.0), box)["empty"]


def _fresh_verdict(plant, controller, slice_, alpha_deg, second):
    """The start's verdict from a scenario written as a user would, on a new plant."""
    key = "alpha_dot_rad_s" if slice_ == "rate" else "v_m_s"
    text = roa.BASE.replace("[initial]\n", f"[initial]\n{key} = {second!r}\n").replace(
        "alpha_deg = 0.0", f"alpha_deg = {alpha_deg!r}"
    )
    sc = scenario.parse(text, "by-hand")
    p, c = assembly.build(plant, None, controller, sc)
    ep = run_episode(p, c, sc)
    return roa.recovered(metrics.summarize(ep), ep.t, ep.saturated)


@pytest.mark.parametrize("slice_", ["rate", "speed"])
def test_brackets_hold_for_fresh_episodes(tmp_path, slice_):
    """Every ray's farthest recovered start recovers, and its nearest failed one fails, when each is
    run on its own from a scenario file (the tilt and the slice's second coordinate in their places)."""
    report = roa.run(["lqr"], ["full"], tmp_path, rays=4, steps=3, jobs=1, progress=False)
    box = roa.Box()
    (region,) = [r for r in report["regions"] if r["slice"] == slice_]
    assert not region["error"] and not region["empty"]
    for inside, outside in zip(region["boundary"], region["outside"]):
        if inside != [0.0, 0.0]:
            assert _fresh_verdict("full", "lqr", slice_, *inside)
        if outside is not None:
            assert not _fresh_verdict("full", "lqr", slice_, *outside)
    # a start outside the search box's tilt is never reported
    assert all(abs(a) <= box.tilt_deg + 1e-9 for a, _ in region["boundary"])


def test_roa_command_end_to_end(tmp_path):
    out = tmp_path / "roa"
    cmd = [sys.executable, "-m", "wipmj", "roa", "--plant", "full", "--controller", "lqr", "--rays", "4",
           "--steps", "2", "--out", str(out), "--json", str(tmp_path / "r.json")]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "| lqr | full |" in done.stdout
    report = json.loads((tmp_path / "r.json").read_text())
    assert {r["slice"] for r in report["regions"]} == set(roa.SLICES)
    assert (out / "roa.md").is_file() and (out / report["figures"]["lqr"]).is_file()
    again = subprocess.run(cmd, capture_output=True, text=True)
    assert again.returncode == 2 and "--force" in again.stderr  # nothing overwritten unasked
    for bad, said in [(["--rays", "6"], "--rays 6"), (["--tilt-max", "90"], "--tilt-max 90"),
                      (["--controller", "nope"], "unknown controller 'nope'")]:  # fmt: skip
        done = subprocess.run([*cmd[:4], *bad, "--out", str(tmp_path / "x")], capture_output=True, text=True)
        assert done.returncode == 2 and said in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_recovered_needs_the_motors_off_their_limit_at_the_end():
    t = np.arange(0, 10.0005, 0.001)
    ok = {"status": "ok", "t_converge_s": 2.0, "t_end_s": 10.0}
    early = (t < 6.5)[:, None] & np.array([True, False])
    assert roa.recovered(ok, t, early)  # saturated only before the last 3 s
    late = early | ((t > 9.0)[:, None] & np.array([False, True]))
    assert not roa.recovered(ok, t, late)  # one wheel at its limit at the end: held up by the motor's limit
    assert not roa.recovered({**ok, "t_converge_s": 7.5}, t, early)  # converged too late
    assert not roa.recovered({**ok, "t_converge_s": None}, t, early)
    assert not roa.recovered({**ok, "status": "fell"}, t, early)
