"""validate's criteria (docs/validation.md) on made-up episodes and gaps whose verdicts are known by
construction: each threshold on both sides of its boundary, and the case verdict built from them."""

import math

import numpy as np
import pytest

from tests.test_metrics import DT, episode
from wipmj.loop import metrics
from wipmj.scenario import Checks
from wipmj.studies import validate

ALL = Checks(converge=True, settle=True, rms_tilt_deg=0.5, rolling=True)
GOOD_GAP = {"rms_alpha_deg": 0.005, "rms_theta_rad": 1e-4, "rms_v_m_s": 0.01, "rms_tau_l_nm": 0.01,
            "rms_tau_r_nm": 0.01, "divergence_time_s": None}  # fmt: skip


def tilted(deg_until: dict[float, float], n=2000) -> np.ndarray:
    """truth with the tilt at deg until each time (in increasing time order), 0 after."""
    truth = np.zeros((n, 6))
    t = np.arange(n) * DT
    for t_until, deg in sorted(deg_until.items(), reverse=True):
        truth[t < t_until, 2] = math.radians(deg)
    return truth


def verdicts(ep, checks=ALL):
    return {c.name: c.passed for c in validate.closed_loop_checks(checks, "mujoco", ep, metrics.summarize(ep))}


def test_a_run_that_converges_by_5_s_unsaturated_and_settles_passes_every_check():
    ep = episode(n=2000, truth=tilted({4.5: 3.0}))  # 20 s, on target from 4.5 s
    assert verdicts(ep) == {
        "mujoco: balances": True,
        "mujoco: converged by 5 s": True,
        "mujoco: within motor limit": True,
        "mujoco: settled in the last 2 s": True,
        "mujoco: RMS tilt over the last 5 s <= 0.5 deg": True,
    }
    late = verdicts(episode(n=2000, truth=tilted({5.5: 3.0})))
    assert not late["mujoco: converged by 5 s"] and late["mujoco: settled in the last 2 s"]


def test_the_motor_limit_check_and_the_table_give_the_saturated_share_in_percent():
    saturated = np.zeros((2000, 2), dtype=bool)
    saturated[:200, 0] = True  # 200 of 2000 steps: 10.0 %
    ep = episode(n=2000, saturated=saturated)
    limit = [c for c in validate.closed_loop_checks(ALL, "mujoco", ep, metrics.summarize(ep)) if "limit" in c.name]
    assert limit[0].detail == "saturated 10.0 % of steps"
    case = {"name": "s/c", "error": None, "plants": {"mujoco": metrics.summarize(ep)}, "gaps": {}, "checks": []}
    line = validate.table({"cases": [case], "n_cases": 1, "n_failed": 0, "elapsed_s": 1.0}).splitlines()[2]
    assert line.split()[9] == "10.0"


def test_one_saturated_step_breaks_the_motor_limit_check():
    saturated = np.zeros((2000, 2), dtype=bool)
    saturated[1234, 1] = True  # one step of one wheel: 0.05 % of the steps
    v = verdicts(episode(n=2000, saturated=saturated))
    assert not v["mujoco: within motor limit"] and v["mujoco: converged by 5 s"]


def test_settled_is_the_last_two_seconds_only():
    # Off by 1 deg (tolerance 0.5 deg) until 17.9 s: outside the final 2 s window of a 20 s run.
    assert validate.settled_at_end(episode(n=2000, truth=tilted({17.9: 1.0})))
    # ... one sample off at 18.1 s is inside it.
    truth = np.zeros((2000, 6))
    truth[1810, 2] = math.radians(1.0)
    assert not validate.settled_at_end(episode(n=2000, truth=truth))
    truth[1810, 2] = math.radians(0.49)  # within the 0.5 deg tolerance
    assert validate.settled_at_end(episode(n=2000, truth=truth))
    truth[1810, 2], truth[1990, 0] = 0.0, 0.011  # heading 0.011 rad off (tolerance 0.01 rad)
    assert not validate.settled_at_end(episode(n=2000, truth=truth))
    truth[1990, 0], truth[1800, 2] = 0.0, math.radians(1.0)  # off at 18.0 s: the window's first sample
    assert not validate.settled_at_end(episode(n=2000, truth=truth))
    assert not validate.settled_at_end(episode(n=2000, status="fell"))  # a fallen robot never settles
    fell = episode(n=1234, status="fell")
    (balances,) = [
        c for c in validate.closed_loop_checks(ALL, "full", fell, metrics.summarize(fell)) if "balances" in c.name
    ]
    assert (balances.name, balances.passed, balances.detail, balances.row) == (
        "full: balances",
        False,
        "fell at 12.34 s",
        "full",
    )
    ok = episode(n=2000)
    details = {c.name: c.detail for c in validate.closed_loop_checks(ALL, "mujoco", ok, metrics.summarize(ok))}
    assert details["mujoco: balances"] == "ok" and details["mujoco: within motor limit"] == "saturated 0.0 % of steps"


