"""The compiled engine's disk cache: keyed on every compiled source wherever it lives, and private.

Numba checks only the timestamp of the file that defines a cached function; a cache that outlives
an edit of a function that one calls would run the old machine code (issue 29).
"""

import ast
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

import wipmj

TOP = Path(wipmj.__file__).resolve().parent.parent
# tau1 at the first step of the paper scenario on the paper plant, from each engine.
FIRST_TAU1 = """
import wipmj
from wipmj import catalog, scenario
from wipmj.robot import plants
from wipmj.loop.runner import run_episode
sc = scenario.replace_duration(scenario.load("paper"), 0.01)
taus = []
for engine in ("python", "compiled"):
    plant = plants.make_plant("paper", None, sc)
    ctrl = catalog.make_controller("backstepping", plant.params, sc.controller)
    taus.append(repr(float(run_episode(plant, ctrl, sc, engine=engine).tau_generalized[0, 0])))
print(wipmj.__file__, *taus)
"""


def _python(code: str, cwd: Path, **env: str) -> subprocess.CompletedProcess:
    """Run code in a fresh interpreter with env set over this one's (which has its own NUMBA_CACHE_DIR)."""
    base = {
        k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "WIPMJ_COMPILE_ANNOUNCED")
    }
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env={**base, **env}, capture_output=True, text=True, timeout=300
    )


def test_the_hashed_sources_are_every_module_the_engine_imports():
    """Every module of ours reachable from wipmj/loop/engine.py by module-level imports is in the hash."""
    seen, todo = set(), ["wipmj/loop/engine.py"]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for node in ast.parse((TOP / name).read_text()).body:  # module level only: what numba compiles in
            modules = []
            if isinstance(node, ast.ImportFrom) and node.module:
                modules = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                modules = [a.name for a in node.names]
            for module in modules:
                for candidate in (module.replace(".", "/") + ".py", module.replace(".", "/") + "/__init__.py"):
                    if candidate.split("/")[0] in ("wipmj", "controllers") and (TOP / candidate).exists():
                        todo.append(candidate)
                        if candidate.endswith(".py") and "/" in candidate and not candidate.endswith("__init__.py"):
                            package_init = candidate.rsplit("/", 1)[0] + "/__init__.py"
                            if package_init != "wipmj/__init__.py":
                                todo.append(package_init)
    assert seen - {"wipmj/__init__.py"} <= set(wipmj._COMPILED_SOURCES), sorted(seen - set(wipmj._COMPILED_SOURCES))


def test_a_given_cache_dir_is_the_parent_of_the_keyed_one(tmp_path):
    r = _python("import os, wipmj; print(os.environ['NUMBA_CACHE_DIR'])", tmp_path, NUMBA_CACHE_DIR=str(tmp_path / "c"))
    path = Path(r.stdout.strip())
    assert r.returncode == 0 and r.stderr == ""
    assert path.parent == tmp_path / "c" and path.name == wipmj._sources_digest() and len(path.name) == 16
    assert stat.S_IMODE(path.stat().st_mode) & 0o077 == 0  # created private
    # A worker inherits the keyed path and keeps it (no second level of hashing).
    again = _python("import os, wipmj; print(os.environ['NUMBA_CACHE_DIR'])", tmp_path, NUMBA_CACHE_DIR=str(path))
    assert again.stdout.strip() == str(path)


def test_a_cache_others_can_write_is_refused_in_one_line(tmp_path):
    shared = tmp_path / "shared" / wipmj._sources_digest()
    shared.mkdir(parents=True)
    shared.chmod(0o777)  # anyone could put a crafted index pickle here
    for env in ({"NUMBA_CACHE_DIR": str(tmp_path / "shared")}, {"XDG_CACHE_HOME": str(tmp_path / "x")}):
        if "XDG_CACHE_HOME" in env:
            shared = tmp_path / "x" / "wipmj" / "numba" / wipmj._sources_digest()
            shared.mkdir(parents=True)
            shared.chmod(0o775)  # group-writable
        r = _python("import os, wipmj; print(os.environ['NUMBA_CACHE_DIR'])", tmp_path, **env)
        used = Path(r.stdout.strip())
        assert r.returncode == 0 and used != shared and used.name == wipmj._sources_digest()
        assert stat.S_IMODE(used.stat().st_mode) == 0o700 and used.stat().st_uid == os.geteuid()
        assert len(r.stderr.splitlines()) == 1 and str(shared) in r.stderr and "not a private directory" in r.stderr


@pytest.mark.slow
def test_an_edited_law_is_compiled_anew_under_a_fixed_NUMBA_CACHE_DIR(tmp_path):
    """With NUMBA_CACHE_DIR set, a sign changed in a compiled law (laws.py, not engine.py) reaches both engines."""
    src = tmp_path / "src"
    for package in ("wipmj", "controllers", "models"):
        shutil.copytree(TOP / package, src / package, ignore=shutil.ignore_patterns("__pycache__"))
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(src)}
    before = _python(FIRST_TAU1, tmp_path, **env)
    assert before.returncode == 0, before.stderr
    assert before.stderr.count("wipmj: compiling the simulation engine") == 1  # said once, when it compiles
    where, python_before, compiled_before = before.stdout.split()
    assert Path(where).is_relative_to(src) and python_before == compiled_before
    laws = src / "controllers" / "laws.py"
    line = "tau_bar1 = -c2 * z2 - z1 + ref_theta[2] + alpha1_dot  # (27)"
    assert line in laws.read_text()
    laws.write_text(laws.read_text().replace(line, line.replace("- z1 +", "+ z1 +")))
    after = _python(FIRST_TAU1, tmp_path, **env)
    assert after.returncode == 0, after.stderr
    assert after.stderr.count("wipmj: compiling the simulation engine") == 1  # the edit: compiled anew
    again = _python(FIRST_TAU1, tmp_path, **env)
    assert again.stdout == after.stdout and "compiling" not in again.stderr  # loaded from the cache
    _, python_after, compiled_after = after.stdout.split()
    assert python_after != python_before  # the edit matters at the first step (z1 = -0.1 rad there)
    assert compiled_after == python_after


