"""Bad input, tried systematically (hypothesis): one-line errors and exit code 2, never a traceback."""

import contextlib
import io
import json
import string

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.conftest import recorded_episode
from wipmj import scenario
from wipmj.cli import main
from wipmj.logs.mcaplog import MAGIC
from wipmj.robot import model

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

keys = st.sampled_from(
    [
        "duration_s",
        "name",
        "description",
        "alpha_deg",
        "theta_rad",
        "v_m_s",
        "seed",
        "c3",
        "bounds",
        "mode",
        "wheel",
        "periods",
        "t_s",
        "force_n",
        "friction",
        "bogus",
        "ä",
    ]
)
sections = st.sampled_from(
    [
        "",
        "initial",
        "reference",
        "run",
        "sensors",
        "ground",
        "payload",
        "push",
        "controller",
        "sensor_fault",
        "motor_fault",
        "actuator_delay",
        "kick",
        "obstacle",
        "wind",
    ]
)
values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
    st.booleans(),
    st.text(alphabet=string.ascii_letters + " _-", max_size=8),
    st.lists(st.integers(0, 3), max_size=3),
)


def toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else "-inf" if v == float("-inf") else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(map(str, v)) + "]"
    return str(v)


@st.composite
def toml_docs(draw):
    doc = {}
    for _ in range(draw(st.integers(0, 6))):
        doc.setdefault(draw(sections), {})[draw(keys)] = draw(values)
    lines = [f"{k} = {toml_value(v)}" for k, v in doc.pop("", {}).items()]
    for sec, table in doc.items():
        lines.append(f"[{sec}]")
        lines += [f"{k} = {toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


@settings(max_examples=400, deadline=None)
@given(toml_docs())
def test_scenario_parse_accepts_or_names_the_problem(text):
    try:
        scenario.parse(text, "gen.toml")
    except scenario.ScenarioError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("gen.toml")


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_as_scenario_text(data):
    try:
        scenario.parse(data.decode("utf-8", errors="replace"), "bytes.toml")
    except scenario.ScenarioError:
        pass


@FAST
@given(text=toml_docs())
def test_run_with_generated_scenario_files(tmp_path_factory, text, capsys):
    path = tmp_path_factory.mktemp("s") / "gen.toml"
    path.write_text(text)
    code = main(["run", str(path), "--plant", "full", "--duration", "0.01"])
    err = capsys.readouterr().err.strip()
    assert code in (0, 1, 2)
    if code == 2:
        assert len(err.splitlines()) == 1 and "Traceback" not in err


options = st.sampled_from(
    [
        "--plant",
        "--controller",
        "--model",
        "--json",
        "--plot",
        "--mcap",
        "--log-rate",
        "--rrd",
        "--duration",
        "--states",
        "--seed",
        "--rerun-connect",
        "--nope",
    ]
)
words = st.one_of(
    st.sampled_from(
        ["paper", "full", "mujoco", "lqr", "-1", "0", "nan", "1e9", "/nonexistent/x", "", "backstepping", "x.toml"]
    ),
    st.text(alphabet=string.printable, max_size=6),
)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """Where generated command lines run: `--mcap backstepping` writes a file named backstepping."""
    return tmp_path_factory.mktemp("cwd")


@FAST
@given(
    cmd=st.sampled_from(["run", "model-check", "inspect", "replay", "validate", "sweep", "bench", "fly"]),
    rest=st.lists(st.one_of(options, words), max_size=5),
)
def test_generated_command_lines(cmd, rest, capsys, scratch):
    argv = [cmd, *rest]
    if cmd == "run":
        argv += ["--duration", "0.01"] if "--duration" not in rest else []
    if cmd == "model-check":
        argv += ["--states", "1"]
    if cmd in ("validate", "sweep", "bench"):
        argv += ["--jobs", "0"] if cmd != "bench" else ["--repeats", "0"]  # only their input checks run
    try:
        with contextlib.chdir(scratch):  # never into the checkout
            code = main(argv)
    except SystemExit as exc:  # argparse: usage errors exit 2, --help 0
        code = exc.code
    assert code in (0, 1, 2)
    err = capsys.readouterr().err
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("l") / "small.mcap"
    recorded_episode(path, plant_name="full", duration=0.3, log_rate=100.0)
    return str(path)  # a path, not the bytes: hypothesis prints its arguments on failure


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    kind=st.sampled_from(["random", "magic+random", "truncated", "corrupted"]),
    data=st.binary(max_size=300),
    frac=st.floats(0.0, 1.0),
)
def test_damaged_logs_for_inspect_and_replay(small_log, tmp_path_factory, kind, data, frac, capsys):
    path = tmp_path_factory.mktemp("m") / "x.mcap"
    log_bytes = open(small_log, "rb").read()
    if kind == "random":
        blob = data
    elif kind == "magic+random":
        blob = MAGIC + data
    elif kind == "truncated":
        blob = log_bytes[: int(frac * len(log_bytes))]
    else:
        i = int(frac * (len(log_bytes) - 1))
        blob = log_bytes[:i] + bytes([log_bytes[i] ^ 0xFF]) + log_bytes[i + 1 :]
    path.write_bytes(blob)
    for argv in (["inspect", str(path)], ["replay", str(path), "--rrd", str(path.with_suffix(".rrd"))]):
        code = main(argv)
        err = capsys.readouterr().err.strip()
        assert code in (0, 2)
        if code == 2:
            assert len(err.splitlines()) == 1


REQUIRED = [
    ("body", model.BODY),
    ("joint", model.FREE_JOINT),
    ("site", "imu"),
    *[("body", w) for w in model.WHEELS],
    *[("joint", w) for w in model.WHEELS],
    *[("actuator", a) for a in model.ACTUATORS],
    *[("sensor", s) for s in model.SENSORS],
]


@pytest.mark.parametrize("kind, name", REQUIRED)
def test_mjcf_missing_each_required_name(tmp_path, kind, name, capsys):
    from tests.conftest import variant_xml

    xml = variant_xml()
    if kind == "joint" and name == model.FREE_JOINT:
        xml = xml.replace('<freejoint name="root"/>', '<freejoint name="base"/>')
    elif kind == "body" and name == model.BODY:
        xml = xml.replace('name="pendulum"', 'name="torso"')
    elif kind == "site":
        xml = (
            xml.replace('<site name="imu"', '<site name="imu2"')
            .replace('site="imu"', 'site="imu2"')
            .replace('objname="imu"', 'objname="imu2"')
        )
    elif kind == "body":
        xml = xml.replace(f'<body name="{name}"', f'<body name="{name}_x"')
    elif kind == "joint":
        xml = xml.replace(f'<joint name="{name}"', f'<joint name="{name}_x"').replace(
            f'joint="{name}"', f'joint="{name}_x"'
        )
    else:
        xml = xml.replace(f'name="{name}"', f'name="{name}_x"')
    path = tmp_path / "m.xml"
    path.write_text(xml)
    assert main(["model-check", "--model", str(path), "--states", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"'{name}'" in err and len(err.splitlines()) == 1


def test_foreign_and_empty_streams_are_not_logs(tmp_path):
    from mcap.writer import Writer

    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    w.finish()
    (tmp_path / "f.mcap").write_bytes(buf.getvalue())
    assert main(["inspect", str(tmp_path / "f.mcap")]) == 2