def test_the_settle_check_reports_the_final_tilt():
    truth = np.zeros((2000, 6))
    truth[0, 2], truth[-2, 2], truth[-1, 2], truth[-1, 1] = 0.2, math.radians(0.1), math.radians(-0.3), 5.0
    ep = episode(n=2000, truth=truth)
    (settle,) = [c for c in validate.closed_loop_checks(ALL, "paper", ep, metrics.summarize(ep)) if "settled" in c.name]
    assert settle.detail == "final |alpha| 0.300 deg" and settle.passed and settle.row == "paper"


def test_builtin_scenarios_and_files_are_found_by_name(tmp_path):
    mine = tmp_path / "mine.toml"
    mine.write_text('name = "mine"\n')
    assert validate.builtin_path("paper") == validate.BUILTIN_DIR / "paper.toml"
    assert validate.builtin_path(str(mine)) == mine
    assert validate.builtin_path(str(tmp_path / "absent.toml")) is None


def test_rms_tilt_bound_over_the_last_5_s():
    # A constant tilt c over the last 5 s has RMS |c|; before that, anything.
    def rms_check(truth, status="ok"):
        return verdicts(episode(n=2000, truth=truth, status=status))["mujoco: RMS tilt over the last 5 s <= 0.5 deg"]

    truth = tilted({14.9: 30.0})
    truth[1500:, 2] = math.radians(-0.45)
    assert rms_check(truth)
    truth[1500:, 2] = math.radians(0.55)
    assert not rms_check(truth)
    truth[1500:, 2] = 0.0
    truth[1500:1750, 2], truth[1750:, 2] = math.radians(0.6), math.radians(0.4)  # RMS sqrt(0.26) = 0.51
    assert not rms_check(truth)
    truth[1500:, 2], truth[1500, 2] = math.radians(0.49), math.radians(5.0)  # 5 deg at exactly t_end - 5 s
    assert not rms_check(truth)  # sqrt((25 + 499 * 0.24) / 500) = 0.54 > 0.5: the window's first sample counts
    assert not rms_check(np.zeros((2000, 6)), status="diverged")


def test_checks_the_scenario_does_not_ask_for_are_not_made():
    names = set(verdicts(episode(n=2000), Checks(converge=False, settle=False, rms_tilt_deg=None, rolling=True)))
    assert names == {"mujoco: balances"}


def gap_verdicts(full, paper, rolling=True):
    checks = validate.gap_checks(Checks(True, True, None, rolling), full, paper)
    return {c.name: c.passed for c in checks}


def test_the_full_model_follows_physics_within_each_limit_and_not_beyond_it():
    paper = {**GOOD_GAP, "rms_alpha_deg": 1.0}
    assert gap_verdicts(GOOD_GAP, paper) == {
        "full model follows physics": True,
        "paper model departs more than the full model": True,
    }
    limits = {
        "rms_alpha_deg": 0.01,
        "rms_theta_rad": 2e-4,
        "rms_v_m_s": 0.02,
        "rms_tau_l_nm": 0.02,
        "rms_tau_r_nm": 0.02,
    }  # fmt: skip  (docs/validation.md, "Model against physics")
    for key, limit in limits.items():
        assert gap_verdicts({**GOOD_GAP, key: limit}, paper)["full model follows physics"], key  # at the limit
        assert not gap_verdicts({**GOOD_GAP, key: 1.01 * limit}, paper)["full model follows physics"], key
        assert not gap_verdicts({k: v for k, v in GOOD_GAP.items() if k != key}, paper)["full model follows physics"]
    diverged = validate.gap_checks(ALL, {**GOOD_GAP, "divergence_time_s": 3.25}, paper)[0]
    assert not diverged.passed and diverged.detail == "diverged at 3.25 s"
    bad = validate.gap_checks(ALL, {**GOOD_GAP, "rms_v_m_s": 0.5}, paper)[0]
    assert bad.detail == "rms_v_m_s 0.5 > 0.02"


def test_the_paper_model_must_miss_strictly_more():
    assert not gap_verdicts(GOOD_GAP, GOOD_GAP)["paper model departs more than the full model"]  # equal
    worse = {**GOOD_GAP, "rms_alpha_deg": 0.0051}
    assert gap_verdicts(GOOD_GAP, worse)["paper model departs more than the full model"]
    assert not gap_verdicts(worse, GOOD_GAP)["paper model departs more than the full model"]


