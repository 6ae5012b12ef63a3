import textwrap
from pathlib import Path

import pytest

from wipmj.robot.model import DEFAULT_MODEL


def variant_xml(
    M: float = 60.0,
    L: float = 0.8,
    R: float = 0.25,
    m: float = 3.0,
    D: float = 0.7,
    box=(0.15, 0.3, 0.8),
    damping: float = 0.1,
    limit: float = 30.0,
) -> str:
    """A heavier, taller robot written from scratch with the wipmj naming (box half sizes in `box`)."""
    return textwrap.dedent(f"""
    <mujoco model="variant">
      <compiler angle="radian"/>
      <option timestep="0.001" integrator="implicitfast" cone="elliptic"/>
      <default><geom solimp="0.99 0.99 0.001"/></default>
      <worldbody>
        <geom name="ground" type="plane" size="0 0 0.05" friction="1 0.005 0.0001"/>
        <body name="pendulum" pos="0 0 {R}">
          <freejoint name="root"/>
          <geom type="box" size="{box[0]} {box[1]} {box[2]}" pos="0 0 {L}" mass="{M}"/>
          <site name="imu" pos="0 0 {L}"/>
          <body name="wheel_left" pos="0 {D / 2} 0">
            <joint name="wheel_left" axis="0 1 0" damping="{damping}"/>
            <geom type="cylinder" size="{R} 0.03" euler="1.5707963267948966 0 0" mass="{m}"
                  contype="0" conaffinity="0"/>
            <geom type="sphere" size="{R}" mass="0"/>
          </body>
          <body name="wheel_right" pos="0 {-D / 2} 0">
            <joint name="wheel_right" axis="0 1 0" damping="{damping}"/>
            <geom type="cylinder" size="{R} 0.03" euler="1.5707963267948966 0 0" mass="{m}"
                  contype="0" conaffinity="0"/>
            <geom type="sphere" size="{R}" mass="0"/>
          </body>
        </body>
      </worldbody>
      <actuator>
        <motor name="tau_left" joint="wheel_left" ctrlrange="-{limit} {limit}"/>
        <motor name="tau_right" joint="wheel_right" ctrlrange="-{limit} {limit}"/>
      </actuator>
      <sensor>
        <gyro name="imu_gyro" site="imu"/>
        <accelerometer name="imu_accel" site="imu"/>
        <framequat name="imu_quat" objtype="site" objname="imu"/>
        <jointpos name="enc_left_pos" joint="wheel_left"/>
        <jointpos name="enc_right_pos" joint="wheel_right"/>
        <jointvel name="enc_left_vel" joint="wheel_left"/>
        <jointvel name="enc_right_vel" joint="wheel_right"/>
      </sensor>
    </mujoco>
    """)


def recorded_episode(
    path, plant_name="mujoco", duration=2.0, log_rate=None, scenario_name="paper", controller="backstepping"
):
    """Run a paper-scenario episode recorded to MCAP at path; returns the Episode."""
    from wipmj import catalog, scenario
    from wipmj.assembly import episode_sinks
    from wipmj.loop import metrics
    from wipmj.loop.runner import run_episode
    from wipmj.robot import plants

    sc = scenario.replace_duration(scenario.load(scenario_name), duration)
    plant = plants.make_plant(plant_name, None, sc)
    ctrl = catalog.make_controller(controller, plant.params, sc.controller)
    sinks = episode_sinks(None, plant, ctrl, sc, mcap_path=path, log_rate=log_rate)
    ep = run_episode(plant, ctrl, sc, sinks=sinks)
    for s in sinks:
        s.close(metrics.summarize(ep))
    return ep


@pytest.fixture
def variant_path(tmp_path: Path) -> Path:
    path = tmp_path / "variant.xml"
    path.write_text(variant_xml())
    return path


@pytest.fixture
def default_model_path() -> Path:
    return DEFAULT_MODEL
