"""Shared fixtures: tiny configs that run in a second or two; the BLAS probe of the compiled
kernels."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest

from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.kernels import ENV_VAR as KERNELS_ENV_VAR

TINY: dict[str, Any] = {
    "name": "tiny",
    "seeds": 2,
    "protocol": {"epochs": 6, "eval_every": 2, "checkpoint_every": 1},
    "metrics": {"bootstrap": 200},
    "systems": {"random": {}, "oracle": {}},
}


@pytest.fixture
def tiny_data() -> dict[str, Any]:
    return copy.deepcopy(TINY)


@pytest.fixture
def tiny_config(tiny_data: dict[str, Any]) -> RunConfig:
    return parse_config(tiny_data)


#: Runs ``setup`` (which must call the kernels), then prints how many compiled functions the
#: modules named on the command line hold and numba's BLAS helpers (``numba_xxgemm``,
#: ``xxgemv``, ``xxdot``) that their IR calls, callees included
_BLAS_PROBE = """
import importlib, json, re, sys
{setup}
found, compiled = set(), 0
for name in sys.argv[1:]:
    for value in vars(importlib.import_module(name)).values():
        if hasattr(value, "inspect_llvm") and value.signatures:
            compiled += 1
            found |= set(re.findall(r"@(numba_xx\\w+)", "".join(value.inspect_llvm().values())))
print(compiled, json.dumps(sorted(found)))
"""


@pytest.fixture
def blas_calls(tmp_path: Path) -> Callable[[str, Sequence[str]], tuple[int, list[str]]]:
    """``(setup, modules) -> (compiled functions, BLAS helpers called)``, in a subprocess
    whose numba cache is empty: code loaded from the cache cannot be inspected and links no IR
    of its callees, so each kernel is compiled from source. BLAS picks its kernels, and so a
    product's last digits, by CPU."""

    def probe(setup: str, modules: Sequence[str]) -> tuple[int, list[str]]:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
        env.pop(KERNELS_ENV_VAR, None)  # the compiled path
        script = _BLAS_PROBE.format(setup=setup)
        done = subprocess.run(
            [sys.executable, "-c", script, *modules],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert done.returncode == 0, done.stderr
        compiled, found = done.stdout.strip().splitlines()[-1].split(" ", 1)
        return int(compiled), json.loads(found)

    return probe


@pytest.fixture(scope="session")
def verifier_key_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A throw-away verifier key for the session (never this machine's own)."""
    from hgrail_bench.leaderboard.signing import generate_key

    path = tmp_path_factory.mktemp("verifier") / "key.pem"
    generate_key(path, "test-verifier")
    return path


@pytest.fixture(autouse=True)
def test_verifier_key(verifier_key_file: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every test signs with the session's throw-away key: a ledger line written by a test
    is never signed by the key of the machine that runs it."""
    from hgrail_bench.leaderboard.signing import KEY_ENV

    monkeypatch.setenv(KEY_ENV, str(verifier_key_file))
    return verifier_key_file
