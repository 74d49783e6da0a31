"""python/pushbench_build.py, the PEP 517 backend: it links the build requirement's libmujoco
only when that file is the one scripts/setup-mujoco.sh pins, and says why otherwise."""

import os
import pathlib
import shutil
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parents[2]


def link_in(tmp_path, library_bytes):
    """Runs link_mujoco() in a clone-like folder without .mujoco/, with a `mujoco` package whose
    libmujoco.so.3.17.0 holds `library_bytes`; returns the process and the target folder."""
    root = tmp_path / "clone"
    (root / "python").mkdir(parents=True)
    (root / "scripts").mkdir()
    shutil.copy(REPO / "python" / "pushbench_build.py", root / "python")
    shutil.copy(REPO / "scripts" / "setup-mujoco.sh", root / "scripts")
    fake = tmp_path / "site" / "mujoco"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "libmujoco.so.3.17.0").write_bytes(library_bytes)
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_DYNAMIC_LINK_DIR", "CARGO_TARGET_DIR")}
    env["PYTHONPATH"] = os.pathsep.join([str(root / "python"), str(tmp_path / "site")])
    script = "import os, pushbench_build; pushbench_build.link_mujoco(); print(os.environ['MUJOCO_DYNAMIC_LINK_DIR'])"
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=tmp_path)
    return done, root / "target" / "pushbench-mujoco" / "lib"


def test_another_libmujoco_is_refused_naming_the_file_and_the_pin(tmp_path):
    done, link_dir = link_in(tmp_path, b"not the pinned library")
    assert done.returncode != 0
    assert "MujocoBuildError" in done.stderr and "refusing to link it" in done.stderr, done.stderr
    assert "libmujoco.so.3.17.0" in done.stderr and "setup-mujoco.sh" in done.stderr
    assert not link_dir.exists()


def test_the_pinned_libmujoco_is_linked_from_the_build_requirement(tmp_path):
    pinned = REPO / ".mujoco" / "lib" / "libmujoco.so.3.17.0"  # ./dev setup's copy, checked by its sha256
    done, link_dir = link_in(tmp_path, pinned.read_bytes())
    assert done.returncode == 0, done.stderr
    assert pathlib.Path(done.stdout.strip()) == link_dir.resolve()
    assert (link_dir / "libmujoco.so").is_symlink() and os.readlink(link_dir / "libmujoco.so") == "libmujoco.so.3.17.0"
    assert (link_dir / "libmujoco.so.3.17.0").read_bytes() == pinned.read_bytes()
