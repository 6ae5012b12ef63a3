"""Batched episodes (compiled episodes on threads) equal single episodes."""

import dataclasses
import json

import pytest

from wipmj import scenario
from wipmj.loop import batch, metrics
from wipmj.loop.runner import run_episode
from wipmj.robot import model, plants

VARIANTS = [
    batch.Variant(alpha0_deg=10),
    batch.Variant(alpha0_deg=20, rider_mass_factor=1.3, friction=0.6),
    batch.Variant(alpha0_deg=5, rider_mass_factor=0.8, com_height_factor=1.2, gain_scale=1.2),
    batch.Variant(alpha0_deg=28, rider_mass_factor=1.5, friction=0.3, gain_scale=0.8),  # falls
]


@pytest.mark.parametrize("controller", ["backstepping", "backstepping-weighted", "backstepping-safe", "lqr"])
def test_batch_equals_one_at_a_time(controller):
    sc = scenario.replace_duration(scenario.load("paper"), 4.0)
    variants = [dataclasses.replace(v, gain_scale=1.0) for v in VARIANTS] if controller == "lqr" else VARIANTS
    together = batch.run_batch(sc, controller, variants)
    for v, got in zip(variants, together):
        plant = plants.MujocoPlant(batch.variant_model(model.load_model(), v, sc.friction))
        ctrl = batch.make_variant_controller(controller, plant.params, sc, v)
        want = metrics.summarize(run_episode(plant, ctrl, batch.variant_scenario(sc, v)))
        assert got["status"] == want["status"]
        assert got["t_end_s"] == pytest.approx(want["t_end_s"])
        for key in [
            "max_abs_tilt_deg",
            "peak_wheel_torque_nm",
            "rms_wheel_torque_nm",
            "saturation_fraction",
            "final_speed_m_s",
        ]:
            assert got[key] == pytest.approx(want[key], rel=1e-9, abs=1e-9), key
        if want["t_converge_s"] is None:
            assert got["t_converge_s"] is None
        else:
            assert got["t_converge_s"] == pytest.approx(want["t_converge_s"], abs=1e-9)
        for name, value in want["final_estimates"].items():
            assert got["final_estimates"][name] == pytest.approx(value, rel=1e-9, abs=1e-9)
    if controller == "backstepping-weighted":  # ours loses the 28 deg, 1.5x-mass case: falls match too
        assert [r["status"] for r in together].count("fell") == 1


def test_batch_refuses_what_it_cannot_build():
    with pytest.raises(batch.BatchError, match="lqr has neither"):
        batch.run_batch(scenario.load("paper"), "lqr", [batch.Variant(gain_scale=2.0)])
    with pytest.raises(batch.BatchError, match="unknown controller"):
        batch.run_batch(scenario.load("paper"), "pid", VARIANTS[:1])


def test_batch_runs_what_single_episodes_run_noise_and_faults_included():
    # The batch is the compiled single episode on threads: two threads give the same summaries as one.
    sc = scenario.replace_duration(scenario.load("noisy-sensors"), 2.0)
    one = batch.run_batch(sc, "backstepping-full", VARIANTS[:2], nthread=1)
    two = batch.run_batch(sc, "backstepping-full", VARIANTS[:2], nthread=2)
    assert json.dumps(one) == json.dumps(two)  # NaN (no samples after 10 s) compares equal as text


def test_the_compiled_loop_releases_the_gil():
    # batch.run_batch runs episodes on threads: they step in parallel only if the loop lets go of the GIL.
    from wipmj.loop import engine

    assert engine._run_block_compiled.targetoptions["nogil"] is True
