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
