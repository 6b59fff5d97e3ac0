"""Growing a run directory's seeds in place: a rerun asking for more seeds keeps the finished
ones, and the records are byte for byte those of a run made at the larger count at once."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from hgrail_bench.cli.main import main
from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.runner import run
from hgrail_bench.harness.storage import read_json


def _raw(root: Path) -> dict[str, bytes]:
    return {
        str(path.relative_to(root)): path.read_bytes() for path in sorted(root.glob("raw/*/*.json"))
    }


def test_growing_a_run_gives_the_records_of_a_run_at_that_count(
    tiny_data: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tiny_data["protocol"]["epochs"] = 2
    at_once = tmp_path / "at_once"
    run(parse_config({**tiny_data, "seeds": 3}), at_once, workers=1, show_progress=False)
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny_data))  # 2 seeds
    grown = tmp_path / "grown"
    argv = ["run", str(config), "--out", str(grown), "--workers", "1", "--quiet"]
    assert main(argv) == 0
    capsys.readouterr()
    # a seed's random numbers come from the base seed and its index (protocol.unit_seeds),
    # not the seed count: the finished seeds are kept, not run again
    assert main([*argv, "--seeds", "3"]) == 0
    assert "4 of 6 runs finished (kept), 2 from the start" in capsys.readouterr().err
    assert _raw(grown) == _raw(at_once)
    for name in ("manifest.json", "summary.json"):
        assert read_json(grown / name)["config_hash"] == read_json(at_once / name)["config_hash"]
    assert yaml.safe_load((grown / "config.yaml").read_text())["seeds"] == 3
    # the directory now holds 3 seeds: the same config again resumes, finished
    assert main([*argv, "--seeds", "3"]) == 0


def test_fewer_seeds_or_another_field_is_refused_naming_what_differs(
    tiny_data: dict[str, Any], tmp_path: Path
) -> None:
    tiny_data["protocol"]["epochs"] = 2
    root = tmp_path / "run"
    run(parse_config(tiny_data), root, workers=1, show_progress=False)
    with pytest.raises(UserError, match="holds 2 seeds of this config, this one 1: a run "):
        run(parse_config({**tiny_data, "seeds": 1}), root, workers=1, show_progress=False)
    tiny_data["protocol"]["epochs"] = 4
    tiny_data["seeds"] = 3  # more seeds, and another field: not grown
    with pytest.raises(UserError, match=r"different config .*they differ at protocol\.epochs\)"):
        run(parse_config(tiny_data), root, workers=1, show_progress=False)
    assert yaml.safe_load((root / "config.yaml").read_text())["seeds"] == 2
