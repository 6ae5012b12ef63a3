"""Logs open in Foxglove-family viewers: every embedded schema follows their parsers' rules
(../shared/VIEWER-NOTES.md), and every message decodes against its schema, as a viewer reads it."""

import json

import jsonschema
import pytest
from mcap.reader import make_reader

from tests.conftest import recorded_episode


def viewer_problems(schema: dict, where: str = "$") -> list[str]:
    """What Lichtblick's and Foxglove Studio 1.48's JSON-schema parsers reject or cannot type."""
    problems = []
    kind = schema.get("type")
    if isinstance(kind, list):
        problems.append(f"{where}: more than one type {kind}")
    if kind == "object" and not schema.get("properties"):
        problems.append(f"{where}: object without properties")
    if kind == "array" and "items" not in schema:
        problems.append(f"{where}: array without items")
    for name, sub in schema.get("properties", {}).items():
        problems += viewer_problems(sub, f"{where}.{name}")
    if isinstance(schema.get("items"), dict):
        problems += viewer_problems(schema["items"], f"{where}[]")
    for alternative in schema.get("oneOf", []):
        problems += viewer_problems(alternative, f"{where}|")
    return problems


def read_as_a_viewer(path):
    """{topic: (schema name, schema, [decoded messages])}, every message validated against its schema."""
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json"), channel.topic
            out[channel.topic] = (schema.name, json.loads(schema.data), [])
        for _, channel, message in reader.iter_messages():
            name, schema, messages = out[channel.topic]
            decoded = json.loads(message.data)
            jsonschema.validate(decoded, schema)
            messages.append(decoded)
    return out


@pytest.mark.parametrize("plant_name", ["mujoco", "full", "paper"])
def test_every_channel_of_a_log_is_what_a_viewer_accepts(tmp_path, plant_name):
    path = tmp_path / f"{plant_name}.mcap"
    ep = recorded_episode(path, plant_name=plant_name, duration=0.5, log_rate=100.0)
    channels = read_as_a_viewer(path)
    for topic, (name, schema, messages) in channels.items():
        assert viewer_problems(schema) == [], (topic, name)
        assert messages, topic
    # The official Foxglove types, with their official schemas.
    assert channels["/tf"][0] == "foxglove.FrameTransform" and channels["/scene"][0] == "foxglove.SceneUpdate"
    assert channels["/tf"][1]["properties"]["translation"]["properties"].keys() == {"x", "y", "z"}
    # The estimates carry their names, so a viewer can plot each one.
    estimates = channels["/adaptation"][1]["properties"]["estimates"]["properties"]
    assert list(estimates) == list(ep.estimate_names)
    # Contact forces exist only where contact is modelled (no nulls on the analytic plants).
    assert ("/contact" in channels) == (plant_name == "mujoco")


def test_the_viewer_rules_catch_what_the_viewers_reject():
    assert viewer_problems({"type": "object"}) == ["$: object without properties"]
    assert viewer_problems({"type": "object", "properties": {"a": {"type": "array"}}}) == ["$.a: array without items"]
    assert viewer_problems({"type": "object", "properties": {"a": {"type": ["number", "null"]}}})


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
        for topic, (_, schema, messages) in read_as_a_viewer(path).items():
            assert viewer_problems(schema) == [] and messages, (path.name, topic)
