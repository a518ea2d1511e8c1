"""The built wheel works outside the checkout: package data, entry point, every main command.

The fast test installs the wheel (without dependencies) into a fresh venv that borrows the test
environment's third-party packages through a ``site.addsitedir`` .pth file, and runs the commands
from a directory outside the repository; it asserts that p3dof and solvers are imported from the
fresh venv, not from the checkout. The slow test installs the wheel with its dependencies from the
package index into a fresh venv (``make test-slow``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--outdir", str(out), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    (whl,) = out.glob("p3dof-*.whl")
    return whl


def _venv(path: Path, borrow: bool) -> Path:
    venv.EnvBuilder(with_pip=True, clear=True).create(path)
    py = path / "bin" / "python"
    if borrow:
        site = subprocess.run(
            [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        here = sysconfig.get_paths()["purelib"]
        # appended after the venv's own site-packages: the wheel's p3dof/solvers come first
        Path(site, "zz_borrow_test_deps.pth").write_text(f"import site; site.addsitedir({here!r})\n")
    return py


def _check_commands(py: Path, work: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    bindir = py.parent

    def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
        r = subprocess.run(args, cwd=work, env=env, capture_output=True, text=True, timeout=timeout)
        assert r.returncode == 0, f"{args}: {r.stdout}\n{r.stderr}"
        assert "Traceback" not in r.stderr, r.stderr
        return r

    r = run(str(py), "-c", "import p3dof, solvers; print(p3dof.__file__); print(solvers.__file__)")
    for line in r.stdout.split():
        assert Path(line).resolve().is_relative_to(py.parent.parent.resolve()), line  # not the checkout
    p3 = str(bindir / "p3dof")
    s = json.loads(run(p3, "demo", "--duration", "5", "--out", "demo", "--json").stdout)
    assert s["limit_violations"] == 0 and (work / "demo" / "fig7_motor_angles.png").stat().st_size > 10_000
    assert s["torque"]["verdict"] and (work / "demo" / "torque.png").exists()  # the dynamics from the wheel
    sz = json.loads(run(p3, "size", "sample", "--duration", "3", "--json").stdout)
    assert len(sz["motors"]) == 3
    d = json.loads(run(p3, "design", "--candidates", "16", "--best", "1", "--out", "design", "--json").stdout)
    assert d["candidates"] == 16 and (work / "design" / "pareto.png").exists()
    urdf = run(p3, "urdf").stdout
    assert '<constraint name="loop2"' in urdf
    ws = json.loads(run(p3, "workspace", "--out", "ws", "--json").stdout)
    assert ws["heave_up_mm"] > 60 and (work / "ws" / "workspace.png").exists()
    sc = json.loads(run(p3, "scene", "--out", "scene", "--json").stdout)
    assert len(sc["poses"]) == 8 and sc["max_dC_m"] < 1e-9
    assert (work / "scene" / "reference_poses.html").stat().st_size > 10_000
    assert (work / "demo" / "replay.html").stat().st_size > 500_000  # meshcat's viewer inlined
    # the live view serves its page and assets from the installed wheel
    view = subprocess.Popen(
        [p3, "view", "demo", "--view", "0", "--duration", "20"], cwd=work, env=env, stderr=subprocess.PIPE, text=True
    )
    try:
        url = None
        assert view.stderr is not None
        for line in view.stderr:
            if "view: http://" in line:
                url = line.split("view: ", 1)[1].split()[0]
                break
        assert url, "no URL printed"
        import urllib.request

        for path in ("", "static/app.js", "static/vendor/uPlot.iife.min.js", "static/meshcat/main.min.js"):
            with urllib.request.urlopen(url + path, timeout=10) as resp:
                assert resp.status == 200 and len(resp.read()) > 1000, path
        with urllib.request.urlopen(url + "api/status", timeout=10) as resp:
            assert json.loads(resp.read())["info"]["mode"] == "replay"
    finally:
        view.terminate()
        view.wait(timeout=10)
    r = run(str(py), "-m", "p3dof", "--version")
    assert "p3dof" in r.stdout


def test_wheel_contents(wheel):
    import zipfile

    names = set(zipfile.ZipFile(wheel).namelist())
    for f in (
        "p3dof/data/p3dof.urdf",
        "p3dof/data/reference_poses.yaml",
        "p3dof/data/sample_lap.csv.gz",
        "p3dof/data/default_profile.toml",
        "p3dof/data/meshes/meshes.json",
        "p3dof/data/meshes/crank.stl",
        "p3dof/data/meshes/base_link.stl",
        "p3dof/py.typed",
        "solvers/py.typed",
        "p3dof/view/static/index.html",
        "p3dof/view/static/app.js",
        "p3dof/view/static/vendor/uPlot.iife.min.js",
        "p3dof/view/static/vendor/uPlot.LICENSE",
    ):
        assert f in names, f
    meta = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("METADATA"))).decode()
    assert "License-Expression: MIT" in meta


def test_wheel_runs_outside_checkout(wheel, tmp_path):
    py = _venv(tmp_path / "venv", borrow=True)
    r = subprocess.run(
        [str(py), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    _check_commands(py, work)


@pytest.mark.slow
def test_wheel_with_dependencies_in_fresh_venv(wheel, tmp_path):
    py = _venv(tmp_path / "venv", borrow=False)
    r = subprocess.run(
        [str(py), "-m", "pip", "install", "-q", str(wheel)], capture_output=True, text=True, timeout=1800
    )
    assert r.returncode == 0, r.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    _check_commands(py, work)
