"""A plain install works: the wheel holds what the product reads and no tests; installed from it,
``ccrrt plan`` compiles on its first (cold) run and still plans within its budget, and
``ccrrt demo`` flies, from a folder that is not the source tree.

The installed copy is run with ``python -S`` and ``PYTHONPATH`` = the install folder + the
dependencies' site folders, so neither the source tree nor its editable install can be seen.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, dict]:
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "source"  # a copy: setuptools writes build/ into the tree it builds
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(
        ".git", "__pycache__", "build", "*.egg-info", ".pytest_cache", "ccrrt-demo"))  # fmt: skip
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation",
         "-w", str(tmp / "dist"), "-q"],
        capture_output=True, text=True, timeout=300, cwd=tmp,
    )  # fmt: skip
    assert build.returncode == 0, build.stdout + build.stderr
    (wheel,) = (tmp / "dist").glob("ccrrt-*.whl")
    site = tmp / "site"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--target", str(site), str(wheel),
         "-q"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert install.returncode == 0, install.stdout + install.stderr
    deps = [p for p in sys.path if p.endswith(("site-packages", "dist-packages"))]
    env = {"PYTHONPATH": ":".join([str(site), *deps]), "PATH": "/usr/bin:/bin",
           "HOME": str(tmp), "MPLBACKEND": "Agg"}  # fmt: skip
    return wheel, env


def test_the_wheel_holds_the_product_and_its_data_and_no_tests(installed):
    wheel, _ = installed
    names = zipfile.ZipFile(wheel).namelist()
    assert "sitl_tests/sim/scenarios/demo_crossing.json" in names
    models = "sitl_tests/sim/encounters/models/"
    assert {models + f for f in ("uncor_1200only_rotorcraft_v1p2.txt", "LICENSE", "NOTICE",
                                 "uncor_1200exclude_fwse_v1p2.txt")} <= set(names)  # fmt: skip
    assert "companion/cli.py" in names and "planner/rrt.py" in names
    assert not [n for n in names if Path(n).name.startswith(("test_", "conftest"))]
    assert not [n for n in names if n.startswith("tests/")]


def test_installed_plan_compiles_first_then_plans_and_the_demo_flies(installed, tmp_path):
    _, env = installed
    run = tmp_path / "run"
    run.mkdir()

    def ccrrt(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-S", "-m", "companion.cli", *args], cwd=run,
                              env=env, capture_output=True, text=True, timeout=600)  # fmt: skip

    probe = "import companion, sitl_tests.sim; print(companion.__file__, sitl_tests.sim.__file__)"
    where = subprocess.run([sys.executable, "-S", "-c", probe], cwd=run, env=env,
                           capture_output=True, text=True)  # fmt: skip
    assert str(REPO) not in where.stdout, "the source tree is visible"
    # A cold first run (the installed copy has no numba cache yet).
    plan = ccrrt("plan", "--scenario", "paper", "--algorithm", "rrtstar", "--seed", "1",
                 "--time-budget", "1")  # fmt: skip
    assert plan.returncode == 0, plan.stdout + plan.stderr
    assert "compiling the planner's kernels" in plan.stderr
    assert "planner kernels ready in" in plan.stderr
    demo = ccrrt("demo", "--scenario", "empty", "--headless", "--json", "demo.json",
                 "--plot", "demo.png")  # fmt: skip
    assert demo.returncode == 0, demo.stdout + demo.stderr
    assert json.loads((run / "demo.json").read_text())["reached_goal"]
    assert (run / "demo.png").stat().st_size > 10_000