def test_the_key_is_of_the_sources_and_any_given_directory_is_only_a_parent(tmp_path):
    src = tmp_path / "src"
    for package in ("wipmj", "controllers", "models"):
        shutil.copytree(TOP / package, src / package, ignore=shutil.ignore_patterns("__pycache__"))
    show = "import os, wipmj; print(wipmj._sources_digest(), os.environ['NUMBA_CACHE_DIR'])"
    for name in ("0", "zz"):  # a given directory's own name is never taken for a key, whatever it sorts as
        r = _python(show, tmp_path, PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(tmp_path / name))
        key, used = r.stdout.split()
        assert key == wipmj._sources_digest() and Path(used) == tmp_path / name / key
    laws = src / "controllers" / "laws.py"
    laws.write_text(laws.read_text() + "\n# an edit\n")
    edited, _ = _python(show, tmp_path, PYTHONPATH=str(src)).stdout.split()
    assert edited != wipmj._sources_digest()


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a directory to another user needs root")
def test_a_cache_or_its_parent_owned_by_another_user_is_refused(tmp_path):
    for owner in ("cache", "parent"):
        parent = tmp_path / owner / "parent"
        cache = parent / wipmj._sources_digest()
        cache.mkdir(parents=True, mode=0o700)
        os.chown(cache if owner == "cache" else parent, 1, 1)  # uid 1 (daemon): not us, not root
        r = _python("import os, wipmj; print(os.environ['NUMBA_CACHE_DIR'])", tmp_path, NUMBA_CACHE_DIR=str(parent))
        assert Path(r.stdout.strip()) != cache and "not a private directory" in r.stderr, owner


NOTICE = "wipmj: compiling the simulation engine"
ANNOUNCE_IN_WORKERS = """
from wipmj.loop import engine
from wipmj.studies import workers
with workers.executor(2) as pool:  # the parent says it here, once; each worker asks again
    print(sum(f.result() is None for f in [pool.submit(engine.announce_compilation) for _ in range(4)]))
"""


def test_a_study_says_it_compiles_once_before_its_workers_do(tmp_path):
    """A cold cache: the notice once, from the parent as the pool starts, not once per worker."""
    r = _python(ANNOUNCE_IN_WORKERS, tmp_path, NUMBA_CACHE_DIR=str(tmp_path / "cold"))
    assert r.returncode == 0 and r.stdout.split() == ["4"], r.stderr
    assert r.stderr.count(NOTICE) == 1


ANNOUNCE_BEFORE_THE_PLANT = """
import sys, wipmj
from wipmj import assembly, scenario
from wipmj.robot import plants
wipmj.numba_holds = lambda *a: False  # as after install: nothing compiled yet
real = plants.make_plant
plants.make_plant = lambda *a, **k: (sys.stderr.write("building the plant\\n"), real(*a, **k))[1]
for _ in range(2):
    assembly.build("paper", None, "backstepping", scenario.load("paper"))
"""


def test_a_cold_cache_is_said_before_the_first_plant_is_built(tmp_path):
    """run, roa, identify, benchmark and every study build their episodes through assembly.build:
    the notice comes first, once, before anything compiles (the plant's static settle does)."""
    r = _python(ANNOUNCE_BEFORE_THE_PLANT, tmp_path, NUMBA_CACHE_DIR=os.environ["NUMBA_CACHE_DIR"])
    assert r.returncode == 0, r.stderr
    assert r.stderr.count(NOTICE) == 1 and r.stderr.index(NOTICE) < r.stderr.index("building the plant"), r.stderr


def test_another_checkouts_cache_entry_is_not_this_ones(tmp_path):
    """numba keys its index by the source's path: a clone elsewhere shares the digest directory
    (the same sources) but not the entry, so it compiles, and must say so."""
    from wipmj import catalog, scenario
    from wipmj.loop.runner import run_episode
    from wipmj.robot import plants

    sc = scenario.replace_duration(scenario.load("paper"), 0.01)
    plant = plants.make_plant("paper", None, sc)
    run_episode(plant, catalog.make_controller("backstepping", plant.params), sc)  # this checkout's entry
    held = ("import os, wipmj; from wipmj.loop import engine; print(os.environ['NUMBA_CACHE_DIR'], "
            "wipmj.numba_holds(engine._run_block_compiled, '*'))")  # fmt: skip
    here = _python(held, tmp_path, NUMBA_CACHE_DIR=os.environ["NUMBA_CACHE_DIR"])
    for package in ("wipmj", "controllers", "models"):
        shutil.copytree(TOP / package, tmp_path / "clone" / package, symlinks=True,
                        ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    there = _python(held, tmp_path, NUMBA_CACHE_DIR=os.environ["NUMBA_CACHE_DIR"], PYTHONPATH=str(tmp_path / "clone"))
    (cache_here, held_here), (cache_there, held_there) = here.stdout.split(), there.stdout.split()
    assert cache_here == cache_there  # one digest directory, holding this checkout's entry ...
    assert (held_here, held_there) == ("True", "False")  # ... which is not the clone's
