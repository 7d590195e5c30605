"""The wheel ships agents/, assets/ and scenarios/, and works outside the checkout."""

import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation", "-w", str(out), str(ROOT)],
        check=True, capture_output=True,
    )
    (path,) = out.glob("iso_mj-*.whl")
    return path


def test_wheel_holds_the_data_folders(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for shipped in ("agents", "assets", "scenarios"):
        for file in (ROOT / shipped).glob("*.*"):
            if file.suffix in (".xml", ".yaml", ".stl", ".obj"):
                assert f"iso_mj/{shipped}/{file.name}" in names, file


def test_wheel_holds_every_module(wheel):
    """Every module of the checkout ships (pyproject lists the packages by hand: one left out,
    as iso_mj.rollout once was, breaks only an installed copy)."""
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [str(p.relative_to(ROOT)) for p in (ROOT / "iso_mj").rglob("*.py") if str(p.relative_to(ROOT)) not in names]
    assert not missing, f"not in the wheel (add their package to pyproject.toml): {missing}"


def test_installed_wheel_runs_outside_the_checkout(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()
    # The dependencies come from this interpreter's site-packages (a plain path entry, so
    # the checkout's editable-install hook is not loaded); iso_mj itself from the wheel.
    Path(purelib, "deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet", "--no-deps", str(wheel)],
        check=True, capture_output=True,
    )
    script = (
        "import iso_mj, pathlib; "
        "assert 'venv' in iso_mj.__file__, iso_mj.__file__; "
        "env = iso_mj.make_env('navigation', n_agents=2); env.reset(seed=0); "
        "env.step({a: 1 for a in env.agents}); print('ok', env.name)"
    )
    result = subprocess.run([str(python), "-c", script], cwd=tmp_path, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "ok navigation_v0" in result.stdout


def _locked() -> dict[str, tuple[str, list[str]]]:
    """{name: (version, hashes)} from requirements.lock."""
    import re

    pins: dict[str, tuple[str, list[str]]] = {}
    name = None
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        if m := re.match(r"^([A-Za-z0-9_.\-]+)==(\S+)", line):
            name = re.sub(r"[-_.]+", "-", m.group(1)).lower()
            pins[name] = (m.group(2), [])
        elif name and (h := re.search(r"--hash=sha256:([0-9a-f]{64})", line)):
            pins[name][1].append(h.group(1))
    return pins


def test_the_lock_pins_every_dependency_with_hashes_and_the_cpu_torch():
    import re
    import tomllib

    locked = _locked()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = project["dependencies"] + project["optional-dependencies"]["dev"]
    for requirement in wanted:
        name = re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9_.\-]+", requirement).group(0)).lower()
        assert name in locked, f"{name} (from pyproject.toml) is not in requirements.lock"
    assert all(hashes for _, hashes in locked.values()), "every locked file needs a hash"
    assert locked["torch"][0].endswith("+cpu"), "the lock must hold torch's CPU build"
    assert not any(name.startswith("nvidia-") for name in locked), "a CUDA dependency crept into the lock"


@pytest.mark.skipif(bool(__import__("os").environ.get("ISO_MJ_UNLOCKED")),
                    reason="make test-latest runs the suite on the newest versions, off the lock on purpose")
def test_the_installed_environment_is_the_lock():
    """What `make test` installs is exactly what the lock says (a drifted venv fails here)."""
    from importlib import metadata

    for name, (version, _) in _locked().items():
        try:
            installed = metadata.version(name)
        except metadata.PackageNotFoundError:
            pytest.fail(f"{name}=={version} is locked but not installed")
        assert installed == version, f"{name}: installed {installed}, locked {version}"