def test_on_a_slippery_floor_physics_must_depart_from_the_no_slip_model():
    assert gap_verdicts({**GOOD_GAP, "divergence_time_s": 1.5}, GOOD_GAP, rolling=False) == {
        "physics departs from the no-slip model (wheels slip)": True
    }
    assert not gap_verdicts(GOOD_GAP, GOOD_GAP, rolling=False)["physics departs from the no-slip model (wheels slip)"]


def finished(ep, plant):
    """A finished episode as validate's worker hands it to case_entry (validate.run_case)."""
    return {"episode": ep, "summary": metrics.summarize(ep), "error": None, "mcap": f"{plant}.mcap"}


def report_of(cases, results):
    """build_report of the cases, each case_entry of its plants' results[(scenario, controller, plant)]."""
    entries = [
        validate.case_entry(s, c, {p: r for (s2, c2, p), r in results.items() if (s2, c2) == (s, c)}) for s, c in cases
    ]
    return validate.build_report("paper", entries, None, 1.0)


@pytest.mark.parametrize("failing", [None, "mujoco", "paper"])
def test_a_case_passes_only_when_every_check_on_every_plant_passes(failing):
    # build_report on made-up results: the paper scenario asks for convergence, the motor limit and
    # a faithful full model (docs/validation.md); one failing plant fails the case.
    good = tilted({1.0: 3.0})
    results = {}
    for plant in ("mujoco", "full", "paper"):
        truth = good.copy()
        if plant == "paper":
            truth[:, 2] += math.radians(0.5 if failing == "paper" else 0.05)  # the paper model misses more
        if plant == failing == "mujoco":
            truth[:, 2] = math.radians(3.0)  # never converges
        ep = episode(n=2000, truth=truth)
        results[("paper", "backstepping", plant)] = finished(ep, plant)
    report = report_of([("paper", "backstepping")], results)
    case = report["cases"][0]
    failed = [c["name"] for c in case["checks"] if not c["passed"]]
    if failing is None:
        assert case["passed"] and report["passed"] and failed == []
    elif failing == "mujoco":
        assert not case["passed"] and not report["passed"]
        # physics never converges, so the full model (which does) no longer follows it, and misses
        # it by more than the paper model (0.05 deg off the converging run) does
        assert set(failed) == {
            "mujoco: converged by 5 s",
            "full model follows physics",
            "paper model departs more than the full model",
        }
    else:
        assert not case["passed"] and set(failed) == {"paper: converged by 5 s"}
        # The table marks only the plant whose check failed, and report.md lists that check with its reason.
        rows = {line.split()[1]: line.split()[-1] for line in validate.table(report).splitlines()[2:5]}
        assert rows == {"mujoco": "pass", "full": "pass", "paper": "FAIL"}
        gaps = {line.split()[1]: line.split()[10] for line in validate.table(report).splitlines()[2:5]}
        assert gaps == {"mujoco": "-", "full": "0.0000", "paper": "0.5000"}  # RMS tilt gap to MuJoCo [deg]
        md = validate.markdown(report)
        assert "- **paper/backstepping** — paper: converged by 5 s: never" in md
        assert md.count("\n- **") == 1 and "None." not in md
        assert validate.by_controller(report) == ""  # one controller: no side-by-side table
    if failing is None:
        assert "## Failed checks\n\nNone." in validate.markdown(report)
        assert validate.table(report).splitlines()[-1].startswith("1/1 cases passed")


def test_controllers_side_by_side():
    # Two controllers on the paper scenario: one column each, per plant the result, t_conv, peak torque.
    results, cases = {}, [("paper", "backstepping"), ("paper", "examples/pd_balancer.py:PdBalancer")]
    for _, controller in cases:
        for plant in ("mujoco", "full", "paper"):
            truth = tilted({1.0 if controller == "backstepping" else 6.0: 3.0})  # the second converges too late
            truth[:, 2] += math.radians(0.05) if plant == "paper" else 0.0  # the paper model misses more
            tau = np.full((2000, 2), 4.0 if controller == "backstepping" else 7.5)
            ep = episode(n=2000, truth=truth, tau_wheels=tau)
            results[("paper", controller, plant)] = finished(ep, plant)
    report = report_of(cases, results)
    lines = validate.by_controller(report).splitlines()
    assert lines[1].split() == ["scenario", "plant", "backstepping", "pd_balancer.py:PdBalancer"]
    rows = {line.split()[1]: line.split()[2:] for line in lines[3:]}
    assert rows == {p: ["pass", "1.00", "4.0", "FAIL", "6.00", "7.5"] for p in ("mujoco", "full", "paper")}
