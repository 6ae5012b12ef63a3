"""Logs open in Foxglove-family viewers: every channel is protobuf with a self-contained schema
(a FileDescriptorSet, MCAP's protobuf profile), and every message decodes against its own schema
with nothing left over, as a viewer reads it. The decoder here is the official protobuf library
fed only what the file holds."""

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.unknown_fields import UnknownFieldSet
from mcap.reader import make_reader

from tests.conftest import recorded_episode


def message_class(schema):
    """What a viewer builds from a channel's schema record: every file of the set, no other source."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    while pending:  # add each file after its dependencies; a missing one never resolves
        ready = [f for f in pending if all(pool_has(pool, d) for d in f.dependency)]
        assert ready, f"{schema.name}: dependencies missing from the schema: {[list(f.dependency) for f in pending]}"
        for f in ready:
            pool.Add(f)
            pending.remove(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def pool_has(pool, name):
    try:
        pool.FindFileByName(name)
        return True
    except KeyError:
        return False


def unknown(msg) -> int:
    """Fields in the bytes that the schema does not name, at any depth."""
    n = len(UnknownFieldSet(msg))
    for fd, value in msg.ListFields():
        if fd.message_type is not None:
            n += sum(unknown(m) for m in value) if fd.is_repeated else unknown(value)
    return n


def read_as_a_viewer(path):
    """{topic: (schema name, message class, [decoded messages])}; every message decodes with no
    unknown fields and re-encodes to the same bytes (canonical protobuf, as foxglove-sdk writes it)."""
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert (schema.encoding, channel.message_encoding) == ("protobuf", "protobuf"), channel.topic
            out[channel.topic] = (schema.name, message_class(schema), [])
        for _, channel, message in reader.iter_messages():
            name, cls, messages = out[channel.topic]
            decoded = cls.FromString(message.data)
            assert unknown(decoded) == 0, channel.topic
            assert decoded.SerializeToString(deterministic=True) == message.data, channel.topic
            messages.append(decoded)
    return out


@pytest.mark.parametrize("plant_name", ["mujoco", "full", "paper"])
def test_every_channel_of_a_log_is_what_a_viewer_accepts(tmp_path, plant_name):
    path = tmp_path / f"{plant_name}.mcap"
    ep = recorded_episode(path, plant_name=plant_name, duration=0.5, log_rate=100.0)
    channels = read_as_a_viewer(path)
    assert all(messages for _, _, messages in channels.values())
    # The official Foxglove types: one FrameTransforms per logged step, the scene once.
    assert channels["/tf"][0] == "foxglove.FrameTransforms" and channels["/scene"][0] == "foxglove.SceneUpdate"
    tf = channels["/tf"][2]
    assert len(tf) == ep.n // 10 and len(channels["/scene"][2]) == 1
    assert [t.child_frame_id for t in tf[-1].transforms] == ["pendulum", "wheel_left", "wheel_right"]
    body = [m.transforms[0] for m in tf]
    # FrameTransform stamps (what Foxglove plays transforms back by) are the simulated time.
    stamps = np.array([b.timestamp.seconds + b.timestamp.nanos * 1e-9 for b in body])
    np.testing.assert_allclose(stamps, np.arange(len(tf)) * 0.01, atol=1e-12)
    assert all(0 <= b.timestamp.nanos < 1_000_000_000 for b in body)
    np.testing.assert_array_equal(
        [[b.translation.x, b.translation.y, b.translation.z] for b in body], ep.qpos[::10, :3]
    )
    np.testing.assert_array_equal(  # Foxglove's quaternion is (x, y, z, w); MuJoCo's is (w, x, y, z)
        [[b.rotation.w, b.rotation.x, b.rotation.y, b.rotation.z] for b in body], ep.qpos[::10, 3:7]
    )
    # The estimates carry their names, so a viewer can plot each one.
    adaptation = channels["/adaptation"][2]
    assert [f.name for f in adaptation[0].estimates.DESCRIPTOR.fields] == list(ep.estimate_names)
    np.testing.assert_array_equal(
        [[getattr(m.estimates, k) for k in ep.estimate_names] for m in adaptation], ep.estimates[::10]
    )
    # Contact forces exist only where contact is modelled.
    assert ("/contact" in channels) == (plant_name == "mujoco")
    # The scene is the robot of models/wip.xml, each primitive in its body's frame: the 0.2 x 0.5 x
    # 0.8 m box 0.4 m above the axle, and per wheel a disc of 0.4 m diameter, 5 cm thick.
    (scene,) = channels["/scene"][2]
    by_frame = {}
    for e in scene.entities:
        assert e.frame_locked
        by_frame.setdefault(e.frame_id, []).append(e)
    (box,) = [c for e in by_frame["pendulum"] for c in e.cubes]
    assert (box.size.x, box.size.y, box.size.z) == pytest.approx((0.2, 0.5, 0.8))
    assert (box.pose.position.x, box.pose.position.y, box.pose.position.z) == pytest.approx((0.0, 0.0, 0.4))
    for wheel in ("wheel_left", "wheel_right"):
        (disc,) = [c for e in by_frame[wheel] for c in e.cylinders]
        assert (disc.size.x, disc.size.y, disc.size.z) == pytest.approx((0.4, 0.4, 0.05)), wheel


def test_validate_and_sweep_logs_too(tmp_path):
    from wipmj.cli import main

    v = [
        "validate",
        "--suite",
        "paper",
        "--duration",
        "1",
        "--log-rate",
        "20",
        "--jobs",
        "1",
        "--out",
        str(tmp_path / "v"),
    ]
    assert main(v) == 1  # 1 s is shorter than the 1.55 s the paper's law needs to converge: a check fails
    short = tmp_path / "short.toml"
    short.write_text('name = "short"\nduration_s = 1.0\n[initial]\nalpha_deg = 10.0\n')
    s = [
        "sweep",
        str(short),
        "--vary",
        "alpha0_deg=grid:5,10,2",
        "--worst",
        "1",
        "--jobs",
        "1",
        "--out",
        str(tmp_path / "s"),
    ]
    assert main(s) == 0
    logs = sorted((tmp_path / "v" / "logs").glob("*.mcap")) + sorted((tmp_path / "s" / "worst").glob("*.mcap"))
    assert len(logs) == 7  # 2 cases x 3 plants, and the worst sweep episode
    for path in logs:
        for topic, (_, _, messages) in read_as_a_viewer(path).items():
            assert messages, (path.name, topic)


def test_stamps_and_sensors_over_several_seconds(tmp_path):
    # Past 1 s the stamp's seconds count: sec, nsec = divmod(t in ns, 1e9) (Foxglove plays back by it).
    # Every sensor group of /sensors holds its columns of the sensor vector (docs/logging.md).
    path = tmp_path / "long.mcap"
    ep = recorded_episode(path, plant_name="mujoco", duration=2.5, log_rate=10.0)
    channels = read_as_a_viewer(path)
    stamps = [(m.transforms[0].timestamp.seconds, m.transforms[0].timestamp.nanos) for m in channels["/tf"][2]]
    assert stamps == [divmod(100_000_000 * k, 1_000_000_000) for k in range(25)]
    sensors = channels["/sensors"][2]
    groups = {"gyro": (0, 3), "quat": (3, 7), "enc_pos": (7, 9), "enc_vel": (9, 11), "accel": (11, 14)}
    for name, (a, b) in groups.items():
        np.testing.assert_array_equal([list(getattr(m, name)) for m in sensors], ep.sensors[::100, a:b], name)
    control = channels["/control"][2]
    np.testing.assert_array_equal([[m.saturated_l, m.saturated_r] for m in control], ep.saturated[::100])
    np.testing.assert_array_equal([[m.tau1, m.tau2] for m in control], ep.tau_generalized[::100])
