"""The benchmark as an installed wheel, outside the clone: configs by name from any folder,
version and py.typed in the package."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from hgrail_bench.cli.main import main
from hgrail_bench.errors import UserError
from hgrail_bench.harness.shipped import resolve_config, shipped_configs

ROOT = Path(__file__).resolve().parents[1]


def test_a_shipped_config_is_found_by_name_and_a_path_still_works(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # an empty folder: no configs/ here
    assert resolve_config("quickstart") == shipped_configs() / "quickstart.yaml"
    assert (shipped_configs() / "suites" / "random-test.yaml").is_file()
    mine = tmp_path / "mine.yaml"
    mine.write_text("systems: {oracle: {}}\n")
    assert resolve_config("mine.yaml") == Path("mine.yaml")  # a file here wins over a name
    assert resolve_config(str(mine)) == mine
    with pytest.raises(UserError, match=r"'nosuch' is neither a file nor a shipped config .*exp1"):
        resolve_config("nosuch")
    out = tmp_path / "q"
    argv = ["run", "quickstart", "--out", str(out), "--epochs", "2", "--seeds", "1"]
    assert main([*argv, "--systems", "oracle", "--workers", "1", "--quiet"]) == 0
    assert (out / "raw" / "oracle" / "seed_000.json").is_file()


@pytest.mark.slow
def test_the_built_wheel_runs_the_quickstart_from_an_empty_folder(tmp_path: Path) -> None:
    """Builds the wheel (offline: no build isolation), installs it without dependencies into a
    fresh venv that borrows this environment's installed packages (a .pth file), and runs
    ``hgrail-bench run quickstart`` from an empty folder."""
    dist = tmp_path / "dist"
    pip = [sys.executable, "-m", "pip"]
    subprocess.run(
        [*pip, "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q", "-w", str(dist)],
        check=True,
        capture_output=True,
    )
    (wheel,) = dist.glob("hgrail_bench-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    packages = ("py.typed", "configs/quickstart.yaml", "configs/suites/random-test.yaml")
    for packaged in (*packages, "envs/camera_model.json"):  # the twin's fitted camera model
        assert f"hgrail_bench/{packaged}" in names
    venv = tmp_path / "venv"
    subprocess.run([sys._base_executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    (Path(site) / "_borrowed_dependencies.pth").write_text(sysconfig.get_paths()["purelib"])
    install = [*pip, "--python", str(python), "install", "-q", "--no-deps", "--no-index"]
    subprocess.run([*install, str(wheel)], check=True, capture_output=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    done = subprocess.run(
        [venv / "bin" / "hgrail-bench", "run", "quickstart", "--quiet"],
        cwd=empty,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "runs/quickstart: 40 epochs, evaluation every 10" in done.stdout
    assert "│ oracle │     2 │ 1.00 [1.00, 1.00]" in done.stdout
    where = subprocess.run(
        [python, "-c", "import hgrail_bench.harness.shipped as s; print(s.shipped_configs())"],
        cwd=empty,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    assert where.strip().startswith(site)  # the wheel's own configs, not the clone's
    version = subprocess.run(
        [venv / "bin" / "hgrail-bench", "--version"], capture_output=True, text=True, check=True
    )
    assert version.stdout.startswith("hgrail-bench 0.2.0")


def test_every_subpackage_is_listed_for_the_wheel() -> None:
    """setuptools installs only the packages pyproject.toml lists (the strict editable
    install too): a new subpackage left out imports from a checkout and fails installed."""
    import tomllib

    root = Path(__file__).resolve().parents[1]
    setuptools = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(setuptools["packages"])
    folders = {"hgrail_bench": root / "hgrail_bench"}
    folders |= {f"hgrail_bench.{name}": root / name for name in ("envs", "agents")}
    found = set()
    for package, folder in folders.items():
        for init in folder.rglob("__init__.py"):
            parts = init.parent.relative_to(folder).parts
            if parts[:1] in (("envs",), ("agents",)) or "__pycache__" in parts:
                continue  # the symlinked wings, walked as their own folders
            found.add(".".join((package, *parts)))
    assert found <= listed, sorted(found - listed)
