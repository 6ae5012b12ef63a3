"""The install as a new user meets it: working from the folder that holds the clone (a folder named
wipmj in the working directory) still imports the installed package, not the clone's root."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_a_folder_named_wipmj_in_the_working_directory_does_not_shadow_the_install(tmp_path):
    (tmp_path / "wipmj").symlink_to(ROOT, target_is_directory=True)  # as `git clone … wipmj` leaves it
    code = "import wipmj, wipmj.gym_env, controllers; print(wipmj.__file__); print(wipmj.__version__)"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr.strip().splitlines()[-1:]
    file, version = r.stdout.split()
    assert Path(file).name == "__init__.py" and Path(file).parent.name == "wipmj" and version[0].isdigit()


def test_the_packaged_model_is_the_one_at_the_top_of_the_checkout():
    from wipmj.robot import model

    assert (ROOT / "wipmj" / "models").resolve() == (ROOT / "models").resolve()  # one file, not a copy
    assert model.DEFAULT_MODEL.resolve() == (ROOT / "models" / "wip.xml").resolve()
