"""pushbench's PEP 517 build backend: maturin's, with libmujoco taken from the build environment.

Why: the extension links libmujoco.so.3.17.0 through mujoco-rs, whose build script reads
``MUJOCO_DYNAMIC_LINK_DIR`` (a folder holding ``libmujoco.so``) before any crate of ours is
compiled. In a clone after ``./dev setup`` that is ``.mujoco/lib`` (``.cargo/config.toml``).
Everywhere else (``pip install .`` of a fresh clone, ``pip install`` of an sdist, ``pip wheel``)
the pinned ``mujoco==3.17.0`` wheel is a build requirement, and this backend points the link at
the library inside it: the same file ``scripts/setup-mujoco.sh`` pins (its sha256 is checked
against that script's pin, so a different libmujoco is refused at build time as the extension's
version check refuses it at run time). The link folder lives in the cargo target folder at a
fixed path, so a second build changes no fingerprint and rebuilds nothing.

At run time nothing of this is needed: the extension finds the mujoco wheel's library through
its rpath (``crates/py/build.rs``).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import pathlib
import re
import shutil

import maturin
from maturin import (  # noqa: F401  (the PEP 517 hooks this backend does not change)
    build_sdist,
    get_requires_for_build_sdist,
    get_requires_for_build_wheel,
    prepare_metadata_for_build_wheel,
)

ROOT = pathlib.Path(__file__).resolve().parent.parent
LINK_VAR = "MUJOCO_DYNAMIC_LINK_DIR"


class MujocoBuildError(RuntimeError):
    """The build cannot find the pinned libmujoco, or found another one."""


def _pins() -> tuple[str, str]:
    """The MuJoCo version and the sha256 of its libmujoco, as ``scripts/setup-mujoco.sh`` pins them."""
    script = ROOT / "scripts" / "setup-mujoco.sh"
    try:
        text = script.read_text()
    except OSError as e:
        raise MujocoBuildError(f"cannot read {script} (the libmujoco pin): {e}") from e
    version = re.search(r"^version=([0-9.]+)$", text, re.M)
    sha256 = re.search(r"^lib_sha256=([0-9a-f]{64})$", text, re.M)
    if not (version and sha256):
        raise MujocoBuildError(f"{script}: no `version=` or `lib_sha256=` line (the libmujoco pin)")
    return version.group(1), sha256.group(1)


def _sha256(path: pathlib.Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def link_mujoco() -> None:
    """Sets ``MUJOCO_DYNAMIC_LINK_DIR`` for the cargo build maturin runs, unless the caller
    set it or ``./dev setup``'s ``.mujoco/lib`` is there (``.cargo/config.toml`` uses it)."""
    if os.environ.get(LINK_VAR) or (ROOT / ".mujoco" / "lib" / "libmujoco.so").is_file():
        return
    version, want = _pins()
    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        raise MujocoBuildError(
            f"the build needs the mujoco=={version} wheel (a build requirement in pyproject.toml) "
            "and it is not importable; build through pip (`pip install .`, `pip wheel .`), or run "
            "`./dev setup` and build with maturin"
        )
    lib = pathlib.Path(spec.submodule_search_locations[0]) / f"libmujoco.so.{version}"
    if not lib.is_file():
        raise MujocoBuildError(f"the mujoco package at {lib.parent} has no libmujoco.so.{version}")
    got = _sha256(lib)
    if got != want:
        raise MujocoBuildError(f"sha256 of {lib} is {got}, expected {want} (scripts/setup-mujoco.sh): refusing to link it")
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR") or ROOT / "target")
    link_dir = (target / "pushbench-mujoco" / "lib").resolve()
    link_dir.mkdir(parents=True, exist_ok=True)
    copy = link_dir / lib.name
    if not copy.is_file() or _sha256(copy) != want:
        tmp = link_dir / f".{lib.name}.{os.getpid()}"
        shutil.copyfile(lib, tmp)
        os.replace(tmp, copy)
    plain = link_dir / "libmujoco.so"  # the name the linker looks for; the soname stays versioned
    if not (plain.is_symlink() and os.readlink(plain) == lib.name):
        tmp = link_dir / f".libmujoco.so.{os.getpid()}"
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(lib.name)
        os.replace(tmp, plain)
    os.environ[LINK_VAR] = str(link_dir)


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    link_mujoco()
    return maturin.build_wheel(wheel_directory, config_settings, metadata_directory)


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    link_mujoco()
    return maturin.build_editable(wheel_directory, config_settings, metadata_directory)
