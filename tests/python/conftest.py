"""Shared set-up of the Python tests: they drive the installed `pushbench` package (built by
`./dev venv` into .venv) on real MuJoCo 3.17.0."""

import os
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def repo() -> pathlib.Path:
    return REPO


@pytest.fixture(scope="session")
def pushbench_bin() -> pathlib.Path:
    """The `pushbench` binary of this checkout (`cargo test --release` builds it before pytest
    runs in `./dev test`); PUSHBENCH_BIN overrides. Missing is a failure, not a skip."""
    path = pathlib.Path(os.environ.get("PUSHBENCH_BIN", REPO / "target" / "release" / "pushbench"))
    if not path.is_file():
        pytest.fail(f"{path} not found: build it with `cargo build --release -p cli` (./dev test does)")
    return path
